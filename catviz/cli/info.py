"""``catviz info``: the options; the work is :func:`catviz.replay.info.show_info`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli.options import ConfigOpt, DepthOpt, InfoOpt, PoseOpt, RgbOpt, recording_config


def info(
    recording: Annotated[Path, typer.Argument(help="A .bag, .mcap, .db3 or ROS 2 bag folder.")],
    config_file: ConfigOpt = None,
    rgb_topic: RgbOpt = None,
    depth_topic: DepthOpt = None,
    camera_info_topic: InfoOpt = None,
    pose_topic: PoseOpt = None,
) -> None:
    """Topics, types, counts, rates and duration, and which streams catviz will use."""
    from catviz.replay.info import InfoRequest, show_info

    config = recording_config(config_file, rgb_topic, depth_topic, camera_info_topic, pose_topic)
    show_info(InfoRequest(recording=recording, config=config))
