"""Software in the loop: the runtime controller and its supervisor drive a simulated leg through an
actuator interface, tick by tick, on an injected clock.

* :class:`SimulatedLeg` is the actuator: ``read()`` gives what the sensors measure now (the
  scenario's sensor model, its noise stream), ``command(tau)`` holds a torque, ``advance()``
  integrates the leg over one control period (the engine's RK4, its disturbances, its knee-only
  mode), ``f`` is the load at the first step of the last ``advance`` and ``load()`` the load now. It
  also reads a redundant angle per joint (a motor-side encoder: the true angle), which
  the supervisor uses only with ``redundant_encoder = true`` (the default).
* :func:`run_loop` is the loop a device runs: read, (inject faults), ``ctl.step``, command, wait
  for the next tick. With :class:`SimClock` it runs as fast as the machine allows; with
  :class:`WallClock` at wall-clock pace (``kneelab run --realtime``), recording when each tick
  started and how long its work took.

With no faults and a supervisor that lets the torque through, a SIL run is the engine's run of
the same scenario, bit for bit (tested): what the simulator predicts is what the loop does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..engine.rng import WORDS
from ..errors import ConfigError


class SimClock:
    """Simulated time: ``sleep_until`` jumps to the deadline at once."""

    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep_until(self, t: float) -> None:
        if t > self.now:
            self.now = t



class WallClock:
    """``time.monotonic`` from the start, sleeping to each deadline (the last 0.5 ms spun)."""

    SPIN = 5e-4

    def __init__(self):
        self.t0 = time.monotonic()

    def __call__(self) -> float:
        return time.monotonic() - self.t0

    def sleep_until(self, t: float) -> None:
        while True:
            d = t - self()
            if d <= 0:
                return
            if d > self.SPIN:
                time.sleep(d - self.SPIN)


class SimulatedLeg:
    """The scenario's plant behind an actuator interface (see the module docstring)."""

    def __init__(self, scenario):
        from ..engine import leg_engine
        from ..seeds import seed32

        self.scenario = sc = scenario
        p, self._mod = leg_engine(sc)  # measure and advance: the loop's run is not compiled for the leg
        self._pp = np.ascontiguousarray(p.pp)
        self._pr = p.pr
        self._ps = p.ps
        self._pds = p.pds
        self._ss0 = p.ss0
        self._x0 = np.asarray(p.x0, dtype=float)
        self.dt, self.nsub, self.period = sc.dt, sc.steps_per_control, sc.control_period
        self.vmax = sc.max_velocity
        self._seed = seed32(sc.seed)
        self.knee = sc.model.actuated == "knee"
        self.reset()
        # compile (or load from the cache) measure and advance now, not at a real-time loop's first tick
        self.read()
        self.advance()
        self.reset()

    def reset(self):
        self.x = self._x0.copy()
        self.k = 0
        self.u = np.zeros(2)
        self.f = np.zeros(2)
        self.ss = self._ss0.copy()
        self.rng = np.empty(WORDS, dtype=np.uint64)  # the sensors' random stream, seeded as a run's
        self._y = np.zeros(4)
        self.failed = None
        self._mod.seed(self.rng, self._seed)

    @property
    def t(self) -> float:
        return self.k * self.dt

    def read(self):
        """(t, q (2,), qd (2,), q_redundant (2,)) measured now."""
        self._mod.measure(self._pr, self._ps, self.ss, self.rng, self.t, self.x, self.period, self._y)
        return self.t, self._y[:2].copy(), self._y[2:].copy(), self.x[:2].copy()

    def command(self, tau) -> None:
        self.u[0] = 0.0 if self.knee else float(tau[0])
        self.u[1] = float(tau[1])

    def load(self):
        """The disturbance (2,) on the leg now (the load a step from here would start with; the
        step itself is taken on a copy of the state and dropped)."""
        f = np.zeros(2)
        self._mod.advance(self._pp, self._pr, *self._pds, self.x.copy(), self.u[0], self.u[1], self.k, self.dt, 1,
                          self.vmax, f)
        return f

    def advance(self) -> bool:
        """One control period with the held torque; False (and ``failed`` = (t, state)) if the
        leg's state diverged."""
        bad = self._mod.advance(self._pp, self._pr, *self._pds, self.x, self.u[0], self.u[1], self.k, self.dt, self.nsub,
                                self.vmax, self.f)
        if bad >= 0:
            self.failed = (bad * self.dt, self.x.copy())
            self.k = bad
            return False
        self.k += self.nsub
        return True


class LoopLog:
    """The loop's record, one row per tick, in arrays allocated once for the run's ``ticks`` (about
    150 bytes a tick, no Python object per tick): ``t`` (n,) the tick's nominal time [s], ``x``
    (n, 4) the leg's true state at the tick, ``y`` (n, 4) what the controller was given (q, qd),
    ``tau`` (n, 2) the supervised command, ``ctrl`` (n, 2) the controller's own torque (NaN: not
    run), ``cs`` (n, nc) the controller's state in force at the tick, ``start`` (n,) how late the
    tick began on its clock [s], ``work`` (n,) the clock time its work took (read to command) [s];
    ``f`` (n, 2) the disturbance at the tick (one more row once the loop is over). Each is a view
    of the rows written so far."""

    NAMES = ("t", "x", "y", "tau", "ctrl", "cs", "f", "start", "work")
    WIDTHS = {"t": None, "x": 4, "y": 4, "tau": 2, "ctrl": 2, "cs": 0, "f": 2, "start": None, "work": None}

    def __init__(self, ticks: int = 0, nc: int = 0):
        self.arrays = {k: np.empty(ticks if w is None else (ticks, nc if k == "cs" else w)) for k, w in self.WIDTHS.items()}
        self.rows = 0  #: rows written of every array but f
        self.f_rows = 0  #: rows written of f

    def __getattr__(self, name):
        if name in LoopLog.NAMES:
            return self.arrays[name][: self.f_rows if name == "f" else self.rows]
        raise AttributeError(name)

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())


def run_loop(ctl, leg, duration: float, clock=None, faults=(), progress=None) -> LoopLog:
    """Run ``ctl`` on ``leg`` for ``duration`` seconds of ticks (see the module docstring)."""
    from .faults import Injector

    clock = clock if clock is not None else SimClock()
    ctl.clock = clock
    period = leg.period
    n = int(round(duration / period))
    inj = Injector(faults, period, getattr(leg.scenario.sensors, "velocity", "measured") == "differentiated")
    log = LoopLog(n + 1, len(ctl.controller_state))
    import gc

    paused = isinstance(clock, WallClock) and gc.isenabled()
    if paused:  # a collection in the middle of a tick is a missed deadline: none during a real-time loop
        gc.disable()
    try:
        _ticks(ctl, leg, n, period, clock, inj, log, progress)
    finally:
        if paused:
            gc.enable()
    log.arrays["f"][log.f_rows] = leg.load()  # the load at the last tick (each advance gave the one at its first step)
    log.f_rows += 1
    return log


def _ticks(ctl, leg, n, period, clock, inj, log, progress):
    a = log.arrays
    T, X, Y, TAU, CTRL, CS, F, START, WORK = (a[k] for k in LoopLog.NAMES)
    t0 = clock()
    for i in range(n + 1):
        deadline = t0 + i * period
        clock.sleep_until(deadline)
        start = clock()
        cs = ctl.controller_state
        t, q, qd, qa = leg.read()
        ts, qm, qdm, qam, late, error = inj.apply(t, q, qd, qa)
        if error:
            tau = ctl.step_error(ts, qm, qdm, late=bool(late), due=deadline)
        else:
            tau = ctl.step(ts, qm, qdm, qam, late=True if late else None, event_time=t, due=deadline)
        ctrl = ctl.last_controller_torque
        leg.command(tau)
        WORK[i] = clock() - start
        # the tick's row, written after its work is timed (writing takes a few microseconds)
        START[i] = start - deadline
        CS[i] = cs
        T[i] = t
        X[i] = leg.x
        Y[i] = (*qm, *qdm)
        TAU[i] = tau
        CTRL[i] = ctrl
        log.rows = i + 1
        if i == n:
            break
        ok = leg.advance()
        F[i] = leg.f
        log.f_rows = i + 1
        if not ok:
            break
        if progress is not None:
            progress(1)


def check_rate(rate: float, scenario) -> float:
    """The control period of ``--rate`` Hz, refused when it is not a multiple of the scenario's dt
    or when this machine cannot hold it (a tick's work measured here, before the run)."""
    if isinstance(rate, bool) or not (isinstance(rate, (int, float)) and 1 <= rate <= 20_000):
        raise ConfigError(f"--rate {rate!r} must be a number of Hz from 1 to 20000")
    period = 1.0 / rate
    steps = period / scenario.dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
        raise ConfigError(
            f"--rate {rate:g} Hz: the control period {period:g} s is not a whole multiple of the scenario's "
            f"dt = {scenario.dt:g} s; choose a rate such as {1.0 / scenario.dt / max(1, round(steps)):g} Hz"
        )
    return period


def _stats(t, q, ref, tau, period, lim, knee):
    """The metrics' sums over the ticks (the engine's are over every integration step)."""
    e = q - ref[:, :2]
    n = len(t)
    rate = np.diff(tau, axis=0) / period if n > 1 else np.zeros((0, 2))
    sat = np.abs(tau) >= lim * (1.0 - 1e-12)
    if knee:
        sat[:, 0] = False
    return {
        "rms_error": np.sqrt(np.mean(e * e, axis=0)), "max_abs_error": np.max(np.abs(e), axis=0),
        "rms_torque": np.sqrt(np.mean(tau * tau, axis=0)),
        "rms_torque_rate": np.sqrt(np.mean(rate * rate, axis=0)) if len(rate) else np.zeros(2),
        "saturated_fraction": np.mean(sat, axis=0), "rms_knee_error": float(np.sqrt(np.mean((e[:, 0] - e[:, 1]) ** 2))),
        "samples": n,
    }


def _hip_torques(pp, x, qdd1, tau2, f):
    """The hip torque the wearer supplies for the prescribed thigh motion at each logged state
    (M11 qdd1 + M12 qdd2 + n1 + F1, with the knee's qdd2 under the applied torque tau2 - F2), the
    compiled engine's formula (``model._kernels.hip_torque``); a non-finite torque gives NaN."""
    from ..model._kernels import accel_knee, hip_torque

    out = np.full(len(x), np.nan)
    for i in range(len(x)):
        if np.isfinite(tau2[i]):
            x1, x2, v1, v2 = x[i]
            a2 = accel_knee(pp, x1, x2, v1, v2, tau2[i] - f[i, 1], qdd1[i])
            out[i] = hip_torque(pp, x1, x2, v1, v2, qdd1[i], a2, f[i, 0])
    return out


def result_of(scenario, log: LoopLog, ctl, leg, faults=()):
    """A :class:`kneelab.Result` of the loop's ticks (one row per tick), with ``events`` and the
    fault metrics in ``extra``."""
    from ..result import Result
    from .faults import score

    t = log.t
    x = log.x
    kern, pr = type(scenario.reference).kernel, scenario.reference.pack()
    ref6 = np.empty((len(t), 6))
    for i, tk in enumerate(t.tolist()):
        ref6[i] = kern(pr, tk)[:6]
    ref = ref6[:, :4]
    tau = log.tau
    f = log.f[: len(t)]
    if leg.knee:  # the wearer's hip torque at each tick, as the compiled engine logs it in tau1
        tau = tau.copy()
        tau[:, 0] = _hip_torques(np.ascontiguousarray(scenario.true_plant.packed()), x, ref6[:, 4], tau[:, 1], f)
    ok = leg.failed is None
    msg = f"completed {scenario.duration:g} s (tick by tick, {1 / leg.period:g} Hz)" if ok else (
        f"diverged at t = {leg.failed[0]:.6g} s, state {leg.failed[1].tolist()}")
    stats = _stats(t, x[:, :2], ref, np.nan_to_num(tau), leg.period, ctl.limit, leg.knee)
    cs = log.cs[: len(t)]
    r = Result(t, x[:, :2], x[:, 2:], ref[:, :2], ref[:, 2:], tau, f, cs, log.y,
               ok, msg, "sil", tuple(ctl.state_names), stats, None if ok else leg.failed[0], None if ok else leg.failed[1], scenario)
    return r, score(faults, ctl.events, leg.period)


@dataclass
class SilRun:
    """A software-in-the-loop run: the Result (one row per tick), the supervisor's events, the
    fault metrics, and the loop's timing."""

    result: object
    events: list
    fault_metrics: dict
    log: LoopLog
    period: float
    realtime: bool
    missed_deadlines: int = 0  #: ticks the watchdog called late: the one count of missed deadlines

    def events_csv(self) -> str:
        lines = ["t,kind,joint,value,action"]
        for e in self.events:
            lines.append(f"{e.t!r},{e.kind},{e.joint},{e.value!r},{e.action}")
        return "\n".join(lines) + "\n"

    def timing(self) -> dict:
        """Loop-period jitter (how late each tick started) p50/p99/max [s], missed deadlines (the
        ticks the supervisor's watchdog called late, by its one threshold: started more than
        ``deadline_tolerance`` periods after their scheduled time; each is a ``deadline-miss`` event in
        ``events``, unless another event took that tick's place or the safe mode had latched on missed deadlines), and the loop's CPU share (its
        work over the wall time)."""
        late = np.asarray(self.log.start)
        work = np.asarray(self.log.work)
        missed = int(self.missed_deadlines)
        total = len(late) * self.period
        return {
            "ticks": len(late), "period_s": self.period, "realtime": self.realtime,
            "jitter_p50_s": float(np.percentile(late, 50)) if len(late) else 0.0,
            "jitter_p99_s": float(np.percentile(late, 99)) if len(late) else 0.0,
            "jitter_max_s": float(np.max(late)) if len(late) else 0.0,
            "work_p50_s": float(np.percentile(work, 50)) if len(work) else 0.0,
            "work_max_s": float(np.max(work)) if len(work) else 0.0,
            "missed_deadlines": missed, "cpu_share": float(np.sum(work) / total) if total else 0.0,
        }

    def timing_csv(self) -> str:
        lines = ["tick,t,start_late_s,work_s"]
        for i, (t, a, w) in enumerate(zip(self.log.t.tolist(), self.log.start.tolist(), self.log.work.tolist())):
            lines.append(f"{i},{t!r},{a!r},{w!r}")
        return "\n".join(lines) + "\n"


def simulate_sil(scenario, *, supervisor=None, faults=None, realtime: bool = False, rate: float | None = None,
                 duration: float | None = None, clock=None, progress: bool = False) -> SilRun:
    """Run ``scenario`` (a Scenario, or a :class:`kneelab.Experiment` with its supervisor and faults)
    tick by tick: its controller in a :class:`RuntimeController` behind ``supervisor`` (the default
    one if none), ``faults`` injected, on the simulated leg; ``rate`` [Hz] overrides its control
    rate, ``duration`` [s] its length; ``realtime`` paces the loop by the wall clock."""
    from .core import RuntimeController, unpack
    from .faults import Fault

    sc, supervisor, faults = unpack(scenario, supervisor, faults)
    changes = {}
    if rate is not None:
        changes["control_period"] = check_rate(rate, sc)
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0 < duration <= 86400):
            raise ConfigError(f"--duration {duration!r} must be a number of seconds from 0 to 86400")
        changes["duration"] = float(duration)
    if changes:
        sc = sc.replace(**changes)
    for i, f in enumerate(faults):
        if not isinstance(f, Fault):
            raise ConfigError(f"fault {str(f)[:80]!r} is not a kneelab.runtime.faults.Fault")
        if f.time >= sc.duration:
            raise ConfigError(f"fault[{i}].time = {f.time:g} s is outside the run (duration = {sc.duration:g} s); "
                              "give a time before the end")
    ctl = RuntimeController(sc, supervisor=supervisor, clock=clock or time.monotonic)
    leg = SimulatedLeg(sc)
    if clock is None:
        clock = WallClock() if realtime else SimClock()
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=int(round(sc.duration / leg.period)), unit="tick", desc="run", leave=False,
                   disable=not sys.stderr.isatty())
    try:
        log = run_loop(ctl, leg, sc.duration, clock=clock, faults=faults, progress=bar.update if bar else None)
    finally:
        if bar is not None:
            bar.close()
    result, fm = result_of(sc, log, ctl, leg, faults)
    return SilRun(result, list(ctl.events), fm, log, leg.period, realtime, ctl.missed_deadlines)


TIMING_LINE_BYTES = 200  #: a timing.csv line: its Python str in the list of lines and its share of the joined text
MEMORY_BASE = 4 * 2**20  #: what a run needs besides its rows (small arrays, the events) [bytes]


def ticks_of(scenario) -> int:
    """The rows of a SIL run: one per tick, both ends included."""
    sc = getattr(scenario, "scenario", scenario)
    return int(round(sc.duration / sc.control_period)) + 1


def memory_per_tick(scenario) -> int:
    """Bytes per tick of ``kneelab run`` (:func:`memory_estimate`)."""
    from ..engine import CSV_CHARS
    from ..result import CSV_COLUMNS, MEASURED_COLUMNS

    sc = getattr(scenario, "scenario", scenario)
    nc = len(sc.controller.state_names)
    gait = getattr(sc.reference, "cycle_period", None) is not None
    cols = len(CSV_COLUMNS) + nc + len(MEASURED_COLUMNS) + gait
    loop = 8 * (17 + nc) + 8 * 6  # LoopLog's rows and the reference (up to 6 numbers a tick)
    table = cols * (8 + 2 * CSV_CHARS) + 24 * gait
    return loop + table + TIMING_LINE_BYTES


def memory_estimate(scenario) -> int:
    """An upper bound of the peak memory [bytes] of ``kneelab run`` for ``scenario`` (a Scenario or
    an Experiment), one row per tick: the loop's arrays and the reference per tick, the result
    table's copy and its CSV text twice (as :func:`kneelab.engine.memory_estimate` counts them for
    ``kneelab simulate``), and ``timing.csv``'s lines and text; checked against a measured peak in
    the tests."""
    return int(ticks_of(scenario) * memory_per_tick(scenario) + MEMORY_BASE)


PREFLIGHT_TICKS = 200
PREFLIGHT_SHARE = 0.8  #: a tick's work (p99) may take at most this share of the period
PREFLIGHT_SECONDS = 0.25  #: the paced trial's length (at least PREFLIGHT_TICKS ticks)
PREFLIGHT_LATE_SHARE = 0.2  #: the share of the paced trial's ticks the watchdog may call late


def preflight(scenario, supervisor=None, clock=None) -> dict:
    """Refuse (ConfigError) a control rate this machine cannot hold, before a real-time run, in two
    trials: ``PREFLIGHT_TICKS`` ticks of the loop's work back to back (its p99 above
    ``PREFLIGHT_SHARE`` of the period is refused), then the loop paced by the wall clock (``clock``,
    default a :class:`WallClock`) for ``PREFLIGHT_SECONDS``, which sees what the work alone does not:
    the wake-up latency of the sleep and the scheduler's stalls. More than ``PREFLIGHT_LATE_SHARE``
    of its ticks called late by the watchdog (its one threshold) is refused."""
    import gc

    from .core import RuntimeController, unpack

    sc, supervisor, _faults = unpack(scenario, supervisor)
    ctl = RuntimeController(sc, supervisor=supervisor, clock=WallClock())
    leg = SimulatedLeg(sc)
    real = []
    n = min(PREFLIGHT_TICKS, int(round(sc.duration / sc.control_period)))
    for _ in range(max(n, 10)):
        a = time.perf_counter()
        t, q, qd, qa = leg.read()
        leg.command(ctl.step(t, q, qd, qa, late=False))
        leg.advance()
        real.append(time.perf_counter() - a)
    p99 = float(np.percentile(real, 99))
    period = sc.control_period
    if p99 > PREFLIGHT_SHARE * period:
        raise ConfigError(
            f"this machine cannot hold {1 / period:g} Hz: one tick (read, control, command, integrate) takes "
            f"{p99 * 1e6:.0f} us (p99 of {len(real)}) here and the period is {period * 1e6:.0f} us; lower --rate"
        )
    clock = clock if clock is not None else WallClock()
    m = max(PREFLIGHT_TICKS, int(PREFLIGHT_SECONDS / period))
    leg.reset()
    ctl.reset()
    ctl.clock = clock
    paused = gc.isenabled()
    if paused:
        gc.disable()
    try:
        t0 = clock()
        for i in range(m):
            clock.sleep_until(t0 + i * period)
            t, q, qd, qa = leg.read()
            leg.command(ctl.step(t, q, qd, qa, due=t0 + i * period))
            if not leg.advance():
                leg.reset()
    finally:
        if paused:
            gc.enable()
    late = ctl.missed_deadlines
    if late > PREFLIGHT_LATE_SHARE * m:
        raise ConfigError(
            f"this machine cannot hold {1 / period:g} Hz: in a paced trial of {m} ticks, {late} "
            f"({100 * late / m:.0f} %) started more than {ctl.tolerance:g} periods after their scheduled time "
            f"(the sleep's wake-up latency and the scheduler's stalls, not the tick's work); lower --rate"
        )
    return {"tick_p99_s": p99, "tick_p50_s": float(np.median(real)), "paced_late_share": late / m}
