"""``catviz info``: a recording's topics and the streams catviz will use."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from catviz.cli.options import ConfigOpt, DepthOpt, InfoOpt, PoseOpt, RgbOpt
from catviz.cli.options import apply_overrides as _apply_overrides
from catviz.config import load_config

console = Console()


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
