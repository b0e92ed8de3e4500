"""One overload of the engine's ``run`` serves simulate() and the batch: ``batch`` calls it with the
types simulate() does (its zeros are a variable), so a process that runs a batch and then a single
run (or the other way round) compiles or loads the loop once (engine._run_signature)."""

import os
import subprocess
import sys

_SCRIPT = """
import numpy as np
import kneelab
from kneelab.engine import _engine, _run_signature

sc = kneelab.scenarios.paper("{which}").replace(duration=0.05)
b = kneelab.simulate_batch(sc, seeds=[0, 1])
p, mod = _engine(sc)
assert list(mod.run.overloads) == [_run_signature(sc, p)], list(mod.run.overloads)
assert len(mod.batch.overloads) == 1
r = kneelab.simulate(sc)
assert list(mod.run.overloads) == [_run_signature(sc, p)], list(mod.run.overloads)  # no second loop
assert b.rms_error.tobytes() == np.tile(r.stats["rms_error"], (2, 1)).tobytes()
b2 = kneelab.simulate_batch(sc.replace(name="again"), seeds=[0, 1])  # a new scenario object, the same engine
assert b2.rms_error.tobytes() == b.rms_error.tobytes() and len(mod.run.overloads) == 1 and len(mod.batch.overloads) == 1
print("one loop")
"""


def _run(which):
    p = subprocess.run([sys.executable, "-c", _SCRIPT.format(which=which)], capture_output=True, text=True,
                       env=dict(os.environ), timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "one loop" in p.stdout


def test_a_batch_and_a_single_run_share_one_overload_of_the_loop():
    _run("bc")


def test_a_batch_of_a_stateful_controller_too():
    _run("abc")
