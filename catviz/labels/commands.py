"""``catviz label``, ``catviz review export``, ``catviz review import``: plain Typer functions.

Register with::

    app.command("label")(label_command)
    review = typer.Typer(help="Human review of flagged label frames.")
    review.command("export")(review_export_command)
    review.command("import")(review_import_command)
    app.add_typer(review, name="review")

Each raises :class:`catviz.errors.CatvizError` for user mistakes (the CLI prints one line
and exits 2) and prints a one-paragraph summary at the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from catviz import options as opts
from catviz.console import progress_bar
from catviz.errors import CatvizError
from catviz.labels.backends import BACKENDS, make_backend
from catviz.labels.health import DEFAULT_MIN_CONFIDENCE, DEFAULT_MIN_IOU, HealthThresholds
from catviz.labels.labeler import label_recording
from catviz.labels.review import export_review, import_review
from catviz.labels.seeds import SeedParams
from catviz.paths import check_output_dir
from catviz.profiles import PROFILE_NAMES, get_profile


def label_command(
    recording: Annotated[Path, typer.Argument(help="Recording: ROS 1 .bag or ROS 2 bag folder.")],
    out: Annotated[Path, typer.Option("--out", help="Labels folder (created; a rerun resumes "
                                      "and never overwrites human masks).")],
    backend: Annotated[str, typer.Option(
        "--backend", help=f"Mask backend: {', '.join(BACKENDS)}. classic = GrabCut + optical "
                          "flow, offline; grounded-sam2 = GroundingDINO + SAM 2.")] = "classic",
    detector: Annotated[str | None, typer.Option(
        "--detector", help="GroundingDINO hub id or local folder (grounded-sam2).")] = None,
    sam: Annotated[str | None, typer.Option(
        "--sam", help="SAM 2 hub id or local folder (grounded-sam2).")] = None,
    profile: Annotated[str, typer.Option(
        "--profile", help=f"Robot profile for footprint and horizon: "
                          f"{', '.join(PROFILE_NAMES)}.")] = "wheeled",
    start: Annotated[float | None, typer.Option(
        "--start", help="Start, seconds from the bag's first message.")] = None,
    end: Annotated[float | None, typer.Option(
        "--end", help="End, seconds from the bag's first message.")] = None,
    every: Annotated[int, typer.Option("--every", min=1,
                                       help="Keep every N-th colour image.")] = 1,
    min_confidence: Annotated[float, typer.Option(
        "--min-confidence", help="Flag a frame whose backend confidence is below this "
                                 "(classic: forward-backward flow consistency; SAM 2: "
                                 "predicted IoU).")] = DEFAULT_MIN_CONFIDENCE,
    min_iou: Annotated[float, typer.Option(
        "--min-iou", help="Flag a frame whose IoU with the flow-propagated previous mask is "
                          "below this.")] = DEFAULT_MIN_IOU,
    bg_height: Annotated[float, typer.Option(
        "--bg-height", min=0.01, max=100.0,
        help="Points this many metres above the path are sure background.")
    ] = SeedParams.bg_height_m,
    redo: Annotated[bool, typer.Option(
        "--redo", help="Recompute stored machine-made frames (human masks are kept).")] = False,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
    profiles_file: opts.ProfilesFileOpt = None,
) -> None:
    """Dense positive masks from the robot's trajectory, with health, for every frame."""
    if not recording.exists():
        raise CatvizError(f"{recording}: recording not found")
    check_output_dir(out, "--out", [recording])
    for name, v in (("--min-confidence", min_confidence), ("--min-iou", min_iou)):
        if not 0.0 <= v <= 1.0:
            raise CatvizError(f"{name} {v}: must be between 0 and 1")
    prof = get_profile(profile, profiles_file)
    config = opts.recording_config(config_file, rgb_topic, depth_topic, camera_info_topic,
                                   pose_topic, intrinsics, profile=profile)
    be = make_backend(backend, detector=detector, sam=sam)
    console = Console(stderr=True)
    with progress_bar(console, transient=True) as bar:
        task = bar.add_task(f"label {recording.name}", total=None)

        def tick(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total)

        s = label_recording(recording, out, be, config, prof,
                            HealthThresholds(min_confidence, min_iou),
                            SeedParams(bg_height_m=bg_height), start, end, every, redo, tick)
    skipped = sum(s.skipped.values())
    console.print(
        f"{s.folder}: {s.frames} frames, {s.computed} labelled ({s.proposed} fresh proposals), "
        f"{s.resumed} resumed, {s.human} human kept, [bold]{s.flagged} flagged[/bold]"
        + (f", {skipped} skipped by the reader ({dict(s.skipped)})" if skipped else "")
        + f" in {s.seconds:.1f} s. Review: catviz review export {s.folder} --out review/")


def review_export_command(
    labels_dir: Annotated[Path, typer.Argument(help="Labels folder made by `catviz label`.")],
    out: Annotated[Path, typer.Option("--out", help="Review folder to write.")],
    recording: Annotated[Path | None, typer.Option(
        "--recording", help="The recording, if it moved since labelling.")] = None,
) -> None:
    """Export flagged frames (image, proposal, empty editable mask) for a human."""
    check_output_dir(out, "--out", [labels_dir, *([recording] if recording else [])])
    console = Console(stderr=True)
    with console.status("exporting flagged frames"):
        s = export_review(labels_dir, out, recording)
    console.print(f"{s.folder}: {s.frames} flagged frames exported"
                  + (f", {s.missing_images} not found in the recording" if s.missing_images
                     else "")
                  + f". Paint each */edit.png (see {s.folder / 'README.txt'}), then: "
                    f"catviz review import {s.folder} --into {labels_dir}")


def review_import_command(
    review_dir: Annotated[Path, typer.Argument(help="Review folder made by `review export`.")],
    into: Annotated[Path, typer.Option("--into", help="Labels folder to merge into.")],
) -> None:
    """Validate edited masks and merge them into the labels as human-refined."""
    console = Console(stderr=True)
    with console.status("importing reviewed masks"):
        s = import_review(review_dir, into)
    console.print(f"{s.folder}: {s.imported} human masks imported, {s.unreviewed} left "
                  f"unreviewed (all black), {s.already_human} unchanged")
