"""Numba helpers for writing your own component kernel (``docs/architecture.md``).

* ``terms(p, q1, q2, qd1, qd2) -> (M11, M12, M22, n1, n2)``: the nominal model's inertia and
  bias ``n = C qd + G`` read from a controller's parameter vector ``p`` (its first ``NPACK``
  floats are the packed nominal model; ``p[KNEE] == 1`` for a knee-only prosthesis);
* ``gravity(p, q1, q2) -> (G1, G2)``: the nominal model's gravity torque alone (``terms``' bias at
  rest, without the sine and cosine of ``q1 - q2``);
* ``accel(p, q1, q2, qd1, qd2, u1, u2) -> (qdd1, qdd2)``: forward dynamics for ``u = tau - F``;
* ``standard_normal(rng) -> float``: a standard normal from a sensor kernel's random stream ``rng``
  (:mod:`kneelab.engine.rng`, advanced in place).

Under ``simulate(..., engine="python")`` your kernel runs as Python (its ``py_func``: a
``breakpoint()`` in it stops there) but these helpers stay compiled, so a debugger steps over
them; with ``NUMBA_DISABLE_JIT=1`` they are plain Python too (:mod:`kneelab.engine`).
"""

from .engine.rng import standard_normal
from .model._kernels import NPACK, accel, gravity, terms

KNEE = 10  #: index of the knee-only flag in a packed model

__all__ = ["KNEE", "NPACK", "accel", "gravity", "standard_normal", "terms"]
