"""The first run says that it compiles (kneelab.engine.notice), a warm one says nothing, and
`kneelab warmup` compiles ahead of time what a later command needs; a bad file is one line, exit 2."""

import io
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

import kneelab
from kneelab import warmup as wu
from kneelab.cli import main
from kneelab.engine import notice

ROOT = Path(__file__).resolve().parents[1]

#: one small scenario, 50 ms of the paper's plant; each test gives it a fresh cache folder (cold)
SMALL = """name = "small"
[controller]
type = "computed-torque"
[reference]
type = "sine"
amplitude = [0.2, 0.2]
frequency = [0.5, 0.5]
[simulation]
duration = 0.05
"""


def kneelab_cli(cache, *args):
    env = {**os.environ, "KNEELAB_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-m", "kneelab", *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=1200)


def compile_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if notice.is_compile_line(ln)]


def test_a_cold_cache_says_it_compiles_once_and_a_warm_one_says_nothing(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    cache = tmp_path / "cache"
    cold = kneelab_cli(cache, "simulate", f, "--out", tmp_path / "a", "--quiet")
    assert cold.returncode == 0, cold.stderr
    said = compile_lines(cold.stderr)
    engine = [ln for ln in said if not ln.startswith("kneelab: " + notice.HELPERS_START)]
    assert engine == [f"kneelab: compiling the engine for this scenario (once; cached in {cache / 'engines'})"], cold.stderr
    assert len(said) - len(engine) <= 1  # and the helpers' line, where numba's own cache of them was empty too
    assert notice.strip_notice(cold.stderr) == ""  # nothing else, and no spinner off a terminal
    warm = kneelab_cli(cache, "simulate", f, "--out", tmp_path / "b", "--quiet")
    assert warm.returncode == 0 and warm.stderr == "", warm.stderr


def test_warmup_then_simulate_and_compare_print_no_compile_message(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    suite = tmp_path / "suite.toml"
    suite.write_text('[suite]\nscenarios = ["small.toml"]\nseeds = 2\n[[controller]]\ntype = "computed-torque"\n'
                     "[uncertainty]\nm2 = 0.2\nseed = 3\n")
    cache = tmp_path / "cache"
    w = kneelab_cli(cache, "warmup", suite)
    assert w.returncode == 0, w.stderr
    out = w.stdout.splitlines()
    # the loop compiled for simulate, the batch for compare, each said with its time; then the total
    assert any("[simulate]: compiled kneelab_engine_" in ln and ln.endswith(" s") for ln in out), w.stdout
    assert any("[batch]: compiled kneelab_engine_" in ln and ".batch" in ln for ln in out), w.stdout
    assert out[-1].startswith("warmup: 2 run(s), ") and str(cache / "engines") in out[-1], w.stdout
    assert len(compile_lines(w.stderr)) == 1  # warmup is a command too: it says it compiles
    s = kneelab_cli(cache, "simulate", f, "--out", tmp_path / "s", "--quiet")
    assert s.returncode == 0 and compile_lines(s.stderr) == [], s.stderr
    c = kneelab_cli(cache, "compare", suite, "--out", tmp_path / "c", "--quiet")
    assert c.returncode == 0 and compile_lines(c.stderr) == [], c.stderr
    again = kneelab_cli(cache, "warmup", suite)
    assert again.returncode == 0 and "compiled kneelab_engine_" not in again.stdout and "already cached" in again.stdout


@pytest.mark.parametrize("text,says", [
    (None, "does not exist"),
    ("[controller\n", "line 1"),
    ("[controller]\ntype = 'no-such-controller'\n", "no-such-controller"),
    ("[suite]\nscenarios = ['missing.toml']\nseeds = 1\n[[controller]]\ntype = 'pid'\n", "missing.toml"),
])
def test_a_bad_file_is_one_line_and_exit_2(tmp_path, capsys, text, says):
    f = tmp_path / "bad.toml"
    if text is not None:
        f.write_text(text)
    good = tmp_path / "good.toml"
    good.write_text(SMALL)
    n = len(notice.COMPILED)
    assert main(["warmup", str(good), str(f)]) == 2  # every file read before anything is compiled
    cap = capsys.readouterr()
    assert cap.err.startswith("kneelab: error: ") and cap.err.count("\n") == 1 and says in cap.err, cap.err
    assert cap.out == "" and len(notice.COMPILED) == n


def test_plan_covers_suites_tuning_files_and_the_defaults():
    suite = wu.plan([ROOT / "examples" / "suites" / "paper.toml"])
    assert len(suite) == 6 and all(it.batch for it in suite)  # one scenario x six controllers
    assert {it.experiment.scenario.controller.type_name for it in suite} >= {"backstepping", "pid", "sliding-mode"}
    tuning = wu.plan([ROOT / "examples" / "tuning" / "walk-knee-abc.toml"])
    labels = [it.label for it in tuning]
    assert len(labels) == 3 and any("fast" in lb for lb in labels)  # two training scenarios and the held-out one
    assert {it.experiment.scenario.controller.type_name for it in tuning} == {"adaptive-backstepping"}
    faults = wu.plan([ROOT / "examples" / "faults" / "stuck.toml"])
    assert len(faults) == 1 and faults[0].experiment.supervised and not faults[0].batch
    default = wu.plan()
    names = [it.label for it in default]
    assert set(kneelab.scenarios.REGISTRY) <= set(names)
    assert "fault-stuck" in names and len(default) == len(kneelab.scenarios.REGISTRY) + len(wu.example_files())


def test_a_warmup_run_is_short_and_keeps_the_engine():
    from kneelab.experiment import as_experiment

    exp = as_experiment(kneelab.scenarios.get("paper-bc"))
    short = wu._short(exp)
    assert short.scenario.duration == pytest.approx(wu.SHORT_PERIODS * exp.scenario.control_period)
    assert short.scenario.control_period == exp.scenario.control_period and short.scenario.dt == exp.scenario.dt


# ------------------------------------------------------------------------------ the notice, in this process
class _Disp:
    def __init__(self, module, name="run"):
        def fn():
            return None

        fn.__module__ = module
        fn.__name__ = name
        self.py_func = fn


def _event(status, module, name="run"):
    from numba.core import event

    return event.Event("numba:compile", status, data={"dispatcher": _Disp(module, name)})


def test_the_notice_speaks_once_for_the_outermost_engine_compile_only(caplog, monkeypatch):
    from numba.core.event import EventStatus

    monkeypatch.setitem(notice._state, "announced", False)
    monkeypatch.setitem(notice._state, "depth", 0)
    monkeypatch.setitem(notice._state, "spinner", None)
    monkeypatch.setitem(notice._state, "folder", lambda: "/some/cache")
    n = len(notice.COMPILED)
    cb = notice._CALLBACKS
    monkeypatch.setitem(notice._state, "announced_helpers", False)
    with caplog.at_level(logging.DEBUG, logger="kneelab"):
        cb.on_start(_event(EventStatus.START, "mypackage.kernels"))  # not kneelab's: not announced
        cb.on_end(_event(EventStatus.END, "mypackage.kernels"))
        assert caplog.records == [] and len(notice.COMPILED) == n
        cb.on_start(_event(EventStatus.START, "kneelab_engine_abc", "batch"))
        cb.on_start(_event(EventStatus.START, "kneelab_engine_abc", "run"))  # nested: the same compilation
        cb.on_start(_event(EventStatus.START, "kneelab.controllers.pid", "pid_kernel"))  # its kernel, nested too
        cb.on_end(_event(EventStatus.END, "kneelab.controllers.pid", "pid_kernel"))
        cb.on_end(_event(EventStatus.END, "kneelab_engine_abc", "run"))
        cb.on_end(_event(EventStatus.END, "kneelab_engine_abc", "batch"))
        cb.on_start(_event(EventStatus.START, "kneelab_tick_def", "tick"))  # a second one: not announced again
        cb.on_end(_event(EventStatus.END, "kneelab_tick_def", "tick"))
        cb.on_start(_event(EventStatus.START, "kneelab.csvtext", "write_rows"))  # a helper on its own: said apart
        cb.on_end(_event(EventStatus.END, "kneelab.csvtext", "write_rows"))
        cb.on_start(_event(EventStatus.START, "kneelab.csvtext", "other"))
        cb.on_end(_event(EventStatus.END, "kneelab.csvtext", "other"))
    info = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert info[0] == "compiling the engine for this scenario (once; cached in /some/cache)"
    assert len(info) == 2 and info[1].startswith("compiling kneelab's numba helpers (once per installation; cached in ")
    assert [(m, f) for m, f, _s in notice.COMPILED[n:]] == [("kneelab_engine_abc", "batch"), ("kneelab_tick_def", "tick"),
                                                           ("kneelab.csvtext", "write_rows"), ("kneelab.csvtext", "other")]


def test_the_spinner_draws_on_its_line_and_erases_it():
    buf = io.StringIO()
    sp = notice.Spinner(lambda: buf, period=0.01)
    sp.start()
    sp.stop()
    text = buf.getvalue()
    assert text.startswith("\r  | compiling, 0 s") and text.endswith("\r\033[K") and "\n" not in text


def test_strip_notice_removes_only_the_notice():
    line = "kneelab: compiling the engine for this scenario (once; cached in /c/engines)\n"
    helpers = "kneelab: compiling kneelab's numba helpers (once per installation; cached in /n)\n"
    other = "kneelab: error: compiling the engine for this scenario failed\n"
    assert notice.strip_notice(line + other + helpers) == other
    assert notice.strip_notice("kneelab: warning: x\n") == "kneelab: warning: x\n"


def test_warmup_compiles_the_csv_formatter_that_only_a_long_run_needs(tmp_path):
    """A short run's result.csv is formatted by Python's "%" on a new installation
    (kneelab.csvtext.use_compiled), so warmup compiles the formatter itself: a long run after it
    must not compile either. A fresh NUMBA_CACHE_DIR is the new installation."""
    f = tmp_path / "small.toml"
    f.write_text(SMALL)
    env = {**os.environ, "KNEELAB_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    env.pop("NUMBA_DISABLE_JIT", None)
    ready = [sys.executable, "-c", "import sys; from kneelab import csvtext; sys.exit(0 if csvtext.compiled_ready() else 3)"]
    before = subprocess.run(ready, capture_output=True, text=True, env=env, timeout=300)
    assert before.returncode == 3, before.stderr
    w = subprocess.run([sys.executable, "-m", "kneelab", "warmup", str(f)], capture_output=True, text=True, env=env,
                       timeout=1200)
    assert w.returncode == 0, w.stderr
    after = subprocess.run(ready, capture_output=True, text=True, env=env, timeout=300)
    assert after.returncode == 0, after.stderr


@pytest.mark.slow
def test_bench_cold_prints_cold_and_warm_seconds_and_that_only_the_cold_run_said_it_compiles():
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_cold.py"), "--cases", "simulate", "--warmup"],
                       capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, p.stderr
    row = next(ln for ln in p.stdout.splitlines() if "kneelab simulate examples/scenarios/paper-bc.toml" in ln)
    cold, warm = (float(x) for x in row.split()[3:5])
    assert cold > 0 and warm > 0 and row.rstrip().endswith("yes, no"), p.stdout
    after = next(ln for ln in p.stdout.splitlines() if "after kneelab warmup" in ln)
    assert after.rstrip().endswith("no"), p.stdout
