"""Layouts shared by the engine, the results and the benchmarks' C twins, written once by name.

The metrics accumulator ``acc`` of one run (``NACC`` floats, in the order of :data:`ACC`):

====================  ====================================================================
``e2_1``, ``e2_2``    sum over samples of the squared tracking error per joint [rad^2]
``emax_1``, ``emax_2`` the largest absolute tracking error per joint [rad]
``tau2_1``, ``tau2_2`` sum of the squared applied torque per joint [(N m)^2]
``rate2_1``, ``rate2_2`` sum over control samples of ((tau_k - tau_{k-1}) / T)^2 [(N m/s)^2]
``n_rate``            the number of those control samples
``sat_1``, ``sat_2``  the number of samples with the applied torque at its limit
``n``                 the number of samples
``fail_t``            the time the run diverged [s] (NaN if it did not)
``knee_e2``           sum of the knee angle's squared error (e1 - e2)^2 [rad^2]
====================  ====================================================================

The log block of one run (:data:`LOG`): ``M`` rows of each field, one field after another, each
row-major: ``t`` (M,), ``x`` (M, 4), ``r`` (M, 4), ``u`` (M, 2), ``f`` (M, 2), ``y`` (M, 4), then the
controller's state (M, nc). :data:`LOG_AT` gives each field's offset in units of M.

The packed plant (:data:`PACK`, ``NPACK`` floats, :func:`kneelab.model._kernels.pack`): the
parameters of Table I, ``s`` (+1 for gravity "up", -1 for "down") and ``knee`` (1 for a knee-only
prosthesis). A controller's parameter vector starts with it (:data:`P_KNEE` is read by the kernels).

The engine's template and the kernels read the indices below by name (numba compiles a module's
integer globals in as constants, so a name costs nothing).

This module is a leaf (numpy only), so that every layer may read it.
"""

from __future__ import annotations

import numpy as np

ACC = ("e2_1", "e2_2", "emax_1", "emax_2", "tau2_1", "tau2_2", "rate2_1", "rate2_2", "n_rate", "sat_1", "sat_2", "n",
       "fail_t", "knee_e2")
NACC = len(ACC)
A = {name: i for i, name in enumerate(ACC)}  #: the index of each accumulator slot by name
(A_E2_1, A_E2_2, A_EMAX_1, A_EMAX_2, A_TAU2_1, A_TAU2_2, A_RATE2_1, A_RATE2_2, A_N_RATE, A_SAT_1, A_SAT_2, A_N,
 A_FAIL_T, A_KNEE_E2) = range(NACC)

LOG = (("t", 1), ("x", 4), ("r", 4), ("u", 2), ("f", 2), ("y", 4))  #: the log block's fields and widths, then nc
LOG_ROW_DOUBLES = sum(w for _, w in LOG)  #: doubles per logged row, plus one per controller state
LOG_AT = {}  #: each field's offset in the block in units of M rows ("c": the controller's state)
_at = 0
for _name, _w in LOG:
    LOG_AT[_name] = _at
    _at += _w
LOG_AT["c"] = _at
del _at, _name, _w
LOG_X, LOG_R, LOG_U, LOG_F, LOG_Y, LOG_C = (LOG_AT[k] for k in ("x", "r", "u", "f", "y", "c"))

PACK = ("m1", "m2", "I1", "I2", "L1", "L2", "r1", "r2", "g", "s", "knee")
NPACK = len(PACK)
P_KNEE = PACK.index("knee")


def stats(acc: np.ndarray) -> dict:
    """The metrics of one run from its accumulator (NACC,), or of a batch from (n, NACC): one
    formula for both (IEEE division and square root are correctly rounded, so a run's metrics
    have the same bits whether it ran alone or in a batch).

    Keys: ``rms_error``, ``max_abs_error``, ``rms_torque``, ``rms_torque_rate``,
    ``saturated_fraction`` ((2,) per run, (n, 2) for a batch), ``rms_knee_error`` (a float, or
    (n,)); for one run also ``samples`` (an int)."""
    a = np.asarray(acc, dtype=np.float64)
    one = a.ndim == 1
    a = a.reshape(1, NACC) if one else a
    n = np.maximum(a[:, A["n"]], 1.0)[:, None]
    nr = np.maximum(a[:, A["n_rate"]], 1.0)[:, None]
    out = {
        "rms_error": np.sqrt(a[:, 0:2] / n), "max_abs_error": a[:, 2:4].copy(), "rms_torque": np.sqrt(a[:, 4:6] / n),
        "rms_torque_rate": np.sqrt(a[:, 6:8] / nr), "saturated_fraction": a[:, 9:11] / n,
        "rms_knee_error": np.sqrt(a[:, A["knee_e2"]] / n[:, 0]),
    }
    if one:
        out = {k: (float(v[0]) if k == "rms_knee_error" else v[0]) for k, v in out.items()}
        out["samples"] = int(a[0, A["n"]])
    return out
