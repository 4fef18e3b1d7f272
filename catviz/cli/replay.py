"""``catviz replay``: the options; the work is :func:`catviz.replay.session.replay_session`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli.options import (
    CheckpointOpt,
    ConfigOpt,
    DepthOpt,
    DtypeOpt,
    EndOpt,
    InfoOpt,
    IntrinsicsOpt,
    ModelProfilesOpt,
    PoseOpt,
    ProfilesFileOpt,
    RgbOpt,
    StartOpt,
    ThreadsOpt,
    recording_config,
)
from catviz.eval.defaults import MIN_AUROC


def replay(
    recording: Annotated[
        Path | None,
        typer.Argument(help="Recording to replay; none: the bundled catworld demo."),
    ] = None,
    save: Annotated[Path | None, typer.Option(help="Write an .rrd file.")] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="Open a native viewer.")] = False,
    connect: Annotated[
        str | None,
        typer.Option(help="Stream to a running viewer: rerun+http://127.0.0.1:9876/proxy."),
    ] = None,
    serve: Annotated[
        bool, typer.Option("--serve", help="Serve a web viewer on 127.0.0.1:9090.")
    ] = False,
    start: StartOpt = None,
    end: EndOpt = None,
    every: Annotated[
        int,
        typer.Option(help="Keep every N-th colour image (frames keep the recording's numbers)."),
    ] = 1,
    profile: Annotated[
        str | None, typer.Option(help="Robot profile for footprint/horizon (model/profiles.toml).")
    ] = None,
    config_file: ConfigOpt = None,
    rgb_topic: RgbOpt = None,
    depth_topic: DepthOpt = None,
    camera_info_topic: InfoOpt = None,
    pose_topic: PoseOpt = None,
    intrinsics: IntrinsicsOpt = None,
    depth_tolerance: Annotated[
        float | None, typer.Option(help="Max colour-depth stamp difference, seconds [0.05].")
    ] = None,
    horizon_s: Annotated[float | None, typer.Option(help="Future horizon, seconds.")] = None,
    horizon_m: Annotated[float | None, typer.Option(help="Future horizon, metres of path.")] = None,
    world_frame: Annotated[str | None, typer.Option(help="World frame [pose parent].")] = None,
    base_frame: Annotated[str | None, typer.Option(help="Robot base frame [base_link].")] = None,
    camera_frame: Annotated[str | None, typer.Option(help="Camera optical frame.")] = None,
    points: Annotated[
        bool | None, typer.Option("--points/--no-points", help="Log an RGB point cloud.")
    ] = None,
    checkpoint: CheckpointOpt = None,
    no_model: Annotated[
        bool,
        typer.Option("--no-model", help="Replay the recorded streams only, without the model."),
    ] = False,
    profiles: ModelProfilesOpt = None,
    encoder: Annotated[
        str | None, typer.Option(help="Override the checkpoint's encoder (hub id or folder).")
    ] = None,
    segmenter: Annotated[
        str | None, typer.Option(help="Override the checkpoint's segmenter (hub id or folder).")
    ] = None,
    dtype: DtypeOpt = "fp32",
    labels: Annotated[
        Path | None, typer.Option(help="Labels folder from `catviz label`: show its stages.")
    ] = None,
    metrics: Annotated[
        bool,
        typer.Option(
            "--metrics",
            help="Per-frame AUROC / AUPRC / Ext.Act.@90R of each profile's map "
            "against its buffered future path, as time series.",
        ),
    ] = False,
    metrics_min_auroc: Annotated[
        float,
        typer.Option(
            "--metrics-min-auroc",
            help="--metrics: warn in the log on frames whose AUROC is below this.",
        ),
    ] = MIN_AUROC,
    profiles_file: ProfilesFileOpt = None,
    plan: Annotated[
        bool,
        typer.Option(
            "--plan",
            help="Plan on each profile's map with the paper's greedy pure pursuit "
            "(profiles.toml [planner]): arc and target over each profile's view "
            "and in 3D, health/plan/* series, a warning when an arc crosses "
            "masked ground.",
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    threads: ThreadsOpt = None,
) -> None:
    """Stream RGB, depth, camera, poses and the projected trajectory into Rerun, with the
    model's semantic map and each profile's modulated and traversability maps side by side.

    The model is the shipped model/cat-lite unless --checkpoint names another; --no-model
    replays the recorded streams only. On the `frame` timeline a frame keeps its number
    in the recording (its colour image's position), with --every too.
    """
    from catviz.replay.session import ReplayRequest, replay_session

    config = recording_config(
        config_file,
        rgb_topic,
        depth_topic,
        camera_info_topic,
        pose_topic,
        intrinsics,
        profile=profile,
        depth_tolerance=depth_tolerance,
        horizon_s=horizon_s,
        horizon_m=horizon_m,
        world_frame=world_frame,
        base_frame=base_frame,
        camera_frame=camera_frame,
        points=points,
    )
    replay_session(
        ReplayRequest(
            recording=recording,
            config=config,
            save=save,
            spawn=spawn,
            connect=connect,
            serve=serve,
            start=start,
            end=end,
            every=every,
            checkpoint=checkpoint,
            no_model=no_model,
            profiles=profiles,
            encoder=encoder,
            segmenter=segmenter,
            dtype=dtype,
            labels=labels,
            metrics=metrics,
            metrics_min_auroc=metrics_min_auroc,
            profiles_file=profiles_file,
            plan=plan,
            quiet=quiet,
            threads=threads,
        )
    )
