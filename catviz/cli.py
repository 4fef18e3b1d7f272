"""The ``catviz`` command line: thin wrappers over library functions.

A :class:`~catviz.core.errors.CatvizError` anywhere below ends the command with its message on
one line and exit code 2; nothing else is caught, so bugs keep their traceback.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from catviz import __version__
from catviz.config import load_config
from catviz.core.errors import EXIT_USER_ERROR, CatvizError, ExitNowError
from catviz.core.threads import apply_threads
from catviz.eval.defaults import MIN_AUROC
from catviz.options import (
    ConfigOpt,
    DepthOpt,
    InfoOpt,
    IntrinsicsOpt,
    PoseOpt,
    RgbOpt,
    ThreadsOpt,
)
from catviz.options import apply_overrides as _apply_overrides

app = typer.Typer(
    name="catviz",
    help="Replay robot recordings through the CAT traversability pipeline into Rerun.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Help paragraphs are Markdown: docstring lines wrapped at 92 columns are joined.
    rich_markup_mode="markdown",
)
console = Console()
err_console = Console(stderr=True)


def _print_version(value: bool) -> None:
    if value:
        console.print(f"catviz {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _start(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version, exit."
        ),
    ] = False,
) -> None:
    """Every command starts with catviz's thread policy (catviz.core.threads); the commands
    that compute take --threads to change its count. ``catviz --version`` is the one
    option before a command."""
    apply_threads()


@app.command()
def info(
    recording: Annotated[Path, typer.Argument(help="A .bag, .mcap, .db3 or ROS 2 bag folder.")],
    config_file: ConfigOpt = None,
    rgb_topic: RgbOpt = None,
    depth_topic: DepthOpt = None,
    camera_info_topic: InfoOpt = None,
    pose_topic: PoseOpt = None,
) -> None:
    """Topics, types, counts, rates and duration, and which streams catviz will use."""
    from catviz.io.bag import open_bag, summarize_topics
    from catviz.io.discovery import discover_streams

    config = _apply_overrides(
        load_config(config_file),
        rgb_topic=rgb_topic,
        depth_topic=depth_topic,
        camera_info_topic=camera_info_topic,
        pose_topic=pose_topic,
    )
    with open_bag(recording) as reader:
        topics = summarize_topics(reader, recording)
        choice = discover_streams(reader, recording, config)
        duration = reader.duration / 1e9
    table = Table(title=f"{recording}  ({duration:.1f} s)")
    for col in ("topic", "type", "count", "rate (Hz)", "used as"):
        table.add_column(
            col, justify="right" if col in ("count", "rate (Hz)") else "left", overflow="fold"
        )
    roles = {
        choice.rgb: "colour",
        choice.depth: "depth",
        choice.camera_info: "camera_info",
        choice.pose: "pose",
        choice.metadata: "metadata",
    }
    roles.update({t: "tf" for t in choice.tf})
    roles.update({t: "tf_static" for t in choice.tf_static})
    roles.update({t: "ground truth" for t in choice.ground_truth})
    for t in topics:
        rate = t.rate_hz
        table.add_row(
            t.name,
            t.msgtype,
            str(t.count),
            "-" if rate is None else f"{rate:.1f}",
            roles.get(t.name, ""),
        )
    console.print(table)
    for role, why in choice.reasons.items():
        console.print(f"[bold]{role}[/]: {why}", highlight=False)


@app.command()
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
    start: Annotated[float | None, typer.Option(help="Start, seconds from the bag start.")] = None,
    end: Annotated[float | None, typer.Option(help="End, seconds from the bag start.")] = None,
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
    checkpoint: Annotated[
        Path | None,
        typer.Option(
            help="CAT checkpoint folder to run on every frame [the shipped model/cat-lite]."
        ),
    ] = None,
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
    dtype: Annotated[str, typer.Option(help="Model precision: fp32 or bf16.")] = "fp32",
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
    profiles_file: Annotated[
        Path | None,
        typer.Option(
            "--profiles-file",
            help="Profiles TOML whose vectors replace the checkpoint's for "
            "the profiles it names (e.g. from `catviz profiles "
            "derive`).",
        ),
    ] = None,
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
            from catviz.catalog import DEMO_PROFILES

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


@app.command()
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
    from catviz.catalog import DEFAULT_DEMO_RECORDING

    if not DEFAULT_DEMO_RECORDING.is_dir():
        raise CatvizError(
            f"no recording given and the demo {DEFAULT_DEMO_RECORDING} is missing; pass a bag, "
            "reinstall catviz (its wheel ships the demo), or render a catworld run with: "
            "catviz synth --scene street-kerb --robot legged --seed 3000 --out DIR"
        )
    return DEFAULT_DEMO_RECORDING


def _register_subcommands() -> None:
    """Commands that live next to their library code."""
    from catviz.drive.commands import drive_command
    from catviz.eval.ablate_command import ablate_command
    from catviz.eval.commands import eval_command
    from catviz.export.npz import export_command
    from catviz.labels.commands import (
        label_command,
        review_export_command,
        review_import_command,
    )
    from catviz.synth.commands import synth_command
    from catviz.train.entry import train_command
    from catviz.vlm.commands import derive_command, show_command

    app.command("synth")(synth_command)
    app.command("train")(train_command)
    app.command("eval")(eval_command)
    app.command("ablate")(ablate_command)
    app.command("export")(export_command)
    app.command("label")(label_command)
    app.command("drive")(drive_command)
    review = typer.Typer(
        help="Send flagged label frames to a human and merge the edits back.", no_args_is_help=True
    )
    review.command("export")(review_export_command)
    review.command("import")(review_import_command)
    app.add_typer(review, name="review")
    profiles = typer.Typer(
        help="Robot profiles: show their vectors; derive one with a VLM.", no_args_is_help=True
    )
    profiles.command("show")(show_command)
    profiles.command("derive")(derive_command)
    app.add_typer(profiles, name="profiles")


_register_subcommands()


# errno values of a write that cannot succeed where it is: a user error, not a crash
WRITE_FAULTS = frozenset(
    {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}
)


EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for Ctrl-C
INTERRUPTED = (
    "interrupted (Ctrl-C): files already written are whole, the one being written was "
    "removed; the same command again resumes where a command can"
)


def _check_float_flags(typer_app: typer.Typer) -> None:
    """Every command of ``typer_app`` (and its groups) refuses NaN and infinite float
    flags with one line (:func:`catviz.core.values.finite_flags`)."""
    from catviz.core.values import finite_flags

    for info in typer_app.registered_commands:
        if info.callback is not None:
            info.callback = finite_flags(info.callback)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _check_float_flags(group.typer_instance)


def main() -> None:
    """Console entry point: user errors are one line and exit code 2; Ctrl-C is one line
    and exit code 130."""
    # SIGTERM unwinds like Ctrl-C, so that viewers and servers catviz started are stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    # Rerun's own log lines would repeat what catviz reports as its one error line (a
    # sink that stopped, a viewer gone); RUST_LOG=warn brings them back.
    os.environ.setdefault("RUST_LOG", "off")
    _check_float_flags(app)
    try:
        # Without standalone mode typer turns Ctrl-C into a returned 130, and a command's
        # own typer.Exit(code) into a returned code: both are exit codes, not results.
        code = app(standalone_mode=False)
    except ExitNowError as exc:
        # A library thread may be stuck (Rerun waiting for its dead sink, Ray joining a
        # cluster that never answers) and would hold the interpreter at exit: end now.
        err_console.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(EXIT_USER_ERROR)
    except CatvizError as exc:
        err_console.print(f"[red]error:[/] {escape(str(exc))}", highlight=False, soft_wrap=True)
        sys.exit(EXIT_USER_ERROR)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        err_console.print(INTERRUPTED, highlight=False, soft_wrap=True)
        sys.exit(EXIT_INTERRUPTED)
    except OSError as exc:
        if exc.errno not in WRITE_FAULTS:
            raise
        # Files are written through temporary files + rename, so the earlier state is
        # still in place; say which file could not be written and why.
        where = f"{escape(str(exc.filename))}: " if exc.filename else ""
        err_console.print(
            f"[red]error:[/] {where}cannot write ({exc.strerror}); free some "
            "space or choose another output folder",
            highlight=False,
            soft_wrap=True,
        )
        sys.exit(EXIT_USER_ERROR)
    except Exception as exc:
        import click

        # typer >= 0.29 raises its own vendored click's exceptions (typer.TyperException)
        usage = (click.exceptions.ClickException, getattr(typer, "TyperException", ()))
        if isinstance(exc, usage) and hasattr(exc, "show"):
            exc.show()
            sys.exit(EXIT_USER_ERROR)
        raise
    if code == EXIT_INTERRUPTED:
        err_console.print(INTERRUPTED, highlight=False, soft_wrap=True)
    if isinstance(code, int) and not isinstance(code, bool) and code != 0:
        sys.exit(code)


if __name__ == "__main__":
    main()
