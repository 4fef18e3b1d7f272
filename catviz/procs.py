"""Child processes catviz starts (Rerun viewers and servers) and must not leave behind.

The ``rerun`` launcher starts the viewer binary as a child of its own, so a child is
started in a new process group and the whole group is stopped.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Sequence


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
