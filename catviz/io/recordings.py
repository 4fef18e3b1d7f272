"""Which recordings a folder holds, and which robot recorded each.

Used by everything that walks many recordings (train, eval, export), so it sits below
them all: it knows the bag layouts, catworld's held-out split and its metadata.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from catviz.catalog import TEST_SPLIT, split_of_run_name
from catviz.core.errors import CatvizError
from catviz.io.sync import FrameSource
from catviz.profiles import RobotProfile

# Files that are a recording on their own (what `catviz info` opens): a ROS 1 bag, or a
# ROS 2 storage file without its metadata.yaml
RECORDING_SUFFIXES = (".bag", ".mcap", ".db3")


def find_recordings(root: str | Path, *, allow_test: bool = False) -> list[Path]:
    """Recordings under ``root``: ROS 2 bag folders (metadata.yaml) and ROS 1 ``.bag`` files.

    ``root`` itself may be one recording. Held-out runs (``catviz.catalog.TEST_SPLIT`` and
    catworld v2 test-split runs, such as the bundled demo pair) are left out unless
    ``allow_test`` (evaluation only): training on them would leak the test split.
    """
    root = Path(root)
    if not root.exists():
        raise CatvizError(f"recordings not found: {root} (pass --recordings FOLDER)")

    def is_recording(p: Path) -> bool:
        return (p.is_dir() and (p / "metadata.yaml").is_file()) or (
            p.is_file() and p.suffix in RECORDING_SUFFIXES
        )

    if is_recording(root):
        found = [root]
    elif root.is_dir():
        found = sorted(p for p in root.iterdir() if is_recording(p))
    else:
        raise CatvizError(
            f"{root}: not a recording (a ROS 2 bag folder, or a {', '.join(RECORDING_SUFFIXES)}"
            " file) nor a folder of them"
        )
    if not found:
        raise CatvizError(
            f"{root}: no recordings (ROS 2 bag folders or {', '.join(RECORDING_SUFFIXES)} "
            "files) inside"
        )
    if not allow_test:
        found = [
            p
            for p in found
            if p.stem not in TEST_SPLIT
            and p.name not in TEST_SPLIT
            and split_of_run_name(p.name) != "test"
        ]
        if not found:
            raise CatvizError(
                f"{root}: only held-out test recordings ({', '.join(TEST_SPLIT)}"
                " or catworld v2 test-split runs); they are never trained on"
            )
    return found


def robot_of(source: FrameSource, path: Path, profiles: Mapping[str, RobotProfile]) -> str:
    """The recording's robot profile: catworld metadata, else the ``_<robot>`` name suffix."""
    meta = source.index.metadata or {}
    robot = meta.get("robot")
    if robot is None:
        tail = path.stem.rsplit("_", 1)[-1]
        robot = tail if tail in profiles else None
    if robot not in profiles:
        raise CatvizError(
            f"{path}: cannot tell which robot recorded it (no catworld metadata,"
            f" name not ending in _<profile>); known: {', '.join(profiles)}"
        )
    return str(robot)
