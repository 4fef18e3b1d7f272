"""The one progress bar every long command shows (replay, synth, label, train, eval,
export, drive): description, bar, done/total, elapsed; optional extra fields."""

from __future__ import annotations

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

# The status line while catworld's renderer compiles (catviz.synth.renderer.compile_renderer)
RENDERER_STATUS = "loading the renderer (the first run after an install compiles it: ~30 s)"


def progress_bar(
    console: Console | None = None,
    *,
    fields: str | None = None,
    remaining: bool = False,
    transient: bool = False,
    enabled: bool = True,
) -> Progress:
    """A rich Progress. ``fields``: a format of the task's own fields shown after the
    count (e.g. ``"loss {task.fields[loss]:.4f}"``); ``remaining``: an estimate of the time
    left; ``transient``: the bar disappears when done; ``enabled`` False: nothing drawn."""
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn()]
    if fields:
        columns.append(TextColumn(fields))
    columns.append(TimeElapsedColumn())
    if remaining:
        columns.append(TimeRemainingColumn())
    return Progress(*columns, console=console, transient=transient, disable=not enabled)


def rate_text(per_s: float, unit: str = "frames") -> str:
    """A rate for a progress bar: one decimal below 10 (``0.9 frames/s``, not ``1``; a
    busy machine's replay must not read ``0 frames/s``), whole numbers above."""
    return f"{per_s:.1f} {unit}/s" if per_s < 9.95 else f"{per_s:.0f} {unit}/s"
