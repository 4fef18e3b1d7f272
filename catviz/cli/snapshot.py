"""``catviz snapshot``: the options, handed over as a
:class:`~catviz.viz.snapshot.SnapshotRequest`; the work is
:func:`catviz.viz.snapshot.run_snapshot`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def snapshot(
    recording: Annotated[Path, typer.Argument(help="An .rrd written by catviz replay.")],
    frame: Annotated[int, typer.Option(help="Frame index on the 'frame' timeline.")] = 0,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("snapshot.png"),
    view: Annotated[
        list[str] | None, typer.Option(help="Also write a PNG of this view (repeatable).")
    ] = None,
) -> None:
    """A PNG of the viewer at one frame, with the recording's blueprint (headless viewer)."""
    from catviz.viz.snapshot import SnapshotRequest, run_snapshot

    run_snapshot(
        SnapshotRequest(recording=recording, frame=frame, out=out, views=tuple(view or ()))
    )
