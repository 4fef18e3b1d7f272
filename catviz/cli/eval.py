"""``catviz eval``: the options; the work is :func:`catviz.eval.run.run_eval`, imported
when the command runs so that ``catviz --help`` stays fast."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.eval.defaults import TRACE_WIDTH_FRAC
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION


def evaluate(
    recordings: Annotated[
        list[Path] | None,
        typer.Argument(help="Recordings (ROS 1 .bag, ROS 2 bag folders) to evaluate on."),
    ] = None,
    checkpoint: opts.CheckpointOpt = None,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Results folder: table2/table3/embodiment (and on catworld "
            "capability/planned_paths) as .md, .csv, .json, metrics.json and "
            "constant_map.npy.",
        ),
    ] = Path("results"),
    profile: Annotated[
        str | None,
        typer.Option(
            "--profile",
            help="Profile scored in Table II. Default: each recording's own robot "
            "(recordings), wheeled (NaviTrace, as in the paper).",
        ),
    ] = None,
    robot: opts.RobotOpt = None,
    navitrace: Annotated[
        Path | None,
        typer.Option(
            "--navitrace",
            help="A NaviTrace-format folder (images + JSON/JSONL/Parquet index) "
            "to evaluate on as well.",
        ),
    ] = None,
    navitrace_split: Annotated[
        str | None,
        typer.Option(
            "--navitrace-split",
            help="Only index files of this split (the hub's 'validation'; "
            "its 'test' split has no public traces).",
        ),
    ] = None,
    positives: Annotated[
        str,
        typer.Option(
            "--positives",
            help="Positive masks on recordings: 'trajectory' (the robot's own "
            "safety-buffered future path) or 'gt' (catworld's ground-truth "
            "traversable mask of the profile).",
        ),
    ] = "trajectory",
    every: Annotated[int, typer.Option("--every", min=1, help="Evaluate every N-th frame.")] = 1,
    trace_width: Annotated[
        float,
        typer.Option(
            "--trace-width",
            min=0.001,
            max=1.0,
            help="NaviTrace traces: width drawn, as a share of the image width (the safety "
            "buffer).",
        ),
    ] = TRACE_WIDTH_FRAC,
    baselines: Annotated[
        bool,
        typer.Option(
            "--baselines/--no-baselines",
            help="Also score the semantic prior and the uniform capability baselines.",
        ),
    ] = True,
    prior: Annotated[
        Path | None,
        typer.Option(
            "--prior",
            help="The constant-map baseline: a folder of recordings whose training "
            "runs (not held-out, not evaluated) give the mean safety-buffered "
            "trajectory mask, or an .npy (N, N) array (e.g. a previous "
            "OUT/constant_map.npy). Default: recordings/ when it has training "
            "runs.",
        ),
    ] = None,
    constant_map: Annotated[
        bool,
        typer.Option(
            "--constant-map/--no-constant-map",
            help="Score the constant-map baseline on recordings.",
        ),
    ] = True,
    real: Annotated[
        Path | None,
        typer.Option(
            "--real",
            help="A real robot's recording: score ground above obstacles (from its depth) "
            "within image rows on the held-out end of its route, beside the position prior "
            "and the catworld-only model.",
        ),
    ] = None,
    real_robot: opts.RealRobotOpt = "car",
    hold_out_route: opts.HoldOutRouteOpt = DEFAULT_HOLDOUT_FRACTION,
    hold_out_gap: opts.HoldOutGapOpt = DEFAULT_GAP_M,
    baseline_checkpoint: Annotated[
        Path | None,
        typer.Option(
            "--baseline-checkpoint",
            help="--real: the catworld-only checkpoint scored beside --checkpoint "
            "(default: the catworld-only model/cat-lite).",
        ),
    ] = None,
    dtype: opts.DtypeOpt = "fp32",
    progress: opts.ProgressOpt = True,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
    profiles_file: opts.ProfilesFileOpt = None,
    workers: opts.WorkersOpt = 1,
    ray_address: opts.RayAddressOpt = None,
    threads: opts.ThreadsOpt = None,
) -> None:
    """Score a checkpoint with the paper's metrics: Tables II and III, and more on catworld.

    On catworld also the capability table and the Embodiment AUROC on paired planned paths.

    An interrupted run resumes: run the same command again."""
    from catviz.eval.run import EvalRequest, run_eval

    run_eval(
        EvalRequest(
            recordings=recordings,
            checkpoint=checkpoint,
            out=out,
            profile=profile,
            robot=robot,
            navitrace=navitrace,
            navitrace_split=navitrace_split,
            positives=positives,
            every=every,
            trace_width=trace_width,
            baselines=baselines,
            prior=prior,
            constant_map=constant_map,
            real=real,
            real_robot=real_robot,
            hold_out_route=hold_out_route,
            hold_out_gap=hold_out_gap,
            baseline_checkpoint=baseline_checkpoint,
            dtype=dtype,
            progress=progress,
            config=opts.recording_config(
                config_file,
                rgb_topic,
                depth_topic,
                camera_info_topic,
                pose_topic,
                intrinsics,
            ),
            profiles_file=profiles_file,
            workers=workers,
            ray_address=ray_address,
            threads=threads,
        )
    )
