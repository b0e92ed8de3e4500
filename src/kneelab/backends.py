"""Where batches of runs execute: here (``"local"``: ``simulate_batch`` on all cores) or on a
``dask.distributed`` cluster (``"dask"``: chunks of runs as tasks; a ``LocalCluster`` by default,
or ``scheduler="tcp://host:8786"``). Both give the same numbers in the same order: a run depends
only on its own parameters, plant and seed, never on how runs are chunked. ``kneelab compare``
and tuning use this module.

Local batches run in chunks (:func:`run_batch`): numba's compiled loop does not see signals, so a
Ctrl-C is acted on only when a call into it returns. The first chunk is one run per thread; each
next one is sized from the last one's wall time to take about :data:`CHUNK_SECONDS`, so that an
interrupt is honoured within about that long (or one run's time, if a single run takes longer),
and the numbers are the unchunked batch's, bit for bit (each run's seed is fixed before chunking).

On a cluster every worker needs kneelab installed; components registered in a script
(``__main__``) cannot be sent to workers: put them in an importable module.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .text import brief

BACKENDS = ("local", "dask")
CHUNK = 64  #: runs per dask task
CHUNK_SECONDS = 0.25  #: target wall time [s] of one local chunk (how long a Ctrl-C may wait)
MAX_CHUNK_RUNS = 4096  #: the most runs in one local chunk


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


def batch_seeds(scenario, n: int) -> np.ndarray:
    """The seeds ``simulate_batch(scenario, ..., seeds=None)`` gives its ``n`` runs (documented
    there): the child seeds of ``scenario.seed`` when the sensors are noisy, else ``scenario.seed``."""
    if scenario.sensors.random:
        from .seeds import child_seeds

        return child_seeds(scenario.seed, n)
    return np.full(n, scenario.seed, dtype=np.int64)


def _threads() -> int:
    """The threads a batch runs on (numba's), so a chunk is whole rounds of one run per thread."""
    import numba

    return max(1, int(numba.get_num_threads()))


def run_batch(scenario, params=None, plant=None, seeds=None, progress=None, chunk_seconds: float | None = None):
    """``simulate_batch(scenario, params, plant, seeds)`` in chunks of runs, each taking about
    ``chunk_seconds`` (default :data:`CHUNK_SECONDS`), so that a KeyboardInterrupt (Ctrl-C) is
    raised between two chunks instead of after the whole batch; the same BatchResult, bit for bit.
    ``progress(k)`` is called after each chunk of ``k`` runs."""
    job = Job(scenario, dict(params or {}), dict(plant or {}), seeds)
    return _run_chunked(job, progress, CHUNK_SECONDS if chunk_seconds is None else chunk_seconds)


def _cuttable(job: Job) -> int | None:
    """The number of runs if every per-run value is a numpy array with one row per run (what
    compare, tune and the stability map pass), else None: then one call, and simulate_batch's own
    message for bad input."""
    values = [*job.params.values(), *job.plant.values(), *(() if job.seeds is None else (job.seeds,))]
    if not values or not all(isinstance(v, np.ndarray) and v.ndim >= 1 for v in values):
        return None
    n = values[0].shape[0]
    return n if all(v.shape[0] == n for v in values) else None


def _next_size(sc, part, took: float, threads: int, size: int, target: float) -> int:
    """Runs in the next chunk: as many rounds of one run per thread as take ``target`` seconds if
    every run goes the full length (a run that diverged early says little about the next ones), at
    the pace per integration step that this chunk showed; at least one round, at most 8 times
    this chunk."""
    steps = np.where(part.success, sc.n_steps, np.nan_to_num(part.failure_time / sc.dt, nan=sc.n_steps))
    done = float(np.sum(np.maximum(steps, 1.0)))
    per_step = took * min(threads, len(part.success)) / done  # one thread's wall time per step
    if not per_step > 0:
        return min(MAX_CHUNK_RUNS, 8 * size)
    rounds = int(target / (per_step * max(sc.n_steps, 1)))
    return int(min(MAX_CHUNK_RUNS, 8 * size, max(1, rounds) * threads))


def _run_chunked(job: Job, progress, target: float):
    n = _cuttable(job)
    threads = _threads()
    if n is None or n <= threads:
        out = _run(job)
        if progress:
            progress(len(out))
        return out
    if job.seeds is None:  # fix every run's seed before cutting: run i keeps the seed of the whole batch
        job = Job(job.scenario, job.params, job.plant, batch_seeds(job.scenario, n))
    parts, a, size = [], 0, threads
    while a < n:
        b = min(a + size, n)
        t0 = time.perf_counter()
        try:
            part = _run(_slice(job, a, b))
        except ConfigError:
            if a == 0:
                raise
            _run(job)  # bad values in a later chunk: the whole batch's message (it names the run by its index)
            raise
        took = time.perf_counter() - t0
        parts.append(part)
        if progress:
            progress(b - a)
        a = b
        size = _next_size(job.scenario, part, took, threads, size, target)
    return parts[0] if len(parts) == 1 else _concat(parts)


def _concat(parts):
    from .result import BatchResult

    return BatchResult.join(parts)  # the scenario kept: result(i) re-runs any member of a chunked batch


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
            raise ConfigError(f"--scheduler {brief(scheduler, 60)} is not a dask scheduler address; write it as "
                              "tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= 1024:
            raise ConfigError(f"workers = {brief(workers, 40)} must be a whole number from 1 to 1024")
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
        if self.kind == "local":  # in chunks: a Ctrl-C is acted on between two (run_batch)
            return [_run_chunked(job, progress, CHUNK_SECONDS) for job in jobs]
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
