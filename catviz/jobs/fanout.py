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

The local Ray catviz starts is its own and nobody else's (:func:`local_ray`):

- every port of it (GCS, raylet, object manager, workers, agents) listens on the loopback
  address only: a Ray port runs whatever code reaches it, so a cluster on all interfaces
  is a remote shell for anyone on the network. Ray on Linux otherwise binds them all to
  every interface;
- it ends with the run, however the run ends: ``ray.shutdown()`` on a normal exit, an
  error, Ctrl-C or SIGTERM; after a SIGKILL of catviz (or a crash) a small reaper process
  (:mod:`catviz.core.procs`) stops every Ray process catviz started, within seconds. Ray's own
  agents otherwise outlive a killed driver, still listening.

``--ray-address`` (:func:`check_ray_address`) is ``auto`` or ``HOST:PORT`` of a running
cluster's GCS, checked before any work; nothing answering there, or a cluster that does
not answer in :data:`RAY_CONNECT_TIMEOUT_S`, is one line (Ray itself retries forever).
Ray Client addresses (``ray://``) are refused: the Ray Client is not part of the
``catviz[ray]`` install and catviz has never run through it. ``RAY_ADDRESS`` is read by
``--ray-address auto`` only; ``--workers N`` always starts a local Ray of its own.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import re
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from catviz.core.console import progress_bar
from catviz.core.errors import CatvizError, ExitNowError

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
# Ray binds its ports to the node's address, which on Linux it takes to be the one that
# routes outwards, with ports open on every interface. With this variable at "0" (the
# switch Ray itself sets on macOS and Windows) the node's address is the loopback one and
# every port listens there. Ray reads it when it is imported, and each Ray process it
# starts inherits it from the environment.
RAY_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
# Seconds to wait for a cluster at --ray-address: for its port to accept a connection,
# then for ray.init to join it (a healthy cluster answers in a few seconds; Ray itself
# would retry without end).
RAY_PROBE_TIMEOUT_S = 5.0
RAY_CONNECT_TIMEOUT_S = 60.0
RAY_ADDRESS_HELP = "auto (the cluster `ray start` began on this machine) or HOST:PORT of its GCS"
_HOST = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,252})$")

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


def run_job(fn: Callable[[Any], Any], job: Any, cwd: str | None = None) -> Done:
    """``fn(job)``, timed, with the name of the process that ran it; ``cwd``: the
    driver's working folder, which relative paths in ``job`` are relative to (a worker of
    a cluster starts elsewhere)."""
    if cwd is not None and os.path.isdir(cwd) and os.getcwd() != cwd:
        os.chdir(cwd)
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
    if address is not None:
        check_ray_address(address)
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
    ray = import_ray(f"--workers {workers}/--ray-address")
    with ray_session(ray, workers, address):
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
                refs[remote.remote(fn, jobs[i], os.getcwd())] = i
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


def import_ray(flag: str) -> Any:
    """The ``ray`` module, or one line saying how to install it."""
    try:
        import ray
    except ImportError:
        raise CatvizError(f"{flag} need Ray: {RAY_INSTALL}") from None
    return ray


@contextlib.contextmanager
def ray_session(ray: Any, workers: int, address: str | None) -> Iterator[None]:
    """Ray for one fan-out: the cluster at ``address``, a new local one with ``workers``
    CPUs (:func:`local_ray`), or the Ray this process already joined (left running)."""
    if ray.is_initialized():
        yield
    elif address is None:
        with local_ray(workers):
            yield
    else:
        with joined_ray(ray, address):
            yield


# ----------------------------------------------------------------------------- addresses


def check_ray_address(address: str) -> tuple[str, int] | None:
    """``--ray-address`` checked for its form, before any work: ``auto`` (None: Ray finds
    the cluster) or ``HOST:PORT`` as (host, port); anything else is one line."""
    text = address.strip()
    if text == "auto":
        return None
    if "://" in text:
        scheme = text.split("://", 1)[0]
        why = (
            "a Ray Client address, which catviz does not use (the Ray Client is not part of "
            "catviz[ray]); run catviz on a machine of the cluster and give"
            if scheme == "ray"
            else f"a {scheme}:// URL; give"
        )
        raise CatvizError(f"--ray-address {address}: {why} {RAY_ADDRESS_HELP}")
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise CatvizError(
            f"--ray-address {address!r}: not an address; give {RAY_ADDRESS_HELP} "
            "(e.g. 10.0.0.5:6379)"
        )
    if not _HOST.match(host):
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise CatvizError(
                f"--ray-address {address}: {host!r} is not a host name or IP address"
            ) from None
    return host, int(port)


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def probe(host: str, port: int, flag: str, timeout_s: float = RAY_PROBE_TIMEOUT_S) -> None:
    """One TCP connection to ``host:port`` within ``timeout_s``, or one line saying that
    nothing answers there (Ray would retry it without end)."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        timed_out = isinstance(exc, TimeoutError)
        why = f"no answer in {timeout_s:g} s" if timed_out else exc.strerror or str(exc)
        raise CatvizError(
            f"{flag} {host}:{port}: nothing answers there ({why}); start the cluster "
            "(ray start --head) or check the address"
        ) from None


def _ray_address_of(ray: Any, address: str) -> tuple[str, int]:
    """``address`` as (host, port), ``auto`` read the way Ray reads it (RAY_ADDRESS, or
    the cluster last started on this machine)."""
    parsed = check_ray_address(address)
    if parsed is not None:
        return parsed
    # Ray's own reading of "auto" (private, but the one place its rules live)
    from ray._private.services import get_ray_address_from_environment

    found = get_ray_address_from_environment("auto", None)
    if not found or found == "local":
        raise CatvizError(
            "--ray-address auto: no Ray cluster was started on this machine (and RAY_ADDRESS"
            " is not set); start one with `ray start --head`, or leave out --ray-address "
            "to run on a local Ray of --workers CPUs"
        )
    try:
        return check_ray_address(found) or ("", 0)
    except CatvizError:
        raise CatvizError(f"--ray-address auto: Ray's address {found!r} is not HOST:PORT") from None


@contextlib.contextmanager
def loopback(ray: Any) -> Iterator[None]:
    """Ray (this process and each one it starts) on the loopback address only, for the
    duration (:data:`RAY_LOOPBACK_ENV`)."""
    constants = ray._private.ray_constants  # read once at import: set it here as well
    before = os.environ.get(RAY_LOOPBACK_ENV), constants.ENABLE_RAY_CLUSTER
    os.environ[RAY_LOOPBACK_ENV] = "0"
    constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if before[0] is None:
            os.environ.pop(RAY_LOOPBACK_ENV, None)
        else:
            os.environ[RAY_LOOPBACK_ENV] = before[0]
        constants.ENABLE_RAY_CLUSTER = before[1]


def _init_kwargs(**extra: Any) -> dict[str, Any]:
    return {
        "include_dashboard": False,
        "log_to_driver": False,
        "configure_logging": False,
        "runtime_env": {"env_vars": WORKER_ENV},
        **extra,
    }


def _no_sigterm_note(record: logging.LogRecord) -> bool:
    """False for Ray's warning that ray.init in a thread other than the main one sets no
    SIGTERM handler: catviz keeps its own, and the warning would be a second line."""
    return not str(record.msg).startswith("SIGTERM handler is not set")


@contextlib.contextmanager
def joined_ray(ray: Any, address: str) -> Iterator[None]:
    """This process joined to the cluster at ``address`` (see the module docstring);
    left again at the end. The cluster itself keeps running."""
    host, port = _ray_address_of(ray, address)
    probe(host, port, "--ray-address")
    with loopback(ray) if is_loopback(host) else contextlib.nullcontext():
        # ray.init keeps retrying a port that accepts but does not answer as Ray would:
        # it runs in a thread, and a cluster that has not answered in time is one line.
        # Joining starts no process, so nothing dies with the thread.
        outcome: list[BaseException | None] = []

        def join() -> None:
            try:
                ray.init(
                    address=f"{host}:{port}" if ":" not in host else f"[{host}]:{port}",
                    **_init_kwargs(),
                )
                outcome.append(None)
            except BaseException as exc:  # handed to the main thread
                outcome.append(exc)

        thread = threading.Thread(target=join, name="ray-join", daemon=True)
        worker_log = logging.getLogger("ray._private.worker")
        worker_log.addFilter(_no_sigterm_note)
        try:
            thread.start()
            thread.join(RAY_CONNECT_TIMEOUT_S)
        finally:
            worker_log.removeFilter(_no_sigterm_note)
        if not outcome:
            raise ExitNowError(
                f"--ray-address {address}: {host}:{port} accepts connections but no Ray "
                f"cluster answered in {RAY_CONNECT_TIMEOUT_S:g} s; is it a Ray GCS port "
                "(6379 by default) of the same Ray version?"
            )
        if outcome[0] is not None:
            raise CatvizError(
                f"--ray-address {address}: could not join the cluster ({_first_line(outcome[0])})"
            ) from None
        try:
            yield
        finally:
            ray.shutdown()


@contextlib.contextmanager
def local_ray(workers: int) -> Iterator[str]:
    """A local Ray of ``workers`` CPUs for the duration, on the loopback address only and
    reaped however this process ends (module docstring); yields its GCS address."""
    from catviz.core.procs import Reaper

    ray = import_ray(f"--workers {workers}")
    # RAY_ADDRESS would turn ray.init into joining that cluster: --workers means a local
    # Ray (a cluster is --ray-address, auto for the one RAY_ADDRESS names)
    address_env = os.environ.pop("RAY_ADDRESS", None)
    on_sigterm = signal.getsignal(signal.SIGTERM)
    try:
        with loopback(ray), Reaper() as reaper, reaper.following():
            try:
                # In the main thread: Ray's servers end with the thread that started them.
                ray.init(num_cpus=workers, **_init_kwargs())
            except Exception as exc:
                raise CatvizError(
                    f"--workers {workers}: Ray did not start ({_first_line(exc)})"
                ) from None
            finally:  # ray.init puts in its own, which exits with status 15
                signal.signal(signal.SIGTERM, on_sigterm)
            try:
                yield ray.get_runtime_context().gcs_address
            finally:
                ray.shutdown()
    finally:
        if address_env is not None:
            os.environ["RAY_ADDRESS"] = address_env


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
