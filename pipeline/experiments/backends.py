"""Where trials run: in this process, in local worker processes, or as Ray tasks.

Every backend runs `run_trial_job` on each job and hands each outcome to the
driver's `on_done` (which writes the final table and the done marker), so a
finished trial is recorded the same way wherever it ran. Workers report
finished episodes through a queue; the driver shows one progress bar.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import queue
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from pipeline.experiments.trials import TrialJob, TrialOutcome, run_trial_job

OnDone = Callable[[TrialJob, TrialOutcome], None]


@dataclass(frozen=True)
class BackendConfig:
    """Where and how widely to run the trials."""

    backend: str = "local"
    """`local` (processes on this machine) or `ray` (a local Ray, or the cluster at `address`)."""
    workers: int = 2
    """Trials run at the same time (local: processes; 1 runs them in this process)."""
    address: str | None = None
    """Ray cluster address (e.g. `ray://head:10001` or `auto`); None starts a local Ray."""


class Progress:
    """One bar for the whole experiment: episodes (with rate and time left) and trials done."""

    def __init__(
        self, total_episodes: int, total_trials: int, done_episodes: int, done_trials: int, show: bool = True
    ) -> None:
        self.trials, self.total_trials = done_trials, total_trials
        self.bar = tqdm(
            total=total_episodes,
            initial=done_episodes,
            unit="ep",
            desc="episodes",
            smoothing=0.05,
            disable=not show,
        )
        self._show()

    def episodes(self, n: int) -> None:
        self.bar.update(n)

    def trial_done(self, job: TrialJob, outcome: TrialOutcome, reported: int) -> None:
        self.bar.update(max(0, len(outcome.columns["episode"]) - reported))
        self.trials += 1
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix_str(f"trials {self.trials}/{self.total_trials}")

    def close(self) -> None:
        self.bar.close()


def _drain(q: Any, progress: Progress, reported: dict[str, int]) -> None:
    while True:
        try:
            key, n = q.get_nowait()
        except queue.Empty:
            return
        reported[key] = reported.get(key, 0) + n
        progress.episodes(n)


def _queued_job(job: TrialJob, q: Any) -> TrialOutcome:
    return run_trial_job(job, _reporter(job, q, os.getppid()))


_WORKER_QUEUE: Any = None
"""A local worker's progress queue, handed over when the worker starts (`_start_worker`)."""


def _start_worker(q: Any) -> None:
    global _WORKER_QUEUE
    _WORKER_QUEUE = q


def _local_job(job: TrialJob) -> TrialOutcome:
    return _queued_job(job, _WORKER_QUEUE)


def _reporter(job: TrialJob, q: Any, driver: int) -> Callable[[int], None]:
    """The worker's `report`, which also ends an orphaned worker.

    A local worker is a child of the driver. If the driver is killed (kill -9,
    a closed terminal), the worker would otherwise run its trial and the trials
    queued for it to the end, for nobody: only the driver writes done markers.
    So at every report (every couple of seconds) a worker whose parent has
    changed exits at once, leaving its partial table and last checkpoint for
    the rerun to continue from.
    """

    def report(n: int) -> None:
        if os.getppid() != driver:
            print(f"timbrel: {job.key}: the experiment driver is gone; stopping this worker", file=sys.stderr)
            os._exit(3)
        q.put((job.key, n))

    return report


def run_inline(jobs: Sequence[TrialJob], cfg: BackendConfig, progress: Progress, on_done: OnDone) -> None:
    reported: dict[str, int] = {}

    def report(key: str, n: int) -> None:
        reported[key] = reported.get(key, 0) + n
        progress.episodes(n)

    for job in jobs:
        outcome = run_trial_job(job, functools.partial(report, job.key))
        on_done(job, outcome)
        progress.trial_done(job, outcome, reported.get(job.key, 0))


def run_local(jobs: Sequence[TrialJob], cfg: BackendConfig, progress: Progress, on_done: OnDone) -> None:
    """Local worker processes (spawned: no inherited threads or numba state)."""
    if cfg.workers <= 1:
        run_inline(jobs, cfg, progress, on_done)
        return
    ctx = multiprocessing.get_context("spawn")
    reported: dict[str, int] = {}
    # A plain queue, inherited by each worker at its start: no Manager process, which a killed
    # driver would leave behind (the workers themselves stop, see `_reporter`).
    q = ctx.Queue()
    with ProcessPoolExecutor(cfg.workers, mp_context=ctx, initializer=_start_worker, initargs=(q,)) as pool:
        pending: dict[Future[TrialOutcome], TrialJob] = {pool.submit(_local_job, j): j for j in jobs}
        try:
            while pending:
                finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                _drain(q, progress, reported)
                for future in finished:
                    job = pending.pop(future)
                    outcome = _result(future, job)
                    on_done(job, outcome)
                    progress.trial_done(job, outcome, reported.get(job.key, 0))
        except KeyboardInterrupt:  # Ctrl-C reaches the workers too (one process group); SIGTERM does not
            _stop_workers(pool)
            raise
        finally:  # a failed trial or Ctrl-C: do not start the queued ones
            pool.shutdown(wait=True, cancel_futures=True)


def _result(future: Future[TrialOutcome], job: TrialJob) -> TrialOutcome:
    """A finished trial's outcome; a worker killed under it (out of memory, kill -9) is a one-line error."""
    try:
        return future.result()
    except BrokenProcessPool:
        raise ChildProcessError(
            f"{job.key}: its worker process was killed (by the system when out of memory, or by a signal); "
            f"finished trials are kept: rerun the command to resume, with fewer --workers if memory ran out"
        ) from None
    except MemoryError as exc:  # an allocation refused (a memory limit, `ulimit -v`) inside the worker
        raise ChildProcessError(
            f"{job.key}: out of memory in its worker ({exc}); finished trials are kept: rerun the command "
            f"to resume, with fewer --workers or a higher memory limit"
        ) from None


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's workers now: their partial tables and checkpoints are what a rerun continues."""
    processes = getattr(pool, "_processes", None) or {}  # no public API lists them
    for process in list(processes.values()):
        process.terminate()


def run_ray(jobs: Sequence[TrialJob], cfg: BackendConfig, progress: Progress, on_done: OnDone) -> None:
    """Ray tasks, one CPU each, on a local Ray (`address` None) or an existing cluster.

    On a cluster, every node needs timbrel installed (`pip install timbrel[ray]`);
    the driver writes the finished tables, so only it needs the output folder.
    """
    try:
        import ray
        from ray.util.queue import Queue
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'timbrel[ray]'") from None
    started = not ray.is_initialized()
    if started:
        cpus = cfg.workers if cfg.address is None else None
        ray.init(address=cfg.address, num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    try:
        q = Queue()
        remote = ray.remote(num_cpus=1)(_queued_job)
        pending = {remote.remote(job, q): job for job in jobs}
        reported: dict[str, int] = {}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            _drain(q, progress, reported)
            for ref in finished:
                job = pending.pop(ref)
                outcome = ray.get(ref)
                on_done(job, outcome)
                progress.trial_done(job, outcome, reported.get(job.key, 0))
        q.shutdown()
    finally:
        if started:
            ray.shutdown()


BACKENDS: dict[str, Callable[[Sequence[TrialJob], BackendConfig, Progress, OnDone], None]] = {
    "local": run_local,
    "ray": run_ray,
}
"""Backends by the name `--backend` takes."""


def run_jobs(jobs: Sequence[TrialJob], cfg: BackendConfig, progress: Progress, on_done: OnDone) -> None:
    try:
        backend = BACKENDS[cfg.backend]
    except KeyError:
        raise ValueError(f"unknown backend {cfg.backend!r}; choose one of {', '.join(BACKENDS)}") from None
    if cfg.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {cfg.workers}")
    backend(jobs, cfg, progress, on_done)
