"""``catviz export``: the options; the work is :func:`catviz.export.npz.run_export`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts


def export(
    run: Annotated[
        Path,
        typer.Argument(
            help="A recording (ROS 1 .bag, ROS 2 bag folder) or a folder of recordings."
        ),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Folder for one `<recording>.npz` each (T/, positive/, gt/, stamp_ns, "
            "meta; see docs/evaluation.md).",
        ),
    ],
    checkpoint: opts.CheckpointOpt = None,
    profiles: opts.ModelProfilesOpt = None,
    robot: opts.RobotOpt = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Export every N-th frame.")] = 1,
    max_frames: Annotated[
        int | None,
        typer.Option("--max-frames", min=1, help="At most this many frames per recording."),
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
    """Each recording's T_r, positive and ground-truth masks as one .npz for notebooks."""
    from catviz.export.npz import ExportRequest, run_export

    run_export(
        ExportRequest(
            run=run,
            out=out,
            checkpoint=checkpoint,
            profiles=profiles,
            robot=robot,
            every=every,
            max_frames=max_frames,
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
