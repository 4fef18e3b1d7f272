"""What a written result says about how it was made: the commit, the command, paths
relative to the checkout (never this machine's folders), strict JSON.

A leaf module: training, evaluation and export all record provenance through it.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

from catviz.core.assets import REPO_ROOT


def git_commit() -> str | None:
    """The checkout's commit (None outside a git checkout or without git)."""
    try:
        return (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                cwd=REPO_ROOT,
                timeout=5,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        return None


def portable_path(path: Path | str) -> str:
    """``path`` relative to the repository when it lies inside it (provenance written
    into shipped files must not carry this machine's folders), else as given: a user's
    own outputs (an export's metadata, their checkpoint) keep the path that finds their
    recording. A file shipped from outside data is cleaned when it is shipped."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def portable_arg(arg: str) -> str:
    """One command-line argument without this machine's folders: an absolute path inside
    the checkout becomes relative to it, one outside it ``.../<its last name>``
    (``--opt=/abs/path`` too); any other argument is kept."""
    prefix, sep, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
    if not value.startswith("/"):
        return arg
    try:
        short = str(Path(value).resolve().relative_to(REPO_ROOT))
    except ValueError:
        short = f".../{Path(value).name}"
    return f"{prefix}{sep}{short}"


def command_line() -> str:
    """The command that ran, with a script of the checkout by its path in the checkout
    (``python experiments/table4.py ...``) and no path of this machine
    (:func:`portable_arg`)."""
    script = Path(sys.argv[0])
    head = script.name  # a console script (catviz), wherever its venv is
    if script.suffix == ".py":  # python path/to/script.py inside the checkout
        try:
            rel = script.resolve().relative_to(REPO_ROOT)
            head = "python " + rel.as_posix()
        except ValueError:
            pass
    return " ".join([head, *(portable_arg(a) for a in sys.argv[1:])])


def json_safe(x: Any) -> Any:
    """NaN/inf (an undefined metric) -> None, recursively, so config.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x
