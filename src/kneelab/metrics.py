"""Pure functions of a :class:`~kneelab.result.Result`. Angles in rad, torques in N m.

They read the sums the engine accumulated over *every* sample (``result.stats``), so they do not
depend on ``[simulation] log_every``; with ``log_every = 1`` they equal the same statistics of
the logged arrays (a test checks that).
"""

from __future__ import annotations

import numpy as np

from .schema import finite_or_none


def rms_error(result) -> np.ndarray:
    """(2,) root-mean-square of q - q_ref over all samples [rad]."""
    return np.array(result.stats["rms_error"])


def max_abs_error(result) -> np.ndarray:
    """(2,) peak |q - q_ref| [rad]."""
    return np.array(result.stats["max_abs_error"])


def rms_torque(result) -> np.ndarray:
    """(2,) RMS of the applied (saturated) torque [N m]: the control effort (knee-only: joint 1
    is the hip torque the wearer supplies)."""
    return np.array(result.stats["rms_torque"])


def rms_torque_rate(result) -> np.ndarray:
    """(2,) RMS of the torque's change per control period divided by the period [N m/s] (chattering)."""
    return np.array(result.stats["rms_torque_rate"])


def saturated_fraction(result) -> np.ndarray:
    """(2,) fraction of samples at which the applied torque sits at the limit."""
    return np.array(result.stats["saturated_fraction"])


def rms_knee_error(result) -> float:
    """RMS of the knee angle's error, (q1 - q2) - (q1_d - q2_d) [rad]: the deviation from the gait
    data's knee for a gait reference, fair to controllers that do not track a trajectory."""
    return float(result.stats["rms_knee_error"])


def is_intent_run(scenario) -> bool:
    """Whether a run is scored against the wearer's intent: its reference is a walk whose speed
    changes (``type = "gait"`` with ``speed_profile``, docs/phase.md)."""
    return scenario is not None and getattr(scenario.reference, "speed_profile", None) is not None


def rms_intent_knee_deg(result) -> float | None:
    """The knee's RMS deviation from the wearer's intent [deg]: the knee angle's RMS error against
    the scenario's reference when that is a ``speed_profile`` walk (the gait model at the *true*
    phase and speed; the controller is fed something else), over every sample; None otherwise."""
    if not is_intent_run(result.scenario):
        return None
    return float(np.degrees(rms_knee_error(result)))


def phase_error_pct(result) -> float | None:
    """RMS of the wrapped phase error, estimated minus true, in % of the cycle, after the first
    stride (from the first time the true phase wraps), for a controller with ``reference = "phase"``
    on a ``speed_profile`` walk; None otherwise. Read from the logged rows: the controller state
    ``phase_hat`` logged at ``t`` is the estimate predicted for the next control sample, compared
    with the true phase there (``log_every = 1`` uses every sample)."""
    sc = result.scenario
    if not is_intent_run(sc) or getattr(sc.controller, "reference", None) != "phase" or "phase_hat" not in result.state_names:
        return None
    t = np.asarray(result.t)
    if t.size < 2:
        return None
    Tc = sc.control_period
    tj = np.ceil(t / Tc - 1e-9) * Tc
    truth, _ = sc.reference.truth(tj)
    wraps = np.nonzero(np.diff(truth) < -0.5)[0]
    if not wraps.size:
        return None
    keep = np.arange(t.size) > wraps[0]
    d = result.state("phase_hat")[keep] - truth[keep]
    d = d - np.floor(d + 0.5)
    return float(100.0 * np.sqrt(np.mean(d * d))) if d.size else None


def enhancement_rate(baseline, improved) -> np.ndarray:
    """(baseline - improved) / baseline, elementwise (the paper's Table III 'enhancement')."""
    b = np.asarray(baseline, dtype=float)
    return (b - np.asarray(improved, dtype=float)) / b


def summary(result) -> dict:
    """The metrics written to ``metrics.json`` (lists are [link 1, link 2]; strict JSON: a
    non-finite number is written as null)."""
    def lst(a):
        return [finite_or_none(v) for v in a]

    out = {
        "rms_error": lst(rms_error(result)),
        "max_abs_error": lst(max_abs_error(result)),
        "rms_torque": lst(rms_torque(result)),
        "rms_torque_rate": lst(rms_torque_rate(result)),
        "saturated_fraction": lst(saturated_fraction(result)),
        "rms_knee_error": finite_or_none(rms_knee_error(result)),
        "samples": result.stats["samples"],
        "success": bool(result.success),
        "message": result.message,
        "engine": result.engine,
        "units": {"rms_error": "rad", "max_abs_error": "rad", "rms_torque": "N m", "rms_torque_rate": "N m/s",
                  "saturated_fraction": "1", "rms_knee_error": "rad"},
    }
    if is_intent_run(result.scenario):  # docs/phase.md: scored against the wearer's intent
        out["rms_intent_knee_deg"] = finite_or_none(rms_intent_knee_deg(result))
        pe = phase_error_pct(result)
        if pe is not None:
            out["phase_error_pct"] = finite_or_none(pe)
        out["units"].update(rms_intent_knee_deg="deg", phase_error_pct="% of the cycle")
    ref = result.scenario.reference.report() if result.scenario is not None else {}
    if ref:
        out["reference"] = ref
    if not result.success:
        out["failure_time"] = finite_or_none(result.failure_time)
        out["failure_state"] = lst(result.failure_state)
        out["failure_state_note"] = "null marks a non-finite value (NaN or infinity)"
    return out
