"""The engine compiles the overload of ``run`` that a process uses: simulate_batch the one ``batch``
calls, simulate() its own, each only when first needed (engine._engine(batch=...))."""

import os
import subprocess
import sys

_SCRIPT = """
import numpy as np
import kneelab
from kneelab.engine import _batch_run_signature, _engine, _run_signature

sc = kneelab.scenarios.paper("{which}").replace(duration=0.05)
b = kneelab.simulate_batch(sc, seeds=[0, 1])
p, mod = _engine(sc)
assert list(mod.run.overloads) == [_batch_run_signature(sc, p)], list(mod.run.overloads)
r = kneelab.simulate(sc)
assert set(mod.run.overloads) == {{_batch_run_signature(sc, p), _run_signature(sc, p)}}, list(mod.run.overloads)
assert b.rms_error.tobytes() == np.tile(r.stats["rms_error"], (2, 1)).tobytes()
b2 = kneelab.simulate_batch(sc.replace(name="again"), seeds=[0, 1])  # a new scenario object, the same engine
assert b2.rms_error.tobytes() == b.rms_error.tobytes() and len(mod.run.overloads) == 2
print("lazy")
"""


def _run(which):
    p = subprocess.run([sys.executable, "-c", _SCRIPT.format(which=which)], capture_output=True, text=True,
                       env=dict(os.environ), timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "lazy" in p.stdout


def test_a_batch_compiles_only_the_overload_batch_calls():
    """A process that runs a batch first has one overload of run, the one batch calls; simulate() then
    adds its own, and both give the same bits."""
    _run("bc")


def test_a_batch_of_a_stateful_controller_too():
    _run("abc")
