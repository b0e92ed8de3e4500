"""Pure functions of a :class:`~kneelab.result.Result`. Angles in rad, torques in N m."""

from __future__ import annotations

import numpy as np


def rms_error(result) -> np.ndarray:
    """(2,) root-mean-square of q - q_ref over all logged samples [rad]."""
    e = result.error
    return np.sqrt(np.mean(e * e, axis=0))


def max_abs_error(result) -> np.ndarray:
    """(2,) peak |q - q_ref| [rad]."""
    return np.max(np.abs(result.error), axis=0)


def rms_torque(result) -> np.ndarray:
    """(2,) RMS of the applied (saturated) torque [N m]: the control effort."""
    return np.sqrt(np.mean(result.tau**2, axis=0))


def saturated_fraction(result, limit: float | None = None) -> np.ndarray:
    """(2,) fraction of samples at which the applied torque sits at the limit."""
    if limit is None:
        limit = result.scenario.torque_limit
    return np.mean(np.abs(result.tau) >= limit * (1 - 1e-12), axis=0)


def enhancement_rate(baseline, improved) -> np.ndarray:
    """(baseline - improved) / baseline, elementwise (the paper's Table III 'enhancement')."""
    b = np.asarray(baseline, dtype=float)
    return (b - np.asarray(improved, dtype=float)) / b


def summary(result) -> dict:
    """The metrics written to ``metrics.json`` (lists are [link 1, link 2])."""
    return {
        "rms_error": rms_error(result).tolist(),
        "max_abs_error": max_abs_error(result).tolist(),
        "rms_torque": rms_torque(result).tolist(),
        "saturated_fraction": saturated_fraction(result).tolist(),
        "success": bool(result.success),
        "message": result.message,
        "engine": result.engine,
        "units": {"rms_error": "rad", "max_abs_error": "rad", "rms_torque": "N m", "saturated_fraction": "1"},
    }
