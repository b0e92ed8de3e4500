"""The outcome of one simulation (time-first arrays, SI units, whether it succeeded), and of a
batch of runs."""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

#: the first columns of result.csv, always present (kept in this order for scripts that index them)
CSV_COLUMNS = ("t", "q1", "q2", "qd1", "qd2", "q1_ref", "q2_ref", "tau1", "tau2",
               "qd1_ref", "qd2_ref", "F1", "F2")
MEASURED_COLUMNS = ("y_q1", "y_q2", "y_qd1", "y_qd2")


#: Result's arrays, in its constructor's order
LOG_FIELDS = ("t", "q", "qd", "q_ref", "qd_ref", "tau", "disturbance", "controller_state", "measured")
_FIELDS = LOG_FIELDS + ("success", "message", "engine", "state_names", "stats", "failure_time", "failure_state",
                        "scenario")


def _metric(name: str, doc: str, scalar: bool = False):
    """A Result property reading one metric of ``stats`` (the name BatchResult gives it)."""
    def get(self):
        v = self.stats[name]
        return float(v) if scalar else np.array(v)

    get.__doc__ = doc
    return property(get)


class Result:
    """Arrays are time-first: ``t`` (N,), the others (N, 2) unless said; with
    ``[simulation] log_every = k`` they hold every k-th sample.

    ``tau`` is the saturated torque applied from ``t[k]`` to ``t[k+1]`` (zero-order hold); for a
    knee-only prosthesis ``tau[:, 0]`` is the hip torque the wearer supplies (computed, not
    applied). ``disturbance`` is the true F at ``t[k]``, ``measured`` (N, 4) what the sensors gave
    the controller at its last sample, and ``controller_state`` (N, n) the controller's state *in
    force* at ``t[k]`` (the state its last sample started from), with column names
    ``state_names``. ``stats`` holds the sums the engine accumulated over *every* sample (the
    metrics of :mod:`kneelab.metrics` use them, so they do not depend on ``log_every``). A run that
    diverged has ``success = False``; its arrays end at the last finite state and
    ``failure_time``/``failure_state`` say where it stopped.

    Frozen (its attributes cannot be assigned). A result of :func:`kneelab.simulate` makes its
    array views of the engine's log block, and its ``stats``, when they are first read (the same
    values; a run's Python overhead is then a few microseconds).
    """

    def __init__(self, t, q, qd, q_ref, qd_ref, tau, disturbance, controller_state, measured, success, message,
                 engine, state_names=(), stats=None, failure_time=None, failure_state=None, scenario=None):
        self.__dict__.update(
            t=t, q=q, qd=qd, q_ref=q_ref, qd_ref=qd_ref, tau=tau, disturbance=disturbance,
            controller_state=controller_state, measured=measured, success=success, message=message, engine=engine,
            state_names=state_names, stats={} if stats is None else stats, failure_time=failure_time,
            failure_state=failure_state, scenario=scenario)

    @classmethod
    def _from_log(cls, block, layout, rows, acc, **fields):
        """The engine's result: the arrays are views of ``block`` cut by ``layout``
        (``kneelab.engine._log_layout``) to the first ``rows`` rows, ``stats`` computed from the
        accumulator ``acc``; both when first read."""
        self = cls.__new__(cls)
        d = self.__dict__
        d.update(fields)
        d["_log"] = (block, layout, rows)
        d["_acc"] = acc
        return self

    def __getattr__(self, name):  # only called for an attribute not (yet) in __dict__
        d = self.__dict__
        if name in LOG_FIELDS and "_log" in d:
            block, (_, cuts), rows = d["_log"]
            t, x, r, u, f, y, c = (block[a:b] if shape is None else block[a:b].reshape(shape) for a, b, shape in cuts)
            if t.shape[0] != rows:
                t, x, r, u, f, y, c = t[:rows], x[:rows], r[:rows], u[:rows], f[:rows], y[:rows], c[:rows]
            d.update(t=t, q=x[:, :2], qd=x[:, 2:], q_ref=r[:, :2], qd_ref=r[:, 2:], tau=u, disturbance=f,
                     controller_state=c, measured=y)
            return d[name]
        if name == "stats" and "_acc" in d:
            from .layout import stats

            d["stats"] = stats(d["_acc"])
            return d["stats"]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name, value):
        raise AttributeError(f"Result is frozen: cannot assign to {name!r}")

    def __delattr__(self, name):
        raise AttributeError(f"Result is frozen: cannot delete {name!r}")

    def __repr__(self):
        shown = ", ".join(f"{k}={getattr(self, k)!r}" for k in _FIELDS if k not in ("stats", "scenario"))
        return f"Result({shown})"

    def __getstate__(self):
        return {k: getattr(self, k) for k in _FIELDS}

    def __setstate__(self, state):
        self.__dict__.update(state)

    @property
    def x(self) -> np.ndarray:
        """(N, 4) state ``[q1, q2, qd1, qd2]``."""
        return np.hstack([self.q, self.qd])

    @property
    def error(self) -> np.ndarray:
        """(N, 2) tracking error ``q - q_ref`` [rad]."""
        return self.q - self.q_ref

    # the metrics over every sample, by the names BatchResult gives them (kneelab.metrics reads the same)
    rms_error = _metric("rms_error", "(2,) RMS of q - q_ref over every sample [rad].")
    max_abs_error = _metric("max_abs_error", "(2,) largest |q - q_ref| [rad].")
    rms_torque = _metric("rms_torque", "(2,) RMS of the applied torque [N m].")
    rms_torque_rate = _metric("rms_torque_rate", "(2,) RMS of the torque's rate over control samples [N m/s].")
    saturated_fraction = _metric("saturated_fraction", "(2,) share of samples with the torque at its limit.")
    rms_knee_error = _metric("rms_knee_error", "RMS of the knee angle's (q1 - q2) error [rad].", scalar=True)

    def state(self, name: str) -> np.ndarray:
        """One named column of the controller's state, e.g. ``result.state("Fhat1")``."""
        if name not in self.state_names:
            from .errors import ConfigError

            raise ConfigError(f"the controller has no state {name!r}; it has {list(self.state_names) or 'none'}")
        return self.controller_state[:, self.state_names.index(name)]

    @property
    def estimate(self) -> np.ndarray:
        """(N, 2) disturbance estimate F^ of an adaptive or observer-based controller (zeros otherwise)."""
        if "Fhat1" in self.state_names:
            return np.column_stack([self.state("Fhat1"), self.state("Fhat2")])
        return np.zeros_like(self.q)

    @property
    def percent(self) -> np.ndarray | None:
        """(N,) gait-cycle percent (0 at heel strike) for a gait reference, else None."""
        T = getattr(self.scenario.reference, "cycle_period", None) if self.scenario is not None else None
        if T is None:
            return None
        return 100.0 * np.mod(self.t, T) / T

    def columns(self) -> tuple[str, ...]:
        extra = ("percent",) if self.percent is not None else ()
        return CSV_COLUMNS + tuple(self.state_names) + MEASURED_COLUMNS + extra

    def table(self) -> np.ndarray:
        """(N, len(columns())) in the order of :meth:`columns`."""
        cols = [self.t, self.q, self.qd, self.q_ref, self.tau, self.qd_ref, self.disturbance, self.controller_state, self.measured]
        pct = self.percent
        if pct is not None:
            cols.append(pct)
        return np.column_stack(cols)

    def to_csv(self) -> str:
        buf = io.StringIO()
        np.savetxt(buf, self.table(), delimiter=",", header=",".join(self.columns()), comments="", fmt="%.17g")
        return buf.getvalue()


@dataclass(frozen=True, eq=False)
class BatchResult:
    """n runs of one scenario (:func:`kneelab.simulate_batch`). Per-joint metrics are (n, 2) over
    every sample of each run, in SI units; a run that diverged has NaN metrics, ``success`` False
    and its ``failure_time``. ``params``/``plant`` echo what varied, ``seeds`` (n,) the seeds."""

    success: np.ndarray  #: (n,) bool
    failure_time: np.ndarray  #: (n,) [s], NaN where the run completed
    rms_error: np.ndarray  #: (n, 2) [rad]
    max_abs_error: np.ndarray  #: (n, 2) [rad] (Result's name; ``max_error`` is the old one)
    rms_torque: np.ndarray  #: (n, 2) [N m]
    rms_torque_rate: np.ndarray  #: (n, 2) [N m/s], over control samples
    saturated_fraction: np.ndarray  #: (n, 2)
    seeds: np.ndarray  #: (n,)
    rms_knee_error: np.ndarray = None  #: (n,) [rad] RMS of the knee angle's (q1 - q2) error
    params: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.success)

    @property
    def max_error(self) -> np.ndarray:
        """The old name of :attr:`max_abs_error` (kept for scripts written before 0.3)."""
        return self.max_abs_error

    @property
    def status(self) -> list[str]:
        """``"ok"`` or ``"diverged at t = ... s"`` per run."""
        return ["ok" if ok else f"diverged at t = {ft:.6g} s" for ok, ft in zip(self.success, self.failure_time)]

    @property
    def n_diverged(self) -> int:
        return int(np.sum(~self.success))
