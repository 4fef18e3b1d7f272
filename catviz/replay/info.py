"""``catviz info``: a recording's topics and the streams catviz will use, as a table."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.table import Table

from catviz.config import ReplayConfig


@dataclass(frozen=True, kw_only=True)
class InfoRequest:
    """A recording (.bag, .mcap, .db3 or ROS 2 bag folder) and how to read it (``config``:
    ``--config`` and the topic flags)."""

    recording: Path
    config: ReplayConfig = field(default_factory=ReplayConfig)


def show_info(req: InfoRequest, console: Console | None = None) -> None:
    """Print the recording's topics (type, count, rate in Hz, the role catviz gives each),
    its duration in seconds, and why each stream was chosen."""
    from catviz.io.bag import open_bag, summarize_topics
    from catviz.io.discovery import discover_streams

    console = console or Console()
    with open_bag(req.recording) as reader:
        topics = summarize_topics(reader, req.recording)
        choice = discover_streams(reader, req.recording, req.config)
        duration = reader.duration / 1e9
    table = Table(title=f"{req.recording}  ({duration:.1f} s)")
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
