"""[[fault]] tables: a key the fault type does not use is refused (not silently ignored), numbers
too large for a float are one line, and the resolved file reads back to the same faults."""

import contextlib
import io
from pathlib import Path

import pytest

import kneelab
from kneelab.cli import main
from kneelab.errors import ConfigError
from kneelab.runtime.faults import FAULT_TYPES, HAS_MAGNITUDE, NEEDS_JOINT, Fault, faults_from_tables
from kneelab.runtime.sil import check_rate

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("ftype", [t for t in FAULT_TYPES if t not in NEEDS_JOINT])
def test_joint_on_a_fault_that_is_not_on_one_joint_is_refused(ftype):
    with pytest.raises(ConfigError, match=rf"fault\[0\].joint: a {ftype} fault is not on one joint's reading"):
        faults_from_tables([{"type": ftype, "time": 1.0, "joint": 2}], 10.0)
    faults_from_tables([{"type": ftype, "time": 1.0}], 10.0)  # without it: fine


@pytest.mark.parametrize("ftype", [t for t in FAULT_TYPES if t not in HAS_MAGNITUDE])
def test_magnitude_on_a_fault_without_a_size_is_refused(ftype):
    with pytest.raises(ConfigError, match=rf"fault\[0\].magnitude: a {ftype} fault has no size"):
        faults_from_tables([{"type": ftype, "time": 1.0, "magnitude": 0.3}], 10.0)


@pytest.mark.parametrize("key", ["time", "duration", "magnitude"])
def test_a_400_digit_integer_is_one_line(tmp_path, key):
    p = tmp_path / "f.toml"
    table = {"time": "1.0", "duration": "0.1", "magnitude": "0.2"}
    table[key] = "1" + "0" * 400
    p.write_text((ROOT / "examples" / "scenarios" / "walk-knee-free.toml").read_text() + "\n[supervisor]\n[[fault]]\n"
                 'type = "spike"\njoint = 2\n' + "".join(f"{k} = {v}\n" for k, v in table.items()))
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(["simulate", str(p), "--out", str(tmp_path / "o")])
    assert code == 2 and f"fault[0].{key} = 1000" in err.getvalue() and "Traceback" not in err.getvalue()
    assert len(err.getvalue().strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_the_written_table_has_only_the_keys_the_type_uses_and_reads_back():
    for ftype in FAULT_TYPES:
        f = Fault(type=ftype, time=1.0, duration=0.5)
        t = f.to_table()
        assert ("joint" in t) == (ftype in NEEDS_JOINT) and ("magnitude" in t) == (ftype in HAS_MAGNITUDE)
        assert faults_from_tables([t], 10.0) == (f,)


def test_every_example_fault_file_reads_back_from_its_resolved_toml(tmp_path):
    for path in sorted((ROOT / "examples" / "faults").glob("*.toml")):
        e = kneelab.load_experiment(path)
        back = tmp_path / path.name
        back.write_text(kneelab.scenario_to_toml(e))
        assert kneelab.load_experiment(back).faults == e.faults


@pytest.mark.parametrize("rate", [0.5, 0.0, -3.0, 20001.0, True, float("nan"), "500"])
def test_a_rate_outside_what_the_message_says_is_refused(rate):
    sc = kneelab.scenarios.paper("bc")
    with pytest.raises(ConfigError, match="must be a number of Hz from 1 to 20000"):
        check_rate(rate, sc)
    assert check_rate(500.0, sc) == pytest.approx(0.002)
