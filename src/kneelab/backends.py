"""Where batches of runs execute: here (``"local"``: ``simulate_batch`` on all cores) or on a
``dask.distributed`` cluster (``"dask"``: chunks of runs as tasks; a ``LocalCluster`` by default,
or ``scheduler="tcp://host:8786"``). Both give the same numbers in the same order: a run depends
only on its own parameters, plant and seed, never on how runs are chunked. ``kneelab compare``
and tuning use this module.

On a cluster every worker needs kneelab installed; components registered in a script
(``__main__``) cannot be sent to workers: put them in an importable module.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .schema import _short

BACKENDS = ("local", "dask")
CHUNK = 64  #: runs per dask task


@dataclass
class Job:
    """n runs of one scenario: per-run controller ``params``, ``plant`` values and ``seeds``."""

    scenario: object
    params: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)
    seeds: np.ndarray | None = None

    @property
    def n(self) -> int:
        for d in (self.params, self.plant):
            for v in d.values():
                return len(v)
        return len(self.seeds)


def _slice(job: Job, a: int, b: int) -> Job:
    return Job(job.scenario, {k: np.asarray(v)[a:b] for k, v in job.params.items()},
               {k: np.asarray(v)[a:b] for k, v in job.plant.items()}, None if job.seeds is None else np.asarray(job.seeds)[a:b])


def _run(job: Job):
    from .engine import simulate_batch

    return simulate_batch(job.scenario, params=job.params, plant=job.plant, seeds=job.seeds)


def _concat(parts):
    from .result import BatchResult

    first = parts[0]
    kw = {}
    for name in ("success", "failure_time", "rms_error", "max_abs_error", "rms_torque", "rms_torque_rate",
                 "saturated_fraction", "seeds", "rms_knee_error"):
        kw[name] = np.concatenate([getattr(p, name) for p in parts])
    kw["params"] = {k: np.concatenate([p.params[k] for p in parts]) for k in first.params}
    kw["plant"] = {k: np.concatenate([p.plant[k] for p in parts]) for k in first.plant}
    return BatchResult(**kw)


#: a dask scheduler's address: tcp:// (or tls://) HOST:PORT
SCHEDULER_ADDRESS = re.compile(r"(?:tcp|tls)://(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}")
SCHEDULER_TIMEOUT_S = 10.0


class Backend:
    """``run(jobs, progress=callback)`` -> one BatchResult per job, in order."""

    def __init__(self, kind: str = "local", scheduler: str | None = None, workers: int = 2):
        if kind not in BACKENDS:
            raise ConfigError(f"--backend {kind!r} is not allowed; use one of {', '.join(BACKENDS)}")
        if scheduler is not None and kind != "dask":
            raise ConfigError("--scheduler needs --backend dask")
        if scheduler is not None and (not isinstance(scheduler, str) or not SCHEDULER_ADDRESS.fullmatch(scheduler)):
            raise ConfigError(f"--scheduler {_short(scheduler, 60)} is not a dask scheduler address; write it as "
                              "tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= 1024:
            raise ConfigError(f"workers = {_short(workers, 40)} must be a whole number from 1 to 1024")
        self.kind, self.scheduler, self.workers = kind, scheduler, workers
        self._client = self._cluster = None

    def __enter__(self):
        if self.kind == "dask":
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError:
                raise ConfigError("--backend dask needs dask.distributed: pip install 'kneelab[dask]'") from None
            if self.scheduler:
                try:
                    self._client = Client(self.scheduler, timeout=SCHEDULER_TIMEOUT_S)
                except (OSError, ValueError, TimeoutError) as exc:
                    first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
                    raise ConfigError(f"--scheduler {self.scheduler}: no dask scheduler answered within "
                                      f"{SCHEDULER_TIMEOUT_S:g} s ({first}); start one (dask scheduler) or check the address") from None
            else:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=40)
                self._client = Client(self._cluster)
        return self

    def __exit__(self, *exc):
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        return False

    def run(self, jobs, progress=None) -> list:
        if self.kind == "local":
            out = []
            for job in jobs:
                out.append(_run(job))
                if progress:
                    progress(job.n)
            return out
        from dask.distributed import as_completed

        futures, owner = [], []
        for j, job in enumerate(jobs):
            for a in range(0, job.n, CHUNK):
                futures.append(self._client.submit(_run, _slice(job, a, min(a + CHUNK, job.n)), pure=False))
                owner.append((j, a))
        index = {f.key: i for i, f in enumerate(futures)}
        results = [None] * len(futures)
        for fut in as_completed(futures):
            i = index[fut.key]
            results[i] = fut.result()
            if progress:
                progress(len(results[i]))
        out = []
        for j, _ in enumerate(jobs):
            parts = [results[i] for i, (jj, _a) in enumerate(owner) if jj == j]
            out.append(_concat(parts))
        return out
