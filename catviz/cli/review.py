"""``catviz review export`` and ``catviz review import``: flagged label frames out to a
human and the edited masks back (the work: :mod:`catviz.labels.review`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from catviz.core.paths import check_output_dir
from catviz.labels.review import export_review, import_review

app = typer.Typer(
    help="Send flagged label frames to a human and merge the edits back.", no_args_is_help=True
)


def export(
    labels_dir: Annotated[Path, typer.Argument(help="Labels folder made by `catviz label`.")],
    out: Annotated[Path, typer.Option("--out", help="Review folder to write.")],
    recording: Annotated[
        Path | None, typer.Option("--recording", help="The recording, if it moved since labelling.")
    ] = None,
) -> None:
    """Export flagged frames (image, proposal, empty editable mask) for a human."""
    check_output_dir(out, "--out", [labels_dir, *([recording] if recording else [])])
    console = Console(stderr=True)
    with console.status("exporting flagged frames"):
        s = export_review(labels_dir, out, recording)
    console.print(
        f"{s.folder}: {s.frames} flagged frames exported"
        + (f", {s.missing_images} not found in the recording" if s.missing_images else "")
        + f". Paint each */edit.png (see {s.folder / 'README.txt'}), then: "
        f"catviz review import {s.folder} --into {labels_dir}",
        markup=False,
    )


def import_(
    review_dir: Annotated[Path, typer.Argument(help="Review folder made by `review export`.")],
    into: Annotated[Path, typer.Option("--into", help="Labels folder to merge into.")],
) -> None:
    """Validate edited masks and merge them into the labels as human-refined."""
    console = Console(stderr=True)
    with console.status("importing reviewed masks"):
        s = import_review(review_dir, into)
    console.print(
        f"{s.folder}: {s.imported} human masks imported, {s.unreviewed} left "
        f"unreviewed (all black), {s.already_human} unchanged",
        markup=False,
    )


app.command("export")(export)
app.command("import")(import_)
