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

This module is a leaf (numpy only), so that every layer may read it.
"""

from __future__ import annotations

import numpy as np

ACC = ("e2_1", "e2_2", "emax_1", "emax_2", "tau2_1", "tau2_2", "rate2_1", "rate2_2", "n_rate", "sat_1", "sat_2", "n",
       "fail_t", "knee_e2")
NACC = len(ACC)
A = {name: i for i, name in enumerate(ACC)}  #: the index of each accumulator slot by name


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
