"""``catviz replay``: a recording, through the model, into Rerun."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from catviz.cli.options import (
    CheckpointOpt,
    ConfigOpt,
    DepthOpt,
    DtypeOpt,
    EndOpt,
    InfoOpt,
    IntrinsicsOpt,
    PoseOpt,
    ProfilesFileOpt,
    RgbOpt,
    StartOpt,
    ThreadsOpt,
)
from catviz.cli.options import apply_overrides as _apply_overrides
from catviz.config import load_config
from catviz.errors import CatvizError
from catviz.eval.defaults import MIN_AUROC
from catviz.threads import apply_threads

console = Console()
err_console = Console(stderr=True)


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
    profiles: Annotated[
        str | None,
        typer.Option(
            help="Profiles the model scores, e.g. wheeled,legged [every one it has; "
            "the demo: wheeled,legged]."
        ),
    ] = None,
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
    from catviz.replay import (
        MetricsView,
        ModelOptions,
        PlanView,
        Sink,
        default_sink,
        keep_serving,
        replay_checkpoint,
        run_replay,
    )

    apply_threads(threads)
    demo = recording is None
    if recording is None:
        recording = _default_recording()
    if dtype not in ("fp32", "bf16"):
        raise CatvizError(f"--dtype {dtype!r}: fp32 or bf16")
    chosen = [
        k
        for k, v in (
            ("--save", save),
            ("--spawn", spawn),
            ("--connect", connect),
            ("--serve", serve),
        )
        if v
    ]
    if len(chosen) > 1:
        raise CatvizError(f"choose one sink, not {' and '.join(chosen)}")
    if save is not None:
        sink = Sink("save", str(save))
    elif spawn:
        sink = Sink("spawn")
    elif connect:
        sink = Sink("connect", connect)
    elif serve:
        sink = Sink("serve")
    else:
        sink = default_sink(recording)
    config = _apply_overrides(
        load_config(config_file),
        rgb_topic=rgb_topic,
        depth_topic=depth_topic,
        camera_info_topic=camera_info_topic,
        pose_topic=pose_topic,
        profile=profile,
        intrinsics=intrinsics,
        depth_tolerance=depth_tolerance,
        horizon_s=horizon_s,
        horizon_m=horizon_m,
        world_frame=world_frame,
        base_frame=base_frame,
        camera_frame=camera_frame,
        points=points,
    )
    model_flags = {
        "--checkpoint": checkpoint,
        "--profiles": profiles,
        "--encoder": encoder,
        "--segmenter": segmenter,
        "--profiles-file": profiles_file,
        "--metrics": metrics,
        "--plan": plan,
    }
    checkpoint, note = replay_checkpoint(
        checkpoint, no_model, [k for k, v in model_flags.items() if v]
    )
    if note:
        err_console.print(f"note: {note}", highlight=False)
    model = None
    if checkpoint is not None:
        names = None if profiles is None else [p.strip() for p in profiles.split(",") if p.strip()]
        if demo and names is None:
            from catviz.synth import DEMO_PROFILES

            names = list(DEMO_PROFILES)
        model = ModelOptions(checkpoint, names, encoder, segmenter, dtype, profiles_file)
    result = run_replay(
        recording,
        config,
        sink,
        start_s=start,
        end_s=end,
        every=every,
        show_progress=not quiet,
        model=model,
        labels_dir=labels,
        metrics=MetricsView(metrics_min_auroc) if metrics else None,
        plans=PlanView() if plan else None,
    )
    print_summary(
        result.stats,
        [
            *(result.metrics.summary() if result.metrics else []),
            *(result.plans.summary() if result.plans else []),
        ],
    )
    if sink.kind == "save":
        target = sink.target
        console.print(
            f"saved {target}; open it with: rerun {target}   (or, in a browser: "
            f"rerun --bind 127.0.0.1 --serve-web {target})",
            highlight=False,
        )
    if result.server is not None:
        keep_serving(result.server)


def print_summary(stats, extra: list[tuple[str, str]] | None = None) -> None:
    """The end-of-run table: frames read, synced, skipped per reason, warnings per kind,
    then any ``extra`` (label, value) rows (--metrics)."""
    table = Table(title="replay summary", show_header=False)
    table.add_column("what")
    table.add_column("count", justify="right")
    table.add_row("frames read", str(stats.frames_read))
    if stats.frames_selected != stats.frames_read:
        table.add_row("frames selected (--every)", str(stats.frames_selected))
    table.add_row("frames shown", str(stats.frames_shown))
    table.add_row("frames synced (depth + pose)", str(stats.frames_synced))
    for reason, n in sorted(stats.skipped.items()):
        table.add_row(f"skipped: {reason}", str(n))
    for kind, n in sorted(stats.warnings.items()):
        table.add_row(f"warning: {kind}", str(n))
    for label, value in extra or []:
        table.add_row(label, value)
    console.print(table)
    for note in stats.notes:
        console.print(f"note: {note}", highlight=False)


def _default_recording() -> Path:
    """The bundled demo recording (a checkout's recordings/, a wheel's package data),
    with a one-line error saying where it should be and how to get it."""
    from catviz.synth import DEFAULT_DEMO_RECORDING

    if not DEFAULT_DEMO_RECORDING.is_dir():
        raise CatvizError(
            f"no recording given and the demo {DEFAULT_DEMO_RECORDING} is missing; pass a bag, "
            "reinstall catviz (its wheel ships the demo), or render a catworld run with: "
            "catviz synth --scene street-kerb --robot legged --seed 3000 --out DIR"
        )
    return DEFAULT_DEMO_RECORDING
