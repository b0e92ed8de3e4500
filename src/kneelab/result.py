"""The outcome of one simulation (time-first arrays, SI units, whether it succeeded), and of a
batch of runs."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError

#: the first columns of result.csv, always present (kept in this order for scripts that index them)
CSV_COLUMNS = ("t", "q1", "q2", "qd1", "qd2", "q1_ref", "q2_ref", "tau1", "tau2",
               "qd1_ref", "qd2_ref", "F1", "F2")
MEASURED_COLUMNS = ("y_q1", "y_q2", "y_qd1", "y_qd2")
#: the last columns of result.csv for a walk whose speed changes: the wearer's true phase [cycles] and speed [m/s]
TRUTH_COLUMNS = ("phase", "speed")

#: ``kneelab simulate --format`` -> the file it writes (and the one :meth:`Result.from_dir` reads)
RESULT_FILES = {"csv": "result.csv", "npz": "result.npz"}
#: rows formatted at a time by :meth:`Result.write_csv` (the text of one chunk is in memory at once)
CSV_CHUNK_ROWS = 8192
NPZ_VERSION = 1  #: the ``version`` array of a result.npz
#: result.npz's arrays: name -> number of columns (None: (N,); -1: the controller's states)
NPZ_ARRAYS = {"t": None, "q": 2, "qd": 2, "q_ref": 2, "qd_ref": 2, "tau": 2, "disturbance": 2,
              "controller_state": -1, "measured": 4}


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
        """One line: the scenario and controller, the samples and the time they span, the outcome and
        the headline metrics (the arrays are attributes: ``result.q``, ...)."""
        sc = self.scenario
        who = f"{sc.name!r}, controller={sc.controller.type_name!r}" if sc is not None else "from a file"
        n = len(self.t)
        span = f"{float(self.t[-1] - self.t[0]):.6g} s" if n else "0 s"
        outcome = "ok" if self.success else (
            f"diverged at t = {self.failure_time:.6g} s" if self.failure_time is not None else "failed")
        shown = [who, f"{n} samples over {span}", outcome]
        if self.stats:
            shown.append("rms_error=[" + ", ".join(_num(v) for v in self.rms_error) + "] rad")
            shown.append("rms_torque=[" + ", ".join(_num(v) for v in self.rms_torque) + "] N m")
        return f"Result({', '.join(shown)})"

    def to_pandas(self):
        """A ``pandas.DataFrame`` with result.csv's columns (:meth:`columns`, ``t`` [s] the first of them,
        not the index: the index is the sample number 0 ... N-1) and its numbers (:meth:`table`), bit for
        bit. Needs pandas: ``pip install 'kneelab[pandas]'``."""
        pd = _pandas("Result.to_pandas()")
        return pd.DataFrame(self.table(), columns=list(self.columns()))

    def plot(self, figsize=(10.0, 6.0)):
        """A matplotlib ``Figure`` of the run: per link (columns) the angle and its reference [deg] (top
        row) and the applied torque [N m] (bottom row). Drawn without pyplot (nothing is shown, nothing
        is left in pyplot's figure list; it works headless); save it with ``fig.savefig("plot.png")``.
        A notebook shows it as the cell's value (:class:`ResultFigure`), pyplot imported or not."""
        deg = 180.0 / math.pi
        fig = _figure_class()(figsize=figsize, layout="constrained")
        axes = fig.subplots(2, 2, sharex=True, squeeze=False)
        knee = self.scenario is not None and self.scenario.model.actuated == "knee"
        for j in range(2):
            a = axes[0, j]
            a.plot(self.t, self.q[:, j] * deg, label=rf"$\theta_{j + 1}$")
            a.plot(self.t, self.q_ref[:, j] * deg, "--", label=rf"$\theta_{{{j + 1},d}}$")
            a.set_ylabel(rf"$\theta_{j + 1}$ [deg]")
            a.set_title(f"link {j + 1}")
            a.legend(fontsize=8, loc="upper right")
            b = axes[1, j]
            b.plot(self.t, self.tau[:, j], color="C2", label=rf"$\tau_{j + 1}$")
            b.set_ylabel(rf"$\tau_{j + 1}$ [N$\,$m]")
            b.set_xlabel(r"$t$ [s]")
            if knee and j == 0:
                b.set_title("hip torque the wearer supplies (computed, not applied)", fontsize=9)
        sc = self.scenario
        head = f"{sc.name}: {sc.controller.type_name}" if sc is not None else "kneelab run"
        if not self.success:
            head += f" ({_short_message(self.message)})"
        fig.suptitle(head)
        return fig

    def __getstate__(self):
        state = {k: getattr(self, k) for k in _FIELDS}
        for k in ("_percent", "_truth"):
            if k in self.__dict__:
                state[k] = self.__dict__[k]
        return state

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

    def _cycle_period(self):
        return getattr(self.scenario.reference, "cycle_period", None) if self.scenario is not None else None

    def _has_percent(self) -> bool:
        if "_percent" in self.__dict__:  # read from a file (from_dir): the file's column, or none
            return self.__dict__["_percent"] is not None
        return self._cycle_period() is not None

    def _percent_rows(self, a: int, b: int) -> np.ndarray:
        if "_percent" in self.__dict__:
            return self.__dict__["_percent"][a:b]
        T = self._cycle_period()
        return 100.0 * np.mod(self.t[a:b], T) / T

    @property
    def percent(self) -> np.ndarray | None:
        """(N,) gait-cycle percent (0 at heel strike) for a gait reference, else None (a result read
        by :meth:`from_dir` has the file's column)."""
        return self._percent_rows(0, len(self.t)) if self._has_percent() else None

    def _has_truth(self) -> bool:
        """Whether the run has the wearer's true phase and speed: a ``speed_profile`` walk (docs/phase.md)."""
        if "_truth" in self.__dict__:
            return self.__dict__["_truth"] is not None
        return self.scenario is not None and getattr(self.scenario.reference, "speed_profile", None) is not None

    def _truth_rows(self, a: int, b: int):
        if "_truth" in self.__dict__:
            ph, v = self.__dict__["_truth"]
            return ph[a:b], v[a:b]
        return self.scenario.reference.truth(self.t[a:b])

    @property
    def phase(self) -> np.ndarray | None:
        """(N,) the wearer's true phase [cycles, [0, 1), 0 = heel strike] at ``t`` for a ``speed_profile``
        walk, else None (docs/phase.md)."""
        return self._truth_rows(0, len(self.t))[0] if self._has_truth() else None

    @property
    def speed(self) -> np.ndarray | None:
        """(N,) the wearer's true walking speed [m/s] at ``t`` for a ``speed_profile`` walk, else None."""
        return self._truth_rows(0, len(self.t))[1] if self._has_truth() else None

    def columns(self) -> tuple[str, ...]:
        extra = ("percent",) if self._has_percent() else ()
        extra += TRUTH_COLUMNS if self._has_truth() else ()
        return CSV_COLUMNS + tuple(self.state_names) + MEASURED_COLUMNS + extra

    def _rows(self, a: int, b: int) -> np.ndarray:
        """Rows a to b of :meth:`table` (elementwise the same numbers, whatever the cut)."""
        cols = [c[a:b] for c in (self.t, self.q, self.qd, self.q_ref, self.tau, self.qd_ref, self.disturbance,
                                 self.controller_state, self.measured)]
        if self._has_percent():
            cols.append(self._percent_rows(a, b))
        if self._has_truth():
            cols.extend(self._truth_rows(a, b))
        return np.column_stack(cols)

    def table(self) -> np.ndarray:
        """(N, len(columns())) in the order of :meth:`columns`."""
        return self._rows(0, len(self.t))

    def write_csv(self, fh, chunk_rows: int = CSV_CHUNK_ROWS) -> None:
        """Write result.csv's bytes to the binary file ``fh``, ``chunk_rows`` rows at a time: the text
        ``numpy.savetxt(fmt="%.17g", delimiter=",")`` gives :meth:`table` under a header of
        :meth:`columns` (every number read back gives the same float64), made by
        :mod:`kneelab.csvtext` in bounded memory (:func:`stream_bytes`): by its compiled formatter,
        or for a short table on a new installation by Python's ``%`` (:func:`kneelab.csvtext.use_compiled`)."""
        from .csvtext import buffer_size, format_block, use_compiled

        fh.write((",".join(self.columns()) + "\n").encode("utf-8"))
        n = len(self.t)
        rows = max(1, int(chunk_rows))
        width = len(self.columns())
        compiled = use_compiled(n * width)
        buf = np.empty(buffer_size(min(rows, n), width), np.uint8) if compiled else None
        for a in range(0, n, rows):
            fh.write(format_block(self._rows(a, min(a + rows, n)), buf, compiled=compiled))

    def to_csv(self) -> str:
        """result.csv's text (:meth:`write_csv`) as one string."""
        import io

        buf = io.BytesIO()
        self.write_csv(buf)
        return buf.getvalue().decode("utf-8")

    def write_npz(self, fh) -> None:
        """Write result.npz to the binary file ``fh``: an uncompressed numpy ``.npz`` (no pickles) of
        float64 arrays ``t`` (N,), ``q``, ``qd``, ``q_ref``, ``qd_ref``, ``tau``, ``disturbance``
        (N, 2), ``controller_state`` (N, n), ``measured`` (N, 4), ``percent`` (N,) for a gait
        reference, the strings ``state_names`` (n,) and ``version`` (1). The same numbers as
        result.csv, bit for bit."""
        arrays = {k: np.asarray(getattr(self, k), dtype=np.float64) for k in NPZ_ARRAYS}
        arrays["state_names"] = np.array(list(self.state_names), dtype=str)
        if self._has_percent():
            arrays["percent"] = np.asarray(self.percent, dtype=np.float64)
        if self._has_truth():
            arrays["phase"], arrays["speed"] = (np.asarray(a, dtype=np.float64) for a in self._truth_rows(0, len(self.t)))
        arrays["version"] = np.array(NPZ_VERSION)
        np.savez(fh, allow_pickle=False, **arrays)

    def writer(self, format: str):
        """The method writing ``format``'s file (:data:`RESULT_FILES`) to a binary file object."""
        if format not in RESULT_FILES:
            raise ConfigError(f"result format {format!r} is not csv or npz; pass one of those")
        return self.write_csv if format == "csv" else self.write_npz

    @classmethod
    def from_dir(cls, path, format: str | None = None) -> "Result":
        """The result in a folder written by ``kneelab simulate``: its result.csv or result.npz
        (``format`` says which; by default the one there is, and a folder holding both is refused,
        since ``kneelab simulate`` writes one and removes the other) and metrics.json (``success``,
        ``message``, ``engine``, ``stats``, the failure time and state). The arrays are the file's,
        bit for bit; ``scenario`` is None (``kneelab.load_experiment(path / "scenario.toml")`` reads
        it), and a gait run's ``percent`` is the file's column."""
        d = Path(path)
        if not d.is_dir():
            raise ConfigError(f"{str(d)!r} is not a folder; give a folder written by 'kneelab simulate'")
        if format is None:
            have = [f for f, name in RESULT_FILES.items() if (d / name).is_file()]
            if not have:
                raise ConfigError(f"{str(d)!r} has neither result.csv nor result.npz; give a folder written by "
                                  "'kneelab simulate'")
            if len(have) > 1:
                raise ConfigError(f"{str(d)!r} holds both result.csv and result.npz; pass format='csv' or "
                                  "format='npz', or remove the stale one")
            format = have[0]
        elif format not in RESULT_FILES:
            raise ConfigError(f"result format {format!r} is not csv or npz; pass one of those")
        file = d / RESULT_FILES[format]
        if not file.is_file():
            raise ConfigError(f"{str(d)!r} has no {file.name}; give a folder written by 'kneelab simulate "
                              f"--format {format}'")
        meta = _read_metrics(d / "metrics.json")
        arrays, state_names, percent, truth = (_read_csv if format == "csv" else _read_npz)(file)
        fields = dict(failure_time=None, failure_state=None)
        try:
            if not meta["success"]:
                fields = {k: _nan(meta.get(k)) for k in fields}
            stats = {k: _nan(meta[k]) for k in _STATS if k in meta}
            if "samples" in meta:
                stats["samples"] = int(meta["samples"])
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{str(d / 'metrics.json')!r} is not kneelab's metrics.json ({_first_line(exc)})") from None
        self = cls(**arrays, success=bool(meta["success"]), message=str(meta.get("message", "")),
                   engine=str(meta.get("engine", "")), state_names=state_names, stats=stats, **fields)
        self.__dict__["_percent"] = percent
        self.__dict__["_truth"] = truth
        return self


def _figure_class():
    """:class:`ResultFigure`, made when first needed (matplotlib is imported only by plot())."""
    cls = globals().get("_RESULT_FIGURE")
    if cls is None:
        import io

        from matplotlib.figure import Figure

        class ResultFigure(Figure):
            """A matplotlib Figure that a notebook (IPython) shows as a PNG without pyplot: figures drawn
            without pyplot have no display hook unless pyplot's inline backend was set up (then that one
            is used)."""

            def _repr_png_(self):
                buf = io.BytesIO()
                self.savefig(buf, format="png", dpi=100)
                return buf.getvalue()

        ResultFigure.__module__ = __name__  # pickles as kneelab.result.ResultFigure (the module's __getattr__)
        ResultFigure.__qualname__ = "ResultFigure"
        cls = globals()["_RESULT_FIGURE"] = ResultFigure
    return cls


def __getattr__(name):  # kneelab.result.ResultFigure, made when first asked for
    if name == "ResultFigure":
        return _figure_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


PANDAS_HINT = "pip install 'kneelab[pandas]'"  #: what the messages of to_pandas() say when pandas is missing


def _pandas(what: str):
    """pandas, imported when first needed, or a ConfigError naming the extra that installs it."""
    try:
        import pandas
    except ImportError:
        raise ConfigError(f"{what} needs pandas, which is not installed; {PANDAS_HINT}") from None
    return pandas


def _num(v) -> str:
    return f"{float(v):.4g}"


def _short_message(text: str, n: int = 60) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 1] + "\u2026"


#: BatchResult's per-joint metrics, (n, 2) each: the columns ``<name>_1``, ``<name>_2`` of :meth:`BatchResult.run_table`
BATCH_METRICS = ("rms_error", "max_abs_error", "rms_torque", "rms_torque_rate", "saturated_fraction")

_STATS = ("rms_error", "max_abs_error", "rms_torque", "rms_torque_rate", "saturated_fraction", "rms_knee_error")


def stream_bytes(width: int, rows: int = CSV_CHUNK_ROWS) -> int:
    """An upper bound of the memory [bytes] :meth:`Result.write_csv` (one chunk's table and text, for
    ``width`` columns) or :meth:`Result.write_npz` (numpy's 16 MiB copy buffer and its bytes) takes
    beyond the result's own arrays."""
    from .csvtext import buffer_size

    csv = rows * width * 8 * 3 + buffer_size(rows, width)  # the chunk's columns, their stack, a percent chunk
    return int(max(csv, 2 * 16 * 2**20) + 2**20)


def _nan(v):
    """metrics.json's value with its nulls (non-finite numbers) as NaN: a float, an array, or None."""
    if v is None:
        return math.nan
    if isinstance(v, list):
        return np.array([math.nan if x is None else float(x) for x in v])
    return float(v)


def _read_metrics(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"{str(path.parent)!r} has no metrics.json; give a folder written by 'kneelab simulate'")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{str(path)!r} is not kneelab's metrics.json ({exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("success"), bool):
        raise ConfigError(f"{str(path)!r} is not kneelab's metrics.json (it has no true/false \"success\")")
    return meta


def _split(table: np.ndarray, n_states: int) -> dict:
    """Result's arrays from the columns of result.csv (views of ``table``)."""
    c = 13 + n_states
    return dict(t=table[:, 0], q=table[:, 1:3], qd=table[:, 3:5], q_ref=table[:, 5:7], tau=table[:, 7:9],
                qd_ref=table[:, 9:11], disturbance=table[:, 11:13], controller_state=table[:, 13:c],
                measured=table[:, c:c + 4])


def _read_csv(path: Path):
    bad = f"{str(path)!r} is not a kneelab result.csv"
    try:
        with open(path, "rb") as fh:
            head = fh.readline().decode("utf-8").rstrip("\n").split(",")
            truth = tuple(head[-2:]) == TRUTH_COLUMNS
            if truth:
                head = head[:-2]
            if len(head) < len(CSV_COLUMNS) + len(MEASURED_COLUMNS) or tuple(head[:13]) != CSV_COLUMNS:
                raise ConfigError(f"{bad}: its header does not start with {','.join(CSV_COLUMNS)}")
            pct = head[-1] == "percent"
            states = tuple(head[13:len(head) - 4 - pct])
            if tuple(head[len(head) - 4 - pct:len(head) - pct]) != MEASURED_COLUMNS:
                raise ConfigError(f"{bad}: its header has no {','.join(MEASURED_COLUMNS)} after the states")
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # a header without rows: "input contained no data"
                table = np.loadtxt(fh, delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except (ValueError, UnicodeDecodeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{bad} ({_first_line(exc)})") from None
    width = len(head) + 2 * truth
    if table.size == 0:
        table = np.zeros((0, width))
    if table.shape[1] != width:
        raise ConfigError(f"{bad}: its rows have {table.shape[1]} numbers, its header {width} names")
    tail = (table[:, -2], table[:, -1]) if truth else None
    if truth:
        table = table[:, :-2]
    return _split(table, len(states)), states, (table[:, -1] if pct else None), tail


def _read_npz(path: Path):
    import zipfile

    bad = f"{str(path)!r} is not a kneelab result.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise ConfigError(f"{bad}: it is one array, not an .npz archive")
            missing = [k for k in (*NPZ_ARRAYS, "state_names", "version") if k not in z.files]
            if missing:
                raise ConfigError(f"{bad}: it has no {', '.join(missing)}")
            if z["version"].shape != () or int(z["version"]) != NPZ_VERSION:
                raise ConfigError(f"{bad}: version {z['version']!r}, this kneelab reads version {NPZ_VERSION}")
            names = z["state_names"]
            if names.ndim != 1 or (names.size and names.dtype.kind != "U"):
                raise ConfigError(f"{bad}: state_names is not a list of names")
            states = tuple(str(x) for x in names)
            arrays = {k: z[k] for k in NPZ_ARRAYS}
            percent = z["percent"] if "percent" in z.files else None
            truth = (z["phase"], z["speed"]) if "phase" in z.files and "speed" in z.files else None
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{bad} ({_first_line(exc)})") from None
    n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
    for k, cols in NPZ_ARRAYS.items():
        want = (n,) if cols is None else (n, len(states) if cols == -1 else cols)
        if arrays[k].shape != want or arrays[k].dtype != np.float64:
            raise ConfigError(f"{bad}: {k} has shape {arrays[k].shape} and type {arrays[k].dtype}, not {want} float64")
    if percent is not None and (percent.shape != (n,) or percent.dtype != np.float64):
        raise ConfigError(f"{bad}: percent has shape {percent.shape}, not ({n},) float64")
    if truth is not None and any(a.shape != (n,) or a.dtype != np.float64 for a in truth):
        raise ConfigError(f"{bad}: phase and speed must have shape ({n},) float64")
    return arrays, states, percent, truth


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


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
    #: the scenario the batch ran (None for a BatchResult built by hand): :meth:`scenario_of` and :meth:`result` need it
    scenario: object = field(default=None, repr=False)
    #: the function that runs one member (``kneelab.simulate``, given by ``simulate_batch``): :meth:`result` calls it
    rerun: object = field(default=None, repr=False)

    def __len__(self):
        return len(self.success)

    def __repr__(self):
        """One line: the scenario, the runs and how many diverged, what varied, the median RMS error."""
        n = len(self)
        who = f"{self.scenario.name!r}, " if self.scenario is not None else ""
        varied = [*self.params, *self.plant] + (["seeds"] if len(set(np.asarray(self.seeds).tolist())) > 1 else [])
        shown = [f"{who}{n} runs", f"{self.n_diverged} diverged", f"varied: {', '.join(varied) or 'nothing'}"]
        ok = np.asarray(self.success, dtype=bool)
        if ok.any():
            med = np.median(np.asarray(self.rms_error)[ok], axis=0)
            shown.append("median rms_error=[" + ", ".join(_num(v) for v in med) + "] rad")
        return f"BatchResult({', '.join(shown)})"

    @classmethod
    def join(cls, parts) -> "BatchResult":
        """One BatchResult of ``parts`` (batches of one scenario, e.g. the chunks of one job), in order:
        every per-run array concatenated, the first part's scenario and simulate function kept (so
        :meth:`result` re-runs any member)."""
        parts = list(parts)
        if not parts:
            raise ConfigError("BatchResult.join() got no parts; give at least one BatchResult")
        first = parts[0]
        kw = {name: np.concatenate([np.asarray(getattr(p, name)) for p in parts])
              for name in ("success", "failure_time", *BATCH_METRICS, "seeds")}
        kw["rms_knee_error"] = (None if first.rms_knee_error is None
                                else np.concatenate([np.asarray(p.rms_knee_error) for p in parts]))
        for what in ("params", "plant"):
            keys = set(getattr(first, what))
            if any(set(getattr(p, what)) != keys for p in parts):
                raise ConfigError(f"BatchResult.join(): the parts vary different {what} keys; join parts of one batch")
            kw[what] = {k: np.concatenate([np.asarray(getattr(p, what)[k]) for p in parts]) for k in getattr(first, what)}
        return cls(**kw, scenario=first.scenario, rerun=first.rerun)

    def _index(self, i) -> int:
        n = len(self)
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) or not -n <= int(i) < n:
            raise ConfigError(f"run {i!r} is not in this batch of {n} runs; give a whole number from 0 to {n - 1} "
                              "(or from -1 back to -n)")
        return int(i) % n

    def scenario_of(self, i: int):
        """The scenario of member ``i``: the batch's scenario with that member's controller fields
        (``params``), simulated leg (``plant``) and seed (``seeds[i]``). ``kneelab.simulate`` of it gives
        that member's metrics bit for bit (:meth:`result`)."""
        i = self._index(i)
        sc = self.scenario
        if sc is None:
            raise ConfigError("this BatchResult does not carry the scenario it ran (it was built by hand or joined from "
                              "parts); run the batch with kneelab.simulate_batch(scenario, ...) to re-run its members")
        changes = {"seed": int(np.asarray(self.seeds)[i])}
        if self.params:
            from .schema import spec_fields

            ctrl = sc.controller
            sizes = {f.name: f.metadata["spec"].size for f in spec_fields(ctrl)}
            values = {}
            for key, a in self.params.items():
                row = np.asarray(a, dtype=np.float64)[i]
                if sizes[key] == 1:
                    values[key] = float(np.ravel(row)[0])
                else:  # a per-joint field given as (n,): the same value on both joints, as simulate_batch reads it
                    values[key] = (np.full(sizes[key], float(row)) if row.ndim == 0 else row).tolist()
            changes["controller"] = ctrl.replace(**values)
        if self.plant:
            from .model import TwoLinkLeg

            leg = sc.true_plant
            params = leg.params.replace(**{k: float(np.asarray(v, dtype=np.float64)[i]) for k, v in self.plant.items()})
            changes["plant"] = TwoLinkLeg(params, gravity=leg.gravity_convention, actuated=leg.actuated)
        return sc.replace(**changes)

    def result(self, i: int, engine: str = "compiled") -> Result:
        """Member ``i`` run again with its full logs (a :class:`Result`): :meth:`scenario_of` ``(i)``
        simulated, never raising (a member that diverged gives its diverged Result). Its metrics are
        the batch's row ``i``, bit for bit (a diverged member's batch row is NaN)."""
        sc = self.scenario_of(i)
        if self.rerun is None:
            raise ConfigError("this BatchResult has no simulate function to re-run a member with; run the batch with "
                              "kneelab.simulate_batch(scenario, ...)")
        return self.rerun(sc, engine=engine, throw=False)

    def run_table(self) -> dict:
        """One column per name, one row per run, in SI units: ``run``, ``seed``, ``success``,
        ``failure_time`` [s], each per-joint metric as ``<metric>_1``, ``<metric>_2`` (:data:`BATCH_METRICS`),
        ``rms_knee_error`` [rad], then what varied: ``params`` (``gains_1`` ... per element, or the
        field's name for one number) and ``plant`` (``plant_m2``, ...)."""
        n = len(self)
        cols = {"run": np.arange(n), "seed": np.asarray(self.seeds), "success": np.asarray(self.success, dtype=bool),
                "failure_time": np.asarray(self.failure_time, dtype=np.float64)}
        for name in BATCH_METRICS:
            a = np.asarray(getattr(self, name), dtype=np.float64)
            cols[f"{name}_1"], cols[f"{name}_2"] = a[:, 0], a[:, 1]
        cols["rms_knee_error"] = (np.full(n, np.nan) if self.rms_knee_error is None
                                  else np.asarray(self.rms_knee_error, dtype=np.float64))
        for key, v in self.params.items():
            a = np.asarray(v, dtype=np.float64).reshape(n, -1)
            if a.shape[1] == 1:
                cols[key] = a[:, 0]
            else:
                cols.update({f"{key}_{k + 1}": a[:, k] for k in range(a.shape[1])})
        for key, v in self.plant.items():
            cols[f"plant_{key}"] = np.asarray(v, dtype=np.float64)
        return cols

    def to_pandas(self):
        """A ``pandas.DataFrame`` of :meth:`run_table`: one row per run (index: the run number, also
        the ``run`` column). Needs pandas: ``pip install 'kneelab[pandas]'``."""
        pd = _pandas("BatchResult.to_pandas()")
        return pd.DataFrame(self.run_table())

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
