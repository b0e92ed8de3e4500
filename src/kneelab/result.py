"""The outcome of one simulation: time-first arrays, SI units, and whether it succeeded."""

from __future__ import annotations

import io
from dataclasses import dataclass, field

import numpy as np

CSV_COLUMNS = ("t", "q1", "q2", "qd1", "qd2", "q1_ref", "q2_ref", "tau1", "tau2")


@dataclass(frozen=True, eq=False)
class Result:
    """Arrays are time-first: ``t`` (N,), the others (N, 2) unless said.

    ``tau`` is the saturated torque applied from ``t[k]`` to ``t[k+1]`` (zero-order hold),
    ``disturbance`` the true F at ``t[k]``, ``controller_state`` (N, n) the controller's state
    *in force* at ``t[k]`` (for ABC: the estimate F^ used at the last sample). A run that
    diverged has ``success = False``; its arrays end at the last finite state and
    ``failure_time``/``failure_state`` say where it stopped.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    tau: np.ndarray
    disturbance: np.ndarray
    controller_state: np.ndarray
    success: bool
    message: str
    engine: str
    failure_time: float | None = None
    failure_state: np.ndarray | None = None
    scenario: object = field(default=None, repr=False)

    @property
    def x(self) -> np.ndarray:
        """(N, 4) state ``[q1, q2, qd1, qd2]``."""
        return np.hstack([self.q, self.qd])

    @property
    def error(self) -> np.ndarray:
        """(N, 2) tracking error ``q - q_ref`` [rad]."""
        return self.q - self.q_ref

    @property
    def estimate(self) -> np.ndarray:
        """(N, 2) disturbance estimate F^ of an adaptive controller (zeros otherwise)."""
        if self.controller_state.shape[1] == 2:
            return self.controller_state
        return np.zeros_like(self.q)

    def table(self) -> np.ndarray:
        """(N, 9) in the order of :data:`CSV_COLUMNS`."""
        return np.column_stack([self.t, self.q, self.qd, self.q_ref[:, 0], self.q_ref[:, 1], self.tau])

    def to_csv(self) -> str:
        buf = io.StringIO()
        np.savetxt(buf, self.table(), delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.17g")
        return buf.getvalue()
