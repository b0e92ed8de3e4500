"""The tuning log: an sqlite3 database in WAL mode, ``DIR/tuning.sqlite``, and its lock.

One transaction per generation holds that generation's evaluations *and* every optimizer's state
after it was told them, so a run killed at any instant (SIGKILL included) leaves a log that ends
at a whole generation: ``--resume`` restores the states and goes on, neither losing nor repeating
an evaluation, and reaches the same bits as a run that was never stopped.

Tables: ``meta(key, value)`` (``schema`` and the problem's fingerprint as JSON), ``evals`` (one
row per evaluation) and ``state(optimizer, seed, generation, blob)`` (the optimizer's state as
JSON text, :func:`kneelab.tuning.optimizers.state_to_json`; schema 1 held pickles and is refused).

A log is untrusted input: it is first opened read-only (:func:`read_fingerprint`,
:func:`read_log`), so a refused file is left byte for byte as it was, every value is checked
before it is used, and nothing in it is ever unpickled. ``DIR/tuning.lock`` is held (``flock``)
while a run writes the log: a second ``tune`` into the same folder is refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .problem import COST_PARTS

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None

STORE_NAME = "tuning.sqlite"
LOCK_NAME = "tuning.lock"
SCHEMA_VERSION = 2
MAX_META_CHARS = 10_000_000  #: a fingerprint longer than this is not one of ours
MAX_STATE_CHARS = 1_000_000_000  #: a state blob longer than this is refused unread


def _q(path) -> str:
    return repr(str(path))


def _ro_uri(path: Path) -> str:
    """A read-only URI: a log without a -wal file is opened ``immutable`` (sqlite then creates no
    -wal or -shm file either); with one (a killed run) read-only, which reads the committed WAL."""
    p = Path(path).absolute()
    uri = p.as_uri() + "?mode=ro"
    if not os.path.exists(str(p) + "-wal"):
        uri += "&immutable=1"
    return uri


def _unreadable(path, why) -> ConfigError:
    return ConfigError(f"{_q(path)} is not a readable kneelab tuning log ({str(why)[:160]}); remove it or choose another --out")


def bad_state(path, optimizer, seed, reason) -> ConfigError:
    return ConfigError(f"{_q(path)} state for {optimizer} seed {seed} is not a kneelab optimizer state ({reason}); "
                       "remove the file or choose another --out")


def _meta(con, path) -> dict:
    rows = con.execute("SELECT key, value FROM meta").fetchall()
    meta = {}
    for k, v in rows:
        if not isinstance(k, str) or not isinstance(v, str) or len(v) > MAX_META_CHARS:
            raise _unreadable(path, "its meta table holds values that are not short texts")
        meta[k] = v
    schema = meta.get("schema")
    if schema == "1":
        raise ConfigError(f"{_q(path)} was written by an older kneelab that stored optimizer states as pickles, which "
                          "--resume no longer loads; rerun without --resume into a new --out (or remove the file)")
    if schema != str(SCHEMA_VERSION):
        raise _unreadable(path, f"schema {str(schema)[:20]}, expected {SCHEMA_VERSION}")
    return meta


def read_fingerprint(path) -> dict:
    """The problem fingerprint of the log ``path``, read without changing the file (ConfigError if
    it is not a kneelab tuning log of this version)."""
    try:
        con = sqlite3.connect(_ro_uri(path), uri=True)
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    try:
        meta = _meta(con, path)
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    finally:
        con.close()
    if "fingerprint" not in meta:
        raise ConfigError(f"{_q(path)} has no problem fingerprint; remove it or choose another --out")
    try:
        fp = json.loads(meta["fingerprint"])
    except (ValueError, RecursionError):
        fp = None
    if not isinstance(fp, dict):
        raise _unreadable(path, "its fingerprint is not a JSON table")
    return fp


def read_log(path, dims: int) -> tuple[dict, dict]:
    """Read-only: ({(optimizer, seed): (generation, state JSON text)}, {(optimizer, seed): evaluations}),
    with every evaluation row checked (types, ``x`` of ``dims`` float64s, indices 0 .. n-1)."""
    try:
        con = sqlite3.connect(_ro_uri(path), uri=True)
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    try:
        _meta(con, path)
        states = {}
        for o, s, g, n in con.execute("SELECT optimizer, seed, generation, length(blob) FROM state"):
            if not isinstance(o, str) or type(s) is not int or type(g) is not int or g < 0 or not isinstance(n, int):
                raise _unreadable(path, "its state table holds a row that is not (name, seed, generation, state)")
            if n > MAX_STATE_CHARS:
                raise bad_state(path, o, s, f"{n} bytes, more than {MAX_STATE_CHARS}")
            blob = con.execute("SELECT blob FROM state WHERE optimizer = ? AND seed = ?", (o, s)).fetchone()[0]
            states[(o, s)] = (g, blob)
        counts = {}
        cols = ("cost", *COST_PARTS)
        bad_types = " OR ".join([f"typeof({c}) NOT IN ('real', 'integer', 'null')" for c in cols[1:]]
                                + ["typeof(cost) NOT IN ('real', 'integer')", "typeof(diverged) != 'integer'",
                                   "typeof(generation) != 'integer'", "typeof(idx) != 'integer'", "typeof(seed) != 'integer'",
                                   "typeof(optimizer) != 'text'", "typeof(x) != 'blob'", "length(x) != ?"])
        nbad = con.execute(f"SELECT COUNT(*) FROM evals WHERE {bad_types}", (8 * dims,)).fetchone()[0]
        if nbad:
            raise _unreadable(path, f"{nbad} evaluation row(s) are not (name, seed, index, generation, {dims} gains, costs)")
        for o, s, n, lo, hi in con.execute("SELECT optimizer, seed, COUNT(*), MIN(idx), MAX(idx) FROM evals GROUP BY optimizer, seed"):
            if lo != 0 or hi != n - 1:
                raise _unreadable(path, f"the evaluations of {o} seed {s} are not numbered 0 to {n - 1}")
            counts[(o, s)] = n
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    finally:
        con.close()
    return states, counts


def read_evals(path, dims: int):
    """Read-only: every evaluation row of the log ``path`` (already checked by :func:`read_log`):
    {(optimizer, seed): (generations (n,), x (n, dims), costs (n,))}, in index order."""
    con = sqlite3.connect(_ro_uri(path), uri=True)
    try:
        rows = {}
        for o, s, g, x, c in con.execute("SELECT optimizer, seed, generation, x, cost FROM evals ORDER BY optimizer, seed, idx"):
            rows.setdefault((o, s), []).append((g, np.frombuffer(x, dtype="<f8"), float(c)))
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    finally:
        con.close()
    return {k: (np.array([r[0] for r in v]), np.array([r[1] for r in v]).reshape(len(v), dims), np.array([r[2] for r in v]))
            for k, v in rows.items()}


class LogLock:
    """``with LogLock(out):`` holds ``out/tuning.lock`` (an exclusive ``flock``) or refuses at once
    with one line: one run at a time writes a folder's log. The OS drops the lock when the process
    ends, however it ends; the empty lock file stays, unless this run created it and ends in an
    error (a refused resume leaves the folder as it found it)."""

    def __init__(self, out_dir):
        self.path = Path(out_dir) / LOCK_NAME
        self.fd = None
        self.created = False

    def __enter__(self):
        try:
            self.created = not self.path.exists()
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as exc:
            raise ConfigError(f"cannot create the lock {_q(self.path)} ({exc.strerror or exc}); fix the folder's permissions "
                              "or choose another --out") from None
        if fcntl is not None:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(self.fd)
                self.fd = None
                raise ConfigError(f"another kneelab tune is writing to {_q(self.path.parent)} (it holds {LOCK_NAME}); "
                                  "wait for it to finish, then --resume, or choose another --out") from None
        return self

    def __exit__(self, kind, *exc):
        if self.fd is not None:
            if kind is not None and self.created:
                with contextlib.suppress(OSError):
                    self.path.unlink()  # before the close: no other run holds it meanwhile
            os.close(self.fd)  # releases the flock
            self.fd = None
        return False


class Store:
    """The log opened for writing (WAL mode); only under :class:`LogLock`, after the checks."""

    def __init__(self, path, create: bool):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise FileNotFoundError(self.path)
        self.db = sqlite3.connect(str(self.path), isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        # WAL + NORMAL: a committed generation survives the process being killed (SIGKILL included);
        # only a power cut may lose the last generations, never corrupt the log.
        self.db.execute("PRAGMA synchronous=NORMAL")
        if create:
            self.db.executescript(
                """
                CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
                CREATE TABLE IF NOT EXISTS evals (
                    optimizer TEXT NOT NULL, seed INTEGER NOT NULL, idx INTEGER NOT NULL, generation INTEGER NOT NULL,
                    x BLOB NOT NULL, cost REAL NOT NULL, tracking REAL, torque REAL, torque_rate REAL, saturation REAL,
                    diverged INTEGER NOT NULL, PRIMARY KEY (optimizer, seed, idx));
                CREATE TABLE IF NOT EXISTS state (
                    optimizer TEXT NOT NULL, seed INTEGER NOT NULL, generation INTEGER NOT NULL, blob TEXT NOT NULL,
                    PRIMARY KEY (optimizer, seed));
                """
            )

    def close(self):
        self.db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ----------------------------------------------------------------- meta
    def set_meta(self, fingerprint: dict):
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute("INSERT OR REPLACE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            self.db.execute("INSERT OR REPLACE INTO meta VALUES ('fingerprint', ?)", (json.dumps(fingerprint, sort_keys=True),))

    def fingerprint(self) -> dict | None:
        try:
            row = self.db.execute("SELECT value FROM meta WHERE key = 'fingerprint'").fetchone()
        except sqlite3.DatabaseError:
            return None
        return None if row is None else json.loads(row[0])

    # ----------------------------------------------------------------- generations
    def save_generation(self, rows: list[tuple], states: dict):
        """``rows``: (optimizer, seed, idx, generation, x (dim,), {cost, parts..., diverged});
        ``states``: {(optimizer, seed): (generation, state dict)}; all in one transaction."""
        from .optimizers import state_to_json

        cols = ("cost", *COST_PARTS)
        data = []
        for opt, seed, idx, gen, x, r in rows:
            vals = [None if not np.isfinite(r[c]) else float(r[c]) for c in cols]
            data.append((opt, int(seed), int(idx), int(gen), np.asarray(x, dtype="<f8").tobytes(), *vals, int(r["diverged"])))
        st = [(o, int(s), int(g), state_to_json(state)) for (o, s), (g, state) in states.items()]
        self.db.execute("BEGIN IMMEDIATE")
        try:
            self.db.executemany("INSERT INTO evals VALUES (?,?,?,?,?,?,?,?,?,?,?)", data)
            self.db.executemany("INSERT OR REPLACE INTO state VALUES (?,?,?,?)", st)
            self.db.execute("COMMIT")
        except BaseException:
            self.db.execute("ROLLBACK")
            raise

    def evals(self):
        """Every evaluation in order: (optimizer, seed, idx, generation, x (dim,), cost, parts..., diverged)."""
        cur = self.db.execute(
            "SELECT optimizer, seed, idx, generation, x, cost, tracking, torque, torque_rate, saturation, diverged "
            "FROM evals ORDER BY optimizer, seed, idx"
        )
        for row in cur:
            o, s, i, g, x, *rest = row
            yield (o, s, i, g, np.frombuffer(x, dtype="<f8").copy(), *[np.nan if v is None else v for v in rest[:-1]], rest[-1])

    def count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM evals").fetchone()[0]


def csv_text(rows, header) -> str:
    """The CSV text tune, its Pareto front and the benchmark write: ``header``, then the rows, each
    float as its shortest repr (the same bits read back), a non-finite float as an empty cell."""
    import csv
    import io
    import math

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else (repr(v) if isinstance(v, float) else v) for v in r])
    return buf.getvalue()
