"""``catviz review export`` and ``catviz review import``: flagged label frames out to a
human and the edited masks back. The options, handed over as a
:class:`~catviz.labels.review.ReviewExportRequest` / ``ReviewImportRequest``; the work is
:func:`catviz.labels.review.run_review_export` / ``run_review_import``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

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
    from catviz.labels.review import ReviewExportRequest, run_review_export

    run_review_export(ReviewExportRequest(labels_dir=labels_dir, out=out, recording=recording))


def import_(
    review_dir: Annotated[Path, typer.Argument(help="Review folder made by `review export`.")],
    into: Annotated[Path, typer.Option("--into", help="Labels folder to merge into.")],
) -> None:
    """Validate edited masks and merge them into the labels as human-refined."""
    from catviz.labels.review import ReviewImportRequest, run_review_import

    run_review_import(ReviewImportRequest(review_dir=review_dir, into=into))


app.command("export")(export)
app.command("import")(import_)
