"""Every option more than one command takes with the same meaning, named, typed and
documented once, as ``Annotated`` aliases a command's signature uses
(``config_file: ConfigOpt = None``). Flags whose meaning is the command's own (``--out``,
``--every``, ``--seed``, ``--profile``, ...) are declared with their command.

The recording options: ``replay``, ``info``, ``label``, ``eval``, ``export`` and ``train``
take them the same way: flags win over ``--config FILE``, which wins over the defaults of
:class:`catviz.config.ReplayConfig`. :func:`recording_config` builds the result, which a
command hands to the library in its request.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.config import ReplayConfig, load_config
from catviz.core.threads import FRAMES_PER_THREAD, MAX_PARALLEL_FRAMES

ConfigOpt = Annotated[
    Path | None, typer.Option("--config", "-c", help="TOML config file (see catviz/config.py).")
]
RgbOpt = Annotated[str | None, typer.Option("--rgb-topic", help="Colour image topic.")]
DepthOpt = Annotated[str | None, typer.Option("--depth-topic", help="Depth image topic.")]
InfoOpt = Annotated[str | None, typer.Option("--camera-info-topic", help="CameraInfo topic.")]
PoseOpt = Annotated[
    str | None, typer.Option("--pose-topic", help="Odometry/PoseStamped topic, or 'tf'.")
]
ProfilesFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--profiles-file",
        help="Robot profiles TOML (default model/profiles.toml): "
        "footprints, horizons and, with a model, vectors that "
        "replace the checkpoint's for the profiles it names "
        "(e.g. from `catviz profiles derive`).",
    ),
]
CheckpointOpt = Annotated[
    Path | None,
    typer.Option(
        "--checkpoint",
        help="CAT checkpoint folder [default: model/cat-lite-street where it is installed "
        "(a checkout), else model/cat-lite (a wheel)].",
    ),
]
ModelProfilesOpt = Annotated[
    str | None,
    typer.Option(
        "--profiles",
        help="Profiles the model scores, e.g. wheeled,legged [every one the checkpoint has; "
        "replay's demo: wheeled,legged].",
    ),
]
InitOpt = Annotated[
    Path,
    typer.Option(
        "--init",
        help="Checkpoint giving the frozen encoder + segmenter and the decoder "
        "dims (the decoder itself starts from a seeded random init).",
    ),
]
LabelsRootOpt = Annotated[
    Path | None,
    typer.Option(
        "--labels",
        help="Labels root with one `catviz label` folder per recording "
        "(`labels/<recording>/`). A frame without a label gets the dense mask of "
        "--dense-fallback (train) or the route grown over the segmenter's terrain "
        "segments (ablate).",
    ),
]
DtypeOpt = Annotated[str, typer.Option("--dtype", help="Model precision: fp32 or bf16.")]
ProgressOpt = Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")]
RobotOpt = Annotated[
    str | None,
    typer.Option(
        "--robot",
        help="The profile of the robot that recorded the recordings (its footprint makes "
        "the trajectory mask; its camera mount stands in when TF has none). Default: "
        "catworld's metadata or the name's `_<profile>` suffix.",
    ),
]
RealRobotOpt = Annotated[
    str, typer.Option("--real-robot", help="The profile that drove the --real recordings.")
]
HoldOutRouteOpt = Annotated[
    float,
    typer.Option(
        "--hold-out-route",
        help="Share of each --real route, at its end, never trained on (what `catviz eval "
        "--real` scores); 0 trains on all of it.",
    ),
]
HoldOutGapOpt = Annotated[
    float,
    typer.Option(
        "--hold-out-gap",
        help="Metres of --real route before the held-out part also left out (what the "
        "camera saw of it ahead).",
    ),
]
StartOpt = Annotated[
    float | None, typer.Option("--start", help="Start, seconds from the bag's first message.")
]
EndOpt = Annotated[
    float | None, typer.Option("--end", help="End, seconds from the bag's first message.")
]
WorkersOpt = Annotated[
    int,
    typer.Option(
        "--workers",
        min=1,
        max=512,
        help="Recordings processed at once: 1 runs here without Ray; more runs one Ray task "
        "per recording on a local Ray (pip install 'catviz[ray]').",
    ),
]


def _ray_address(value: str | None) -> str | None:
    """``--ray-address`` checked for its form when the flags are read (one line)."""
    if value is not None:
        from catviz.jobs.fanout import check_ray_address

        check_ray_address(value)
    return value


RayAddressOpt = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        callback=_ray_address,
        help="A running Ray cluster to run the recordings' tasks on: HEAD:6379 (its GCS "
        "address) or auto (the one `ray start` began on this machine); catviz must run on a "
        "machine of the cluster, every worker needs the same catviz install and the "
        "recordings at the same paths. Ray Client (ray://) addresses are not supported.",
    ),
]
ThreadsOpt = Annotated[
    int | None,
    typer.Option(
        "--threads",
        min=1,
        max=256,
        help="CPU threads to compute on [default: the cores this process may use]; replay "
        f"and export run up to {MAX_PARALLEL_FRAMES} frames at once and share the threads "
        f"out among them (by default {FRAMES_PER_THREAD} frames a thread: a busy machine "
        "then takes less of their share).",
    ),
]
IntrinsicsOpt = Annotated[
    str | None,
    typer.Option("--intrinsics", help="fx,fy,cx,cy in pixels; replaces the bag's CameraInfo."),
]


def apply_overrides(config: ReplayConfig, **flags: object) -> ReplayConfig:
    """Command-line flags win over the config file; None means "not given"."""
    t = config.topics
    for name in ("rgb", "depth", "camera_info", "pose"):
        value = flags.get(f"{name}_topic")
        if value is not None:
            setattr(t, name, value)
    for key, target, attr in (
        ("profile", config, "profile"),
        ("intrinsics", config, "intrinsics"),
        ("depth_tolerance", config.sync, "depth_tolerance_s"),
        ("horizon_s", config.trajectory, "horizon_s"),
        ("horizon_m", config.trajectory, "horizon_m"),
        ("world_frame", config.frames, "world"),
        ("base_frame", config.frames, "base"),
        ("camera_frame", config.frames, "camera"),
        ("points", config.viz, "points"),
    ):
        value = flags.get(key)
        if value is not None:
            setattr(target, attr, value)
    return config


def recording_config(
    config_file: Path | None,
    rgb_topic: str | None = None,
    depth_topic: str | None = None,
    camera_info_topic: str | None = None,
    pose_topic: str | None = None,
    intrinsics: str | None = None,
    **flags: object,
) -> ReplayConfig:
    """``--config FILE`` (or the defaults) with the shared options (in the order a
    command declares them) and any other ``flags`` of :func:`apply_overrides` on top."""
    return apply_overrides(
        load_config(config_file),
        rgb_topic=rgb_topic,
        depth_topic=depth_topic,
        camera_info_topic=camera_info_topic,
        pose_topic=pose_topic,
        intrinsics=intrinsics,
        **flags,
    )
