"""``kneelab compare SUITE.toml --out DIR``: every controller on every scenario for every Monte
Carlo seed, on the batch engine, fairly (the same plants and the same sensor noise for every
controller), with a table, box plots, tracking overlays and a report.

Suite keys (a contract; ``docs/compare.md``)::

    [suite]
    name = "walking"
    scenarios = ["walk-free.toml"]   # relative to the suite file
    seeds = 100                      # Monte Carlo runs per controller and scenario
    [[controller]]                   # a scenario's [controller] keys, plus an optional label
    label = "BC"
    type = "backstepping"
    [uncertainty]                    # optional: overrides each scenario's
    distribution = "uniform"
    m2 = 0.2
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from .backends import Backend, Job
from .config import load_experiment
from .experiment import refuse_wrappers
from .errors import ConfigError
from .model._kernels import PLANT_KEYS
from .controllers.phase_reference import controller_from_table
from .text import kind_of, printable_key
from .seeds import child_seeds
from .uncertainty import Uncertainty

SUITE_TOP = ("suite", "controller", "uncertainty")
SUITE_KEYS = ("name", "scenarios", "seeds", "description")
DEG = 180.0 / math.pi
SUMMARY_COLUMNS = ("controller", "scenario", "runs", "diverged", "rms_q1_deg_p50", "rms_q1_deg_p95", "rms_q2_deg_p50",
                   "rms_q2_deg_p95", "max_err_q2_deg_p95", "rms_knee_deg_p50", "rms_knee_deg_p95", "rms_torque_Nm_p50",
                   "rms_torque_rate_Nm_s_p50", "saturated_fraction_p50")
RUN_METRICS = ("rms_q1_deg", "rms_q2_deg", "max_err_q1_deg", "max_err_q2_deg", "rms_knee_deg", "rms_torque_Nm",
               "rms_torque_rate_Nm_s", "saturated_fraction")


def load_suite(path):
    """(name, [(scenario label, Scenario)], seeds, [(label, controller)], Uncertainty | None)."""
    from .config import read_toml

    d, _shown, path = read_toml(path, "a suite", what="suite file", fix="give the path of a suite .toml file",
                                empty="give a [suite] table with its scenarios and [[controller]] tables")
    return suite_from_dict(d, path)


def scenario_labels(files: list[str]) -> list[str]:
    """A unique label per scenario file: its stem (``walk-free``), or where two files share a stem,
    as much of its path as tells them apart (``x/a``, ``y/a``), so that no two scenarios merge in
    the summary or overwrite each other's figures."""
    parts = [Path(f).with_suffix("").parts for f in files]
    labels = []
    for i, pi in enumerate(parts):
        n = 1
        while n < len(pi) and any(pj[-n:] == pi[-n:] for j, pj in enumerate(parts) if j != i):
            n += 1
        labels.append("/".join(pi[-n:]))
    if len(set(labels)) != len(labels) or len({file_label(lb) for lb in labels}) != len(labels):
        # e.g. "a.toml" and "./a.toml" resolved apart but spelled alike, or x/a.toml and x--a.toml,
        # whose figures would share a file name: numbered, so that no output overwrites another
        labels = [f"{lb}#{i}" for i, lb in enumerate(labels)]
    return labels


def file_label(label: str) -> str:
    """A scenario label as it appears in a file name (``tracking_<label>.png``, tune's
    ``best-<label>.toml``): "/" written "--". :func:`scenario_labels` keeps these unique too."""
    return label.replace("/", "--")


def suite_from_dict(d: dict, path, extra_top=()):
    """:func:`load_suite` on the parsed table ``d`` of the suite file ``path``."""
    path = Path(path)
    where = str(path)
    for k in d:
        if k not in SUITE_TOP and k not in extra_top:
            raise ConfigError(f"{where}: unknown key {printable_key(k)}; a suite has [suite], [[controller]] and [uncertainty]")
    s = d.get("suite")
    if not isinstance(s, dict):
        raise ConfigError(f"{where}: [suite] is missing or not a table; give name, scenarios and seeds")
    for k in s:
        if k not in SUITE_KEYS:
            raise ConfigError(f"{where}: unknown key suite.{printable_key(k)}; allowed keys: {', '.join(SUITE_KEYS)}")
    name = s.get("name", path.stem)
    if not isinstance(name, str):
        raise ConfigError(f"{where}: suite.name = {name!r} must be a string")
    files = s.get("scenarios")
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise ConfigError(f"{where}: suite.scenarios must be a list of scenario file names, e.g. [\"walk-free.toml\"]")
    seeds = s.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 100_000:
        raise ConfigError(f"{where}: suite.seeds = {seeds!r} must be a whole number from 1 to 100000")
    scenarios, seen = [], {}
    for f in files:
        p = (path.parent / f) if not Path(f).is_absolute() else Path(f)
        if not p.is_file():
            raise ConfigError(f"{where}: suite.scenarios names {f!r}, which does not exist (looked for {str(p)!r})")
        real = p.resolve()
        if real in seen:
            raise ConfigError(f"{where}: suite.scenarios lists {f!r} twice (also as {seen[real]!r}); list each scenario once")
        seen[real] = f
        exp = load_experiment(p)
        try:
            refuse_wrappers(exp, "a suite (kneelab compare, kneelab tune)", allowed=("uncertainty",))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {f}: {exc}") from None
        scenarios.append((f, exp))
    scenarios = [(lb, exp) for lb, (_f, exp) in zip(scenario_labels([f for f, _ in scenarios]), scenarios, strict=True)]
    ctrl_t = d.get("controller")
    if isinstance(ctrl_t, dict):
        ctrl_t = [ctrl_t]
    if not isinstance(ctrl_t, list) or not ctrl_t:
        raise ConfigError(f"{where}: give at least one [[controller]] table, got {kind_of(ctrl_t)}")
    controllers, labels = [], set()
    for i, t in enumerate(ctrl_t):
        if not isinstance(t, dict):
            raise ConfigError(f"{where}: controller[{i}] must be a table, got {kind_of(t)}")
        t = dict(t)
        label = t.pop("label", t.get("type"))
        if not isinstance(label, str):
            raise ConfigError(f"{where}: controller[{i}].label = {label!r} must be a string")
        if label in labels:
            raise ConfigError(f"{where}: two controllers are labelled {label!r}; give each a distinct label")
        labels.add(label)
        try:
            controllers.append((label, controller_from_table(t, f"controller[{i}]")))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    unc = None
    if "uncertainty" in d:
        try:
            unc = Uncertainty.from_table(d["uncertainty"])
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return name, scenarios, seeds, controllers, unc


def plan(scenarios, seeds, controllers, unc):
    """The jobs: for each scenario the same plants and noise seeds for every controller."""
    jobs, meta = [], []
    for slabel, sc in scenarios:
        u = unc if unc is not None else sc.uncertainty
        plants = u.draw(sc.model, seeds) if u is not None else {}
        noise = child_seeds(sc.seed, seeds)
        for clabel, ctrl in controllers:
            s2 = sc.replace(controller=ctrl).scenario
            jobs.append(Job(s2, plant=plants, seeds=noise))
            meta.append((clabel, slabel, s2))
    return jobs, meta


def _actuated(sc):
    return [1] if sc.model.actuated == "knee" else [0, 1]


def run_table(b, sc) -> dict:
    """Per-run metrics in the summary's units (degrees at this edge)."""
    j = _actuated(sc)
    return {
        "rms_q1_deg": b.rms_error[:, 0] * DEG, "rms_q2_deg": b.rms_error[:, 1] * DEG,
        "max_err_q1_deg": b.max_abs_error[:, 0] * DEG, "max_err_q2_deg": b.max_abs_error[:, 1] * DEG,
        "rms_knee_deg": b.rms_knee_error * DEG,
        "rms_torque_Nm": np.sqrt(np.sum(b.rms_torque[:, j] ** 2, axis=1)),
        "rms_torque_rate_Nm_s": np.sqrt(np.sum(b.rms_torque_rate[:, j] ** 2, axis=1)),
        "saturated_fraction": np.max(b.saturated_fraction[:, j], axis=1),
    }


def _pct(a, q):
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def summarize(results, meta) -> list[dict]:
    rows = []
    for b, (clabel, slabel, sc) in zip(results, meta):
        m = run_table(b, sc)
        ok = b.success
        rows.append({
            "controller": clabel, "scenario": slabel, "runs": len(b), "diverged": int(np.sum(~ok)),
            "rms_q1_deg_p50": _pct(m["rms_q1_deg"][ok], 50), "rms_q1_deg_p95": _pct(m["rms_q1_deg"][ok], 95),
            "rms_q2_deg_p50": _pct(m["rms_q2_deg"][ok], 50), "rms_q2_deg_p95": _pct(m["rms_q2_deg"][ok], 95),
            "max_err_q2_deg_p95": _pct(m["max_err_q2_deg"][ok], 95),
            "rms_knee_deg_p50": _pct(m["rms_knee_deg"][ok], 50), "rms_knee_deg_p95": _pct(m["rms_knee_deg"][ok], 95),
            "rms_torque_Nm_p50": _pct(m["rms_torque_Nm"][ok], 50),
            "rms_torque_rate_Nm_s_p50": _pct(m["rms_torque_rate_Nm_s"][ok], 50),
            "saturated_fraction_p50": _pct(m["saturated_fraction"][ok], 50),
        })
    return rows


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _csv(rows, columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in columns])
    return buf.getvalue()


def runs_rows(results, meta) -> tuple[list[dict], list[str]]:
    rows = []
    for b, (clabel, slabel, sc) in zip(results, meta):
        m = run_table(b, sc)
        for i in range(len(b)):
            r = {"controller": clabel, "scenario": slabel, "run": i, "seed": int(b.seeds[i]),
                 "status": "ok" if b.success[i] else "diverged", "failure_time_s": float(b.failure_time[i])}
            r.update({k: float(m[k][i]) for k in RUN_METRICS})
            for k in PLANT_KEYS:
                r[f"plant_{k}"] = float(b.plant[k][i]) if k in b.plant else float(getattr(sc.true_plant.params, k))
            rows.append(r)
    cols = ["controller", "scenario", "run", "seed", "status", "failure_time_s", *RUN_METRICS, *[f"plant_{k}" for k in PLANT_KEYS]]
    return rows, cols


def report_md(name, rows, seeds, unc_desc) -> str:
    lines = [f"# kneelab compare: {name}", "", f"{seeds} Monte Carlo run(s) per controller and scenario; {unc_desc}.",
             "Every controller saw the same plants and the same sensor noise. Percentiles are over the runs that",
             "did not diverge; diverged runs are counted, never dropped silently.", ""]
    by_sc = {}
    for r in rows:
        by_sc.setdefault(r["scenario"], []).append(r)
    for sname, rs in by_sc.items():
        lines += [f"## {sname}", "", "| controller | runs | diverged | knee RMS p50 [deg] | knee RMS p95 | q2 RMS p50 | RMS torque p50 [N m] | torque rate p50 [N m/s] | saturated p50 |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in rs:
            lines.append(f"| {r['controller']} | {r['runs']} | {r['diverged']} | {_fmt(r['rms_knee_deg_p50'])} | {_fmt(r['rms_knee_deg_p95'])} | "
                         f"{_fmt(r['rms_q2_deg_p50'])} | {_fmt(r['rms_torque_Nm_p50'])} | {_fmt(r['rms_torque_rate_Nm_s_p50'])} | "
                         f"{_fmt(r['saturated_fraction_p50'])} |")
        ok = [r for r in rs if r["diverged"] < r["runs"] and not math.isnan(r["rms_knee_deg_p50"])]
        ok.sort(key=lambda r: r["rms_knee_deg_p50"])
        lines.append("")
        if len(ok) >= 2:
            a, b = ok[0], ok[1]
            lines.append(f"**{a['controller']}** keeps the knee closest to the reference here: median RMS {a['rms_knee_deg_p50']:.3g} deg "
                         f"(p95 {a['rms_knee_deg_p95']:.3g}), {b['rms_knee_deg_p50'] / a['rms_knee_deg_p50']:.3g}x better than the next, "
                         f"{b['controller']} ({b['rms_knee_deg_p50']:.3g} deg, p95 {b['rms_knee_deg_p95']:.3g}).")
        elif ok:
            lines.append(f"Only {ok[0]['controller']} completed its runs.")
        bad = [r for r in rs if r["diverged"]]
        for r in bad:
            lines.append(f"- {r['controller']}: {r['diverged']} of {r['runs']} runs diverged.")
        lines.append("")
    lines += ["## Files", "", "`summary.csv`, `runs.csv` (every run with its seed and drawn plant), `box_*.png`, `tracking_*.png`."]
    return "\n".join(lines) + "\n"


FIGURE_ROWS = 5000  #: the most rows a tracking figure's run logs (its memory is then a few MB)


def figure_scenario(sc):
    """``sc`` logging at most :data:`FIGURE_ROWS` rows (a larger ``log_every``; the same run, the
    same metrics, since those are over every sample): what a tracking figure draws, in bounded
    memory however long the run, where ``sc``'s own logs might not fit (a run ``kneelab simulate``
    refuses under its ``--max-memory``)."""
    every = max(sc.log_every, -(-sc.n_steps // (FIGURE_ROWS - 1)))
    return sc if every == sc.log_every else sc.replace(log_every=every)


def _figures(results, meta, rows) -> dict:
    from .report import figures

    files = {}
    by_sc = {}
    for b, (clabel, slabel, sc) in zip(results, meta):
        by_sc.setdefault(slabel, []).append((clabel, b, sc))
    for metric, label in (("rms_knee_deg", "knee RMS error [deg]"), ("rms_torque_Nm", "RMS torque [N m]"),
                          ("rms_torque_rate_Nm_s", "RMS torque rate [N m/s]")):
        data = {s: [(c, run_table(b, sc)[metric][b.success]) for c, b, sc in v] for s, v in by_sc.items()}
        files[f"box_{metric}.png"] = figures.to_png(figures.boxes(data, label))
    for slabel, v in by_sc.items():
        runs = {}
        for clabel, _b, sc in v:
            from .engine import simulate

            runs[clabel] = simulate(figure_scenario(sc), throw=False)
        files[f"tracking_{file_label(slabel)}.png"] = figures.to_png(figures.cycle_overlay(runs, slabel))
    return files


def compare(suite_path, out_dir, backend="local", scheduler=None, progress=False) -> dict:
    """Run a suite and write its files into ``out_dir`` (all or nothing); returns the summary rows."""
    from ._io import Staged, check_out_dir

    check_out_dir(out_dir)
    name, scenarios, seeds, controllers, unc = load_suite(suite_path)
    jobs, meta = plan(scenarios, seeds, controllers, unc)
    total = sum(j.n for j in jobs)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=total, unit="run", desc="compare", leave=False, disable=not sys.stderr.isatty())
    try:
        with Backend(backend, scheduler) as be:
            results = be.run(jobs, progress=(bar.update if bar is not None else None))
    finally:
        if bar is not None:
            bar.close()
    rows = summarize(results, meta)
    add_intent_metrics(rows, results, meta)
    runs, run_cols = runs_rows(results, meta)
    if unc is not None:
        unc_desc = f"plants drawn {unc.distribution}ly with spreads {unc.spreads} (seed {unc.seed})"
    else:
        unc_desc = "the plants of each scenario (its [uncertainty] if any)"
    files = {"summary.csv": _csv(rows, SUMMARY_COLUMNS), "runs.csv": _csv(runs, run_cols)}
    files["summary.md"] = report_md(name, rows, seeds, unc_desc).split("## Files")[0]
    files["report.md"] = report_md(name, rows, seeds, unc_desc)
    files.update(_figures(results, meta, rows))
    with Staged(out_dir) as st:
        for k, v in files.items():
            st.write(k, v)
        st.commit()
    return {"rows": rows, "runs": runs}


#: compare's summary columns scored against the wearer's intent (docs/phase.md), after SUMMARY_COLUMNS
INTENT_COLUMNS = ("rms_intent_knee_deg_p50", "rms_intent_knee_deg_p95", "phase_error_pct_p50", "phase_error_pct_p95")


def run_scenario(sc, b, i: int):
    """Run ``i`` of the batch ``b`` of ``sc`` as one scenario: its drawn plant and its seed."""
    sc2 = sc.replace(seed=int(b.seeds[i]))
    if b.plant:
        sc2 = sc2.replace(plant=sc.true_plant.replace(**{k: float(v[i]) for k, v in b.plant.items()}))
    return sc2


def add_intent_metrics(rows, results, meta) -> None:
    """Fill :data:`INTENT_COLUMNS` of the summary rows (NaN where they do not apply): for a
    ``speed_profile`` walk, the percentiles of the knee's RMS deviation from the intent (the batch's
    knee RMS, over every sample), and for a ``reference = "phase"`` controller those of the phase
    error (each run that did not diverge simulated again with its plant and seed, logging every
    control sample: :func:`kneelab.metrics.phase_error_pct`)."""
    from .engine import simulate
    from .metrics import is_intent_run, phase_error_pct

    for row, b, (_clabel, _slabel, sc) in zip(rows, results, meta):
        row.update({k: float("nan") for k in INTENT_COLUMNS})
        if not is_intent_run(sc):
            continue
        ok = b.success
        knee = b.rms_knee_error[ok] * DEG
        row["rms_intent_knee_deg_p50"], row["rms_intent_knee_deg_p95"] = _pct(knee, 50), _pct(knee, 95)
        if getattr(sc.controller, "reference", None) != "phase":
            continue
        every = sc.steps_per_control
        pe = [phase_error_pct(simulate(run_scenario(sc, b, i).replace(log_every=every), throw=False)) for i in np.nonzero(ok)[0]]
        pe = np.array([np.nan if x is None else x for x in pe], dtype=float)
        row["phase_error_pct_p50"], row["phase_error_pct_p95"] = _pct(pe, 50), _pct(pe, 95)


SUMMARY_COLUMNS = SUMMARY_COLUMNS + INTENT_COLUMNS
