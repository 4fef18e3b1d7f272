"""``catviz label``: the options; the work is :func:`catviz.labels.run.run_label`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.labels.backends import BACKENDS
from catviz.labels.health import MIN_CONFIDENCE, HealthThresholds
from catviz.labels.labeler import DEFAULT_MAX_SEEDLESS_S
from catviz.labels.seeds import SeedParams


def label(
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
    start: opts.StartOpt = None,
    end: opts.EndOpt = None,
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
    progress: opts.ProgressOpt = True,
) -> None:
    """Dense positive masks from the robot's trajectory, with health, for every frame."""
    from catviz.labels.run import LabelRequest, run_label

    run_label(
        LabelRequest(
            recordings=recordings,
            out=out,
            backend=backend,
            detector=detector,
            sam=sam,
            profile=profile,
            start=start,
            end=end,
            every=every,
            min_confidence=min_confidence,
            min_iou=min_iou,
            min_support=min_support,
            max_seedless=max_seedless,
            bg_height=bg_height,
            redo=redo,
            workers=workers,
            ray_address=ray_address,
            config=opts.recording_config(
                config_file,
                rgb_topic,
                depth_topic,
                camera_info_topic,
                pose_topic,
                intrinsics,
                profile=profile,
            ),
            profiles_file=profiles_file,
            threads=threads,
            progress=progress,
        )
    )
