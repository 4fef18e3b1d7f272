"""``catviz ...`` as a user runs it: a fresh interpreter, output captured as text."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def catviz(
    *args: str | Path, cwd: Path | None = None, timeout: float = 600
) -> subprocess.CompletedProcess:
    """Run ``python -m catviz.cli ARGS`` and return the finished process (never raises
    on a non-zero exit: the test reads ``returncode``, ``stdout`` and ``stderr``)."""
    return subprocess.run(
        [sys.executable, "-m", "catviz.cli", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
