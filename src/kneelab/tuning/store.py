"""The tuning log: an sqlite3 database in WAL mode, ``DIR/tuning.sqlite``.

One transaction per generation holds that generation's evaluations *and* every optimizer's state
after it was told them, so a run killed at any instant (SIGKILL included) leaves a log that ends
at a whole generation: ``--resume`` restores the states and goes on, neither losing nor repeating
an evaluation, and reaches the same bits as a run that was never stopped.

Tables: ``meta(key, value)`` (the problem's fingerprint as JSON), ``evals`` (one row per
evaluation) and ``state(optimizer, seed, generation, blob)`` (the pickled optimizer state).
"""

from __future__ import annotations

import json
import pickle
import sqlite3
from pathlib import Path

import numpy as np

from .problem import COST_PARTS

STORE_NAME = "tuning.sqlite"
SCHEMA_VERSION = 1


class Store:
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
                    optimizer TEXT NOT NULL, seed INTEGER NOT NULL, generation INTEGER NOT NULL, blob BLOB NOT NULL,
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
        cols = ("cost", *COST_PARTS)
        data = []
        for opt, seed, idx, gen, x, r in rows:
            vals = [None if not np.isfinite(r[c]) else float(r[c]) for c in cols]
            data.append((opt, int(seed), int(idx), int(gen), np.asarray(x, dtype="<f8").tobytes(), *vals, int(r["diverged"])))
        st = [(o, int(s), int(g), pickle.dumps(state, protocol=4)) for (o, s), (g, state) in states.items()]
        self.db.execute("BEGIN IMMEDIATE")
        try:
            self.db.executemany("INSERT INTO evals VALUES (?,?,?,?,?,?,?,?,?,?,?)", data)
            self.db.executemany("INSERT OR REPLACE INTO state VALUES (?,?,?,?)", st)
            self.db.execute("COMMIT")
        except BaseException:
            self.db.execute("ROLLBACK")
            raise

    def states(self) -> dict:
        """{(optimizer, seed): (generation, state dict)}."""
        return {(o, s): (g, pickle.loads(b)) for o, s, g, b in self.db.execute("SELECT optimizer, seed, generation, blob FROM state")}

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
