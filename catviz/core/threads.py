"""How catviz uses the CPU: one thread policy, set by every command as it starts.

What oversubscribed a shared machine, measured on the 2-core development machine while
other engineers' jobs ran beside it (details and numbers: docs/performance.md):

- **OpenMP spin-waiting.** torch's OpenMP (libgomp) threads, and numba's own copy of
  libgomp, busy-wait after every parallel region for the next one. With ~300 regions a
  frame, the waiting threads took the cores from the thread that had work, from Rerun's
  writer and from everybody else: 30 demo frames cost 31 s of CPU with the default
  policy and 9.4 s with ``OMP_WAIT_POLICY=PASSIVE`` (threads sleep when they wait).
  Set before torch or numba load (:func:`configure_environment`), which is why catviz
  is imported first; a program that imports torch first gets a warning instead.
- **torch's intra-op threads.** Every op ends at a barrier that waits for its slowest
  thread; on a busy machine one preempted thread stalls the op for a scheduler slice.
  Commands that run the model frame by frame (replay, export) therefore run whole
  frames on separate threads (:func:`frame_parallel`), each frame single-threaded on a
  machine with up to 4 cores: nothing waits at a barrier, and every frame's numbers are
  those of a one-thread run, whatever the load. By default two frames a core run at
  once there (:func:`frame_split`): beside two busy threads of the same session, a
  2-profile replay took 2.05x its idle time with two frames at once, 1.55x with four.
- **OpenBLAS.** numpy's small matrix products ran on a thread per core that then
  busy-waited (a closed-loop render 49 -> 97 ms, benchmarks/drive_step.py): one thread.
- **OpenCV and numba** start a thread per core by default; they get the policy's count.
- **Rerun's** batcher and writer threads used 0.3 s of CPU over a 120-frame replay:
  left alone.
- **glibc's allocator** handed the decoder's activations (MBs each) back to the kernel
  as soon as torch freed them and faulted fresh zeroed pages in for the next frame's:
  23,000 page faults and 44 ms of kernel time per 4-profile frame, a quarter of it.
  catviz keeps freed memory for reuse instead (:func:`keep_freed_memory`).

The count is ``--threads N`` on the commands that compute, else :func:`default_threads`
(the cores this process may use, or ``OMP_NUM_THREADS`` when the user set it).
"""

from __future__ import annotations

import os
import sys
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

# Read by the libraries when they load, so set before numpy, torch or numba do.
LIBRARY_ENV = {
    # libgomp (torch's, and the one numba's OpenMP layer links): a waiting thread
    # sleeps instead of spinning.
    "OMP_WAIT_POLICY": "PASSIVE",
    # Intel's OpenMP, for torch builds that bring it: the same, in its words.
    "KMP_BLOCKTIME": "0",
    # numpy's OpenBLAS: catviz's matrix products are all (N, 3) @ (3, 3) small.
    "OPENBLAS_NUM_THREADS": "1",
}
# Frames in flight at most: past a few, replay waits for its own decoding and logging,
# and each frame holds its activations (tens of MB); more threads go to each frame.
MAX_PARALLEL_FRAMES = 4
# Frames at once per thread where nobody chose the count, up to MAX_PARALLEL_FRAMES. The
# kernel shares a session's CPU thread by thread: with a frame a core, two busy threads
# of the user's own left catviz at most one core of two (less while a frame waited on the
# main thread); with two a core, up to two thirds of the two. Idle it costs nothing
# measurable, and each frame more holds its activations (4 profiles: 707 -> 861 MB peak).
FRAMES_PER_THREAD = 2

T = TypeVar("T")
R = TypeVar("R")

_threads: int | None = None  # the count apply_threads set, None before
_chosen: bool | None = None  # whether it was chosen (threads_chosen), None before


# glibc malloc: blocks up to this size come from the heap, not a mapping of their own;
# and up to this much free memory stays at a heap's top (per arena) for the next
# frame's tensors. Setting either fixes both, so both are set. 32 MiB is the largest
# mmap threshold glibc accepts on 64-bit; a frame's largest activation is ~13 MB.
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 256 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h mallopt parameters


LATE_TORCH_WARNING = (
    "torch was imported before catviz, so its OpenMP threads spin while they wait (they "
    "read the wait policy when torch loads): beside one busy process a training step took "
    "8.7x its idle time, against 1.5x with catviz first; import catviz before torch"
)


def configure_environment() -> None:
    """Set :data:`LIBRARY_ENV` where the user has not (called when catviz is imported);
    warn where torch came first with threads that would spin (too late to set)."""
    torch = sys.modules.get("torch")
    if torch is not None and "OMP_WAIT_POLICY" not in os.environ and torch.get_num_threads() > 1:
        warnings.warn(LATE_TORCH_WARNING, RuntimeWarning, stacklevel=3)
    for key, value in LIBRARY_ENV.items():
        os.environ.setdefault(key, value)


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed blocks for reuse (:data:`MMAP_THRESHOLD_BYTES`,
    :data:`TRIM_THRESHOLD_BYTES`) instead of unmapping them; True when it applied.

    By default each large tensor is a mapping of its own, unmapped when freed, or the
    heap is trimmed back to the kernel as soon as a few MB at its top are free; either
    way the next frame's tensors fault in fresh pages that the kernel zeroes first (the
    module docstring has the cost). The price: up to 256 MiB of freed memory per malloc
    arena stays with the process. A no-op where the C library is not glibc, and where
    the user set ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` themselves.
    """
    if sys.platform != "linux" or any(
        k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")
    ):
        return False
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt  # glibc's; musl has no mallopt to find
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity: a container's or taskset's)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def _environment_count() -> int | None:
    """``OMP_NUM_THREADS`` when it is a count (set by the user, a parent catviz, Ray)."""
    value = os.environ.get("OMP_NUM_THREADS", "")
    return int(value) if value.isdigit() and int(value) > 0 else None


def default_threads() -> int:
    """``OMP_NUM_THREADS`` when set (by the user, or by an earlier ``--threads``), else
    the cores this process may use: what torch, OpenCV and numba take by themselves."""
    return _environment_count() or max(1, available_cores())


def threads_chosen() -> bool:
    """Whether the count is somebody's choice: ``--threads N`` (:func:`apply_threads`),
    or ``OMP_NUM_THREADS`` set for this process (by the user, a parent catviz, Ray)."""
    return _chosen if _chosen is not None else _environment_count() is not None


def frame_split(threads: int | None = None) -> tuple[int, int]:
    """(frames at once, torch threads per frame) for ``threads`` threads: up to
    :data:`MAX_PARALLEL_FRAMES` frames, the other threads shared out among them (2 -> 2
    frames of 1 thread, 16 -> 4 frames of 4).

    None: the policy's count (:func:`current_threads`); where nobody chose it
    (:func:`threads_chosen`), :data:`FRAMES_PER_THREAD` frames a thread, up to
    :data:`MAX_PARALLEL_FRAMES` (2 cores -> 4 frames of 1 thread), so that a busy
    machine's other threads do not take the share of every frame that waits."""
    n = current_threads() if threads is None else threads
    frames = max(1, min(n, MAX_PARALLEL_FRAMES))
    if threads is None and not threads_chosen():
        frames = max(frames, min(n * FRAMES_PER_THREAD, MAX_PARALLEL_FRAMES))
    return frames, max(1, n // frames)


def apply_threads(threads: int | None = None) -> int:
    """Give torch (intra-op), OpenCV and numba ``threads`` threads (None: the default);
    returns the count.

    The libraries already loaded are set now. An explicit count reaches the ones not
    loaded yet through their environment variables (so that a command which never needs
    torch does not pay its import), and so also reaches the processes catviz starts. The
    default leaves the environment alone: it is what each library takes by itself, and
    Ray then still gives each of its workers the one thread per task it sets."""
    global _threads, _chosen
    _chosen = threads is not None or _environment_count() is not None
    n = default_threads() if threads is None else int(threads)
    _threads = n
    env: dict[str, str] = {}
    # numba first: setting its count starts its pool, and its OpenMP layer then sets the
    # libgomp it shares with torch to numba's own size: where numba was imported before
    # (a script importing catviz.drive first, a test run), torch set before it kept
    # every core whatever the count said.
    if "numba" in sys.modules:
        import numba

        # numba sizes its pool at import: it can lower the count, not raise it
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    else:
        env["NUMBA_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(n)
    else:  # torch reads these when it starts its thread pools
        env.update(OMP_NUM_THREADS=str(n), MKL_NUM_THREADS=str(n))
    if "cv2" in sys.modules:
        import cv2

        cv2.setNumThreads(n)
    else:  # read when OpenCV starts its pool
        env["OPENCV_FOR_THREADS_NUM"] = str(n)
    if threads is not None:
        os.environ.update(env)
    return n


def current_threads() -> int:
    """The count of the last :func:`apply_threads`, else the default."""
    return default_threads() if _threads is None else _threads


def frame_parallel(
    fn: Callable[[T], R], items: Iterable[T], threads: int | None = None
) -> Iterator[tuple[T, Future[R]]]:
    """``fn`` over ``items`` with ``threads`` threads (None: the policy's), yielded in the
    items' order as (item, future); ``future.result()`` is fn's value or raises its error
    where the caller asks for it.

    The threads run several items at once, each item on its share of them
    (:func:`frame_split`: torch and OpenCV get that many threads while this runs; see the
    module docstring: frames in parallel instead of ops). One item more than run at once
    is in flight: while the caller uses one result, the threads work on the next ones.
    ``items`` is read on the caller's thread (a recording reader need not be
    thread-safe). One thread runs fn inline, in the caller's thread.
    """
    frames, per_frame = frame_split(threads)
    if frames <= 1:
        for item in items:
            done: Future[R] = Future()
            try:
                done.set_result(fn(item))
            except Exception as exc:  # handed to the caller, as a worker's would be
                done.set_exception(exc)
            yield item, done
        return
    import cv2
    import torch

    before = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(per_frame)
    cv2.setNumThreads(per_frame)
    pending: deque[tuple[T, Future[R]]] = deque()
    pool = ThreadPoolExecutor(frames, thread_name_prefix="catviz-frame")
    try:
        for item in items:
            pending.append((item, pool.submit(fn, item)))
            if len(pending) > frames:
                yield pending.popleft()
        while pending:
            yield pending.popleft()
    finally:  # also when the caller stops early or is interrupted: no work left behind
        for _, future in pending:
            future.cancel()
        pool.shutdown(wait=True)
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])
