"""Peak resident memory of a piece of code, measured in a fresh child process.

The test process's own ``ru_maxrss`` only grows past its earlier peak (a full suite may
already be above 1 GB), so a bomb that decoded 900 MP could hide under it; a fresh child
reports its own peak. Not with ``getrusage``: Linux carries the forking process's peak
over ``exec`` into the child's ``ru_maxrss`` (a child of an 880 MB pytest read 880 MB);
``VmHWM`` in ``/proc/self/status`` is the peak of the child's own address space alone.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_TRAILER = """
for _line in open("/proc/self/status"):
    if _line.startswith("VmHWM:"):
        print("peak_kb", _line.split()[1])
"""


def peak_rss_mb(code: str, *args: str, timeout_s: float = 300) -> tuple[float, str]:
    """Run ``code`` (Python source; ``sys.argv[1:]`` = ``args``) in a fresh interpreter
    from the repo root; its peak RSS in MB (VmHWM when it ends) and its stdout.
    Fails on a non-zero exit, with the child's stderr."""
    proc = subprocess.run(
        [sys.executable, "-c", code + _TRAILER, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1].split()
    assert last[0] == "peak_kb", proc.stdout
    return int(last[1]) / 1024, proc.stdout
