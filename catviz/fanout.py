"""Many recordings at once: one task per recording, in this process or on Ray.

:func:`fan_out` runs ``fn(job)`` for every job and returns the results in the jobs' order.
``workers=1`` (the default, no ``--ray-address``) runs them one after the other here and
never imports Ray; otherwise each job is one Ray task (``num_cpus=1``, and ``num_gpus``
when the model runs on CUDA) on a local Ray with ``workers`` CPUs, or on the cluster at
``address``. Either way a job that fails is reported with its name and run once more
after :data:`RETRY_DELAY_S`; a second failure ends the run with one line naming it.

``fn`` and the jobs must pickle (a module-level function, dataclass jobs): with Ray they
travel to worker processes, which need the same catviz install and the recordings at the
same paths.
"""

from __future__ import annotations

import os
import socket
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from catviz.console import progress_bar
from catviz.errors import CatvizError

RETRY_DELAY_S = 1.0
# Jobs keep the driver's torch thread count (so their float sums match the one-process
# run's), so on a small machine several workers share cores: OpenMP threads that sleep
# while they wait, instead of spinning, keep that from stalling every worker.
# OpenCV (optical flow, GrabCut, resizes) would start a thread per core in every worker:
# one per task, like the task's num_cpus=1. Its results do not depend on the count; nor
# do the renderer's (numba: every pixel is computed on its own).
WORKER_ENV = {
    "OMP_WAIT_POLICY": "PASSIVE",
    "OPENCV_FOR_THREADS_NUM": "1",
    "NUMBA_NUM_THREADS": "1",
}
RAY_INSTALL = "pip install 'catviz[ray]'"

J = TypeVar("J")
R = TypeVar("R")


@dataclass(frozen=True)
class Done:
    """One finished job: its result, where it ran (host:pid) and how long it took (s)."""

    result: Any
    worker: str
    seconds: float


@dataclass
class WorkerStats:
    """One worker's share: jobs, busy seconds and the frames its results report."""

    worker: str
    jobs: int = 0
    seconds: float = 0.0
    frames: int = 0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def largest_first(sizes: Sequence[float]) -> list[int]:
    """Job indices by decreasing size, ties in the given order (longest-first scheduling:
    the last jobs to start are the short ones, so the workers finish close together)."""
    return sorted(range(len(sizes)), key=lambda i: -sizes[i])


def path_bytes(path: Path) -> int:
    """Bytes of a recording: the file, or every file under a bag folder (a job's size)."""
    path = Path(path)
    if path.is_dir():
        return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    return path.stat().st_size if path.exists() else 0


def run_job(fn: Callable[[Any], Any], job: Any) -> Done:
    """``fn(job)``, timed, with the name of the process that ran it."""
    t0 = time.perf_counter()
    result = fn(job)
    return Done(result, f"{socket.gethostname()}:{os.getpid()}", time.perf_counter() - t0)


def worker_stats(done: Sequence[Done]) -> list[WorkerStats]:
    """Per worker, in order of first appearance."""
    stats: dict[str, WorkerStats] = {}
    for d in done:
        s = stats.setdefault(d.worker, WorkerStats(d.worker))
        s.jobs += 1
        s.seconds += d.seconds
        frames = getattr(d.result, "frames", None)
        s.frames += frames if isinstance(frames, int) else 0
    return list(stats.values())


def fan_out(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    names: Sequence[str],
    *,
    workers: int = 1,
    address: str | None = None,
    num_gpus: float = 0.0,
    sizes: Sequence[float] | None = None,
    what: str = "recordings",
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> tuple[list[R], list[WorkerStats]]:
    """Every ``fn(job)``, results in the jobs' order, and each worker's share.

    ``sizes``: how much work each job is (e.g. bytes of its recording); on Ray the largest
    are started first, so no worker is left with a big one at the end.
    """
    if workers < 1:
        raise CatvizError(f"--workers {workers}: must be 1 or more")
    with progress_bar(enabled=progress) as bar:
        task = bar.add_task(f"{len(jobs)} {what}", total=len(jobs))

        def finished(i: int) -> None:
            bar.advance(task)

        if workers == 1 and address is None:
            done = _in_process(fn, jobs, names, finished, log)
        else:
            order = largest_first(sizes) if sizes else None
            done = _on_ray(fn, jobs, names, workers, address, num_gpus, finished, log, order)
    return [d.result for d in done], worker_stats(done)


def _in_process(fn, jobs, names, finished, log) -> list[Done]:
    done = []
    for i, (job, name) in enumerate(zip(jobs, names, strict=True)):
        try:
            done.append(run_job(fn, job))
        except (CatvizError, OSError, RuntimeError, ValueError) as exc:
            log(f"warning: {name} failed ({_first_line(exc)}); retrying once")
            time.sleep(RETRY_DELAY_S)
            try:
                done.append(run_job(fn, job))
            except (CatvizError, OSError, RuntimeError, ValueError) as again:
                raise CatvizError(f"{name}: failed twice ({_first_line(again)})") from None
        finished(i)
    return done


def _on_ray(fn, jobs, names, workers, address, num_gpus, finished, log, order) -> list[Done]:
    try:
        import ray
    except ImportError:
        raise CatvizError(f"--workers {workers}/--ray-address need Ray: {RAY_INSTALL}") from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            runtime_env={"env_vars": WORKER_ENV},
        )
    try:
        remote = ray.remote(num_cpus=1, num_gpus=num_gpus, max_retries=0)(run_job)
        # Locally, hand out one job per free worker, in ``order``: Ray does not promise to
        # start tasks in the order they were submitted. On a cluster, submit them all.
        pending = deque(order or range(len(jobs)))
        in_flight = workers if address is None else len(jobs)
        refs: dict[Any, int] = {}
        retried: set[int] = set()
        done: dict[int, Done] = {}
        while refs or pending:
            while pending and len(refs) < in_flight:
                i = pending.popleft()
                refs[remote.remote(fn, jobs[i])] = i
            ready, _ = ray.wait(list(refs), num_returns=1)
            i = refs.pop(ready[0])
            try:
                done[i] = ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                cause = exc.cause if isinstance(exc, ray.exceptions.RayTaskError) else exc
                if i in retried:
                    for ref in refs:
                        ray.cancel(ref)
                    raise CatvizError(f"{names[i]}: failed twice ({_first_line(cause)})") from None
                log(f"warning: {names[i]} failed ({_first_line(cause)}); retrying once")
                retried.add(i)
                time.sleep(RETRY_DELAY_S)
                pending.appendleft(i)
                continue
            finished(i)
        return [done[i] for i in range(len(jobs))]
    finally:
        if started:
            ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def summary_rows(stats: Sequence[WorkerStats]) -> list[tuple[str, str]]:
    """(label, value) rows: each worker's jobs and throughput."""
    return [
        (
            f"worker {s.worker}",
            f"{s.jobs} job(s), {s.frames} frames in {s.seconds:.1f} s"
            f" ({s.frames_per_s:.1f} frames/s)",
        )
        for s in stats
    ]
