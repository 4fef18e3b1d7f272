"""Child processes catviz starts (Rerun viewers and servers, a local Ray) and must not
leave behind.

The ``rerun`` launcher starts the viewer binary as a child of its own, so a child is
started in a new process group and the whole group is stopped. Ray starts its own
processes; a :class:`Reaper` stops them even when catviz is killed with SIGKILL.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence


def start_group(cmd: Sequence[str], **popen_kwargs) -> subprocess.Popen:
    """Start ``cmd`` as the leader of a new process group."""
    return subprocess.Popen(list(cmd), start_new_session=True, **popen_kwargs)


def stop_group(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM the process group, then SIGKILL it if it has not exited in ``timeout_s``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=timeout_s)
            return
        except subprocess.TimeoutExpired:
            continue


# ----------------------------------------------------------------------------- reaper
# Processes a library starts for catviz (Ray's servers and agents) that would outlive a
# catviz killed with SIGKILL. A reaper is a small process of its own session (Ctrl-C at
# the terminal does not reach it) that reads "pid start-time" lines on its stdin; when
# the stdin closes, which the kernel does however catviz ends, it stops every process it
# was told about that still runs (the start time tells a reused pid apart).

REAPER_GRACE_S = 3.0  # SIGTERM, then SIGKILL after this long
REAPER_POLL_S = 0.5  # how often new processes below this one are handed to the reaper


class Reaper:
    """The reaper of this process (context manager): :meth:`watch` the processes it must
    stop; leaving the context stops them all and waits for the reaper."""

    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._sent: set[tuple[int, float]] = set()

    def __enter__(self) -> Reaper:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "catviz.core.procs"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            start_new_session=True,
            text=True,
        )
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        with contextlib.suppress(OSError):
            self._proc.stdin.close()  # the reaper's cue
        try:
            self._proc.wait(timeout=REAPER_GRACE_S + 5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - it stops within the grace
            self._proc.kill()

    def children(self) -> set[tuple[int, float]]:
        """(pid, start time) of every process below this one, the reaper's aside."""
        import psutil

        out = set()
        for child in psutil.Process().children(recursive=True):
            with contextlib.suppress(psutil.Error):
                if self._proc is None or child.pid != self._proc.pid:
                    out.add((child.pid, child.create_time()))
        return out

    def watch(self, processes: set[tuple[int, float]]) -> None:
        """Have the reaper stop ``processes`` (from :meth:`children`) when this one ends."""
        assert self._proc is not None and self._proc.stdin is not None
        new = processes - self._sent
        self._sent |= new
        lines = "".join(f"{pid} {started!r}\n" for pid, started in sorted(new))
        with contextlib.suppress(OSError, ValueError):  # a reaper gone early: nothing to do
            self._proc.stdin.write(lines)
            self._proc.stdin.flush()

    @contextlib.contextmanager
    def following(self) -> Iterator[None]:
        """Watch every process that starts below this one for the duration (checked every
        :data:`REAPER_POLL_S`: a library starts its workers when it needs them)."""
        before = self.children()
        stop = threading.Event()

        def follow() -> None:
            while not stop.wait(REAPER_POLL_S):
                self.watch(self.children() - before)

        thread = threading.Thread(target=follow, name="reaper-follow", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
            self.watch(self.children() - before)


def reap(watched: dict[int, float], grace_s: float = REAPER_GRACE_S) -> None:
    """SIGTERM every process of ``watched`` (pid -> start time) still running as itself,
    SIGKILL what is left after ``grace_s``."""
    import psutil

    alive = []
    for pid, started in watched.items():
        with contextlib.suppress(psutil.Error):
            proc = psutil.Process(pid)
            if proc.create_time() == started and proc.status() != psutil.STATUS_ZOMBIE:
                alive.append(proc)
    for proc in alive:
        with contextlib.suppress(psutil.Error):
            proc.terminate()
    _, left = psutil.wait_procs(alive, timeout=grace_s)
    for proc in left:
        with contextlib.suppress(psutil.Error):
            proc.kill()
    psutil.wait_procs(left, timeout=grace_s)


def _reaper_main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver's Ctrl-C is the driver's
    watched: dict[int, float] = {}
    for line in sys.stdin:
        pid, started = line.split()
        watched[int(pid)] = float(started)
    reap(watched)


if __name__ == "__main__":
    _reaper_main()
