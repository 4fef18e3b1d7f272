"""``catviz label``, ``catviz review export``, ``catviz review import``: plain Typer functions.

Register with::

    app.command("label")(label_command)
    review = typer.Typer(help="Human review of flagged label frames.")
    review.command("export")(review_export_command)
    review.command("import")(review_import_command)
    app.add_typer(review, name="review")

Each raises :class:`catviz.core.errors.CatvizError` for user mistakes (the CLI prints one line
and exits 2) and prints a one-paragraph summary at the end.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

from catviz import options as opts
from catviz.config import ReplayConfig
from catviz.core.console import progress_bar
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.io.bag import recording_name
from catviz.jobs.fanout import WorkerStats, fan_out, path_bytes, summary_rows
from catviz.labels.backends import BACKENDS, make_backend
from catviz.labels.health import MIN_CONFIDENCE, HealthThresholds, default_thresholds
from catviz.labels.labeler import DEFAULT_MAX_SEEDLESS_S, LabelSummary, label_recording
from catviz.labels.review import export_review, import_review
from catviz.labels.seeds import SeedParams
from catviz.profiles import RobotProfile, get_profile


@dataclass(frozen=True)
class LabelJob:
    """One recording's ``catviz label`` run, as a picklable job for :func:`fan_out`."""

    recording: Path
    out: Path
    backend: str
    detector: str | None
    sam: str | None
    config: ReplayConfig
    profile: RobotProfile
    thresholds: HealthThresholds
    seed_params: SeedParams
    start: float | None
    end: float | None
    every: int
    redo: bool
    max_seedless_s: float = DEFAULT_MAX_SEEDLESS_S


def label_job(job: LabelJob, progress=None) -> LabelSummary:
    """Label one recording: the same code path in this process and in a Ray worker (the
    backend is built where it runs). ``progress(done, total)`` after every frame."""
    be = make_backend(job.backend, detector=job.detector, sam=job.sam)
    return label_recording(
        job.recording,
        job.out,
        be,
        job.config,
        job.profile,
        job.thresholds,
        job.seed_params,
        job.start,
        job.end,
        job.every,
        job.redo,
        progress,
        max_seedless_s=job.max_seedless_s,
    )


def label_command(
    recordings: Annotated[
        list[Path], typer.Argument(help="Recordings: ROS 1 .bag or ROS 2 bag folders.")
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Labels folder (created; a rerun resumes "
            "and never overwrites human masks). With several "
            "recordings: one folder each, `<out>/<recording>/`.",
        ),
    ],
    backend: Annotated[
        str,
        typer.Option(
            "--backend",
            help=f"Mask backend: {', '.join(BACKENDS)}. classic = GrabCut + optical "
            "flow, offline; grounded-sam2 = GroundingDINO + SAM 2.",
        ),
    ] = "classic",
    detector: Annotated[
        str | None,
        typer.Option("--detector", help="GroundingDINO hub id or local folder (grounded-sam2)."),
    ] = None,
    sam: Annotated[
        str | None, typer.Option("--sam", help="SAM 2 hub id or local folder (grounded-sam2).")
    ] = None,
    profile: Annotated[
        str,
        typer.Option(
            "--profile",
            help="Robot profile for footprint and horizon: a name in the profiles file "
            "(`catviz profiles show` lists them).",
        ),
    ] = "wheeled",
    start: Annotated[
        float | None, typer.Option("--start", help="Start, seconds from the bag's first message.")
    ] = None,
    end: Annotated[
        float | None, typer.Option("--end", help="End, seconds from the bag's first message.")
    ] = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Keep every N-th colour image.")] = 1,
    min_confidence: Annotated[
        float | None,
        typer.Option(
            "--min-confidence",
            help="Flag a frame whose backend confidence is below this "
            "(classic: forward-backward flow consistency; SAM 2: predicted IoU). "
            "Default per backend: "
            + ", ".join(f"{b} {v:g}" for b, v in MIN_CONFIDENCE.items())
            + ".",
            show_default=False,
        ),
    ] = None,
    min_iou: Annotated[
        float,
        typer.Option(
            "--min-iou",
            help="Flag a frame whose IoU with the flow-propagated previous mask is below this.",
        ),
    ] = HealthThresholds.min_iou,
    min_support: Annotated[
        float,
        typer.Option(
            "--min-support",
            help="Flag a frame whose label the visible footprint covers less than this "
            "share of (a label grown far beyond a barely visible path).",
        ),
    ] = HealthThresholds.min_support,
    max_seedless: Annotated[
        float,
        typer.Option(
            "--max-seedless",
            min=0.0,
            help="Seconds a label is carried by optical flow with no trajectory in view; "
            "later frames stay unlabelled (training skips them) until the path is back.",
        ),
    ] = DEFAULT_MAX_SEEDLESS_S,
    bg_height: Annotated[
        float,
        typer.Option(
            "--bg-height",
            min=0.01,
            max=100.0,
            help="Points this many metres above the path are sure background.",
        ),
    ] = SeedParams.bg_height_m,
    redo: Annotated[
        bool,
        typer.Option("--redo", help="Recompute stored machine-made frames (human masks are kept)."),
    ] = False,
    workers: opts.WorkersOpt = 1,
    ray_address: opts.RayAddressOpt = None,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
    profiles_file: opts.ProfilesFileOpt = None,
    threads: opts.ThreadsOpt = None,
) -> None:
    """Dense positive masks from the robot's trajectory, with health, for every frame."""
    from catviz.core.threads import apply_threads

    apply_threads(threads)
    missing = [str(r) for r in recordings if not r.exists()]
    if missing:
        raise CatvizError(f"{', '.join(missing)}: recording not found")
    names = [recording_name(r) for r in recordings]
    if len(set(names)) != len(names):
        raise CatvizError("two recordings share a name; their label folders would collide")
    check_output_dir(out, "--out", recordings)
    thresholds = HealthThresholds(
        default_thresholds(backend).min_confidence if min_confidence is None else min_confidence,
        min_iou,
        min_support,
    )
    for name, v in (
        ("--min-confidence", thresholds.min_confidence),
        ("--min-iou", min_iou),
        ("--min-support", min_support),
    ):
        if not 0.0 <= v <= 1.0:
            raise CatvizError(f"{name} {v}: must be between 0 and 1")
    prof = get_profile(profile, profiles_file)
    config = opts.recording_config(
        config_file,
        rgb_topic,
        depth_topic,
        camera_info_topic,
        pose_topic,
        intrinsics,
        profile=profile,
    )
    make_backend(backend, detector=detector, sam=sam)  # a bad backend: one line, up front
    folders = [out] if len(recordings) == 1 else [out / n for n in names]
    jobs = [
        LabelJob(
            r,
            f,
            backend,
            detector,
            sam,
            config,
            prof,
            thresholds,
            SeedParams(bg_height_m=bg_height),
            start,
            end,
            every,
            redo,
            max_seedless,
        )
        for r, f in zip(recordings, folders, strict=True)
    ]
    console = Console(stderr=True)
    if len(jobs) == 1 and workers == 1 and ray_address is None:
        # one recording here: a bar over its frames (the fan-out's counts recordings)
        with progress_bar(console, transient=True) as bar:
            task = bar.add_task(f"label {names[0]}", total=None)
            summaries = [
                label_job(
                    jobs[0], lambda done, total: bar.update(task, completed=done, total=total)
                )
            ]
        stats: list[WorkerStats] = []
    else:
        summaries, stats = fan_out(
            label_job,
            jobs,
            names,
            workers=workers,
            address=ray_address,
            sizes=[path_bytes(j.recording) for j in jobs],
            what="recordings to label",
            log=lambda line: console.print(line, highlight=False, markup=False),
        )
    for s in summaries:
        skipped = sum(s.skipped.values())
        console.print(
            f"{escape(str(s.folder))}: {s.frames} frames, {s.computed} labelled "
            f"({s.proposed} fresh proposals), {s.resumed} resumed, {s.human} human kept, "
            f"{s.unlabelled} unlabelled (no trajectory in view), "
            f"[bold]{s.flagged} flagged[/bold]{escape(flag_detail(s))}"
            + (
                f", {skipped} skipped by the reader ({escape(str(dict(s.skipped)))})"
                if skipped
                else ""
            )
            + f" in {s.seconds:.1f} s. Review: catviz review export "
            + escape(f"{s.folder} --out review/")
        )
    if len(stats) > 1 or workers > 1:
        for label, value in summary_rows(stats):
            console.print(f"{label}: {value}", highlight=False, markup=False)


def flag_detail(s: LabelSummary) -> str:
    """`` (confidence 3, temporal IoU 5; 2 from an earlier run)``: what the flags of a
    summary are, by the check that failed; empty when nothing is flagged."""
    if not s.flagged:
        return ""
    parts = [", ".join(f"{kind} {n}" for kind, n in s.reasons.most_common())]
    earlier = s.flagged - s.flagged_now
    if earlier:
        parts.append(f"{earlier} from an earlier run")
    return f" ({'; '.join(p for p in parts if p)})"


def review_export_command(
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


def review_import_command(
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
