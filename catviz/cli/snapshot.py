"""``catviz snapshot``: a PNG of the viewer at one frame of an .rrd."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

console = Console()


def snapshot(
    recording: Annotated[Path, typer.Argument(help="An .rrd written by catviz replay.")],
    frame: Annotated[int, typer.Option(help="Frame index on the 'frame' timeline.")] = 0,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("snapshot.png"),
    view: Annotated[
        list[str] | None, typer.Option(help="Also write a PNG of this view (repeatable).")
    ] = None,
) -> None:
    """A PNG of the viewer at one frame, with the recording's blueprint (headless viewer)."""
    from catviz.core.paths import check_output_file
    from catviz.viz.snapshot import snapshot as take

    check_output_file(out, "--out", [recording])
    written = take(recording, frame, out, list(view or []))
    for name, path in written.items():
        console.print(f"wrote {path} ({name})", highlight=False)
