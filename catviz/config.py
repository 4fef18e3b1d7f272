"""Every tunable of replay in one place: dataclasses with defaults, loaded from TOML.

A config file has optional tables that mirror the dataclasses below, for example::

    [topics]
    rgb = "/front/color/image_raw"
    pose = "/odometry/filtered"

    [sync]
    depth_tolerance_s = 0.03

    [trajectory]
    horizon_s = 4.0

Command-line flags override the file; the file overrides these defaults. Unknown keys
are an error, so a typo does not silently fall back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from catviz.core.errors import CatvizError
from catviz.core.paths import require_regular_file
from catviz.core.values import MAX_METRES, MAX_SECONDS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass
class TopicsConfig:
    """Topic overrides; None means "discover automatically"."""

    rgb: str | None = None
    depth: str | None = None
    camera_info: str | None = None
    pose: str | None = None  # Odometry / PoseStamped / PoseWithCovarianceStamped topic, or "tf"


@dataclass
class FramesConfig:
    """TF frame names; None means "take it from the messages"."""

    world: str | None = None  # default: the pose source's parent frame (odom, map)
    base: str = "base_link"  # the robot body; PoseStamped sources have no child frame
    camera: str | None = None  # default: the colour image's / camera_info's frame_id


@dataclass
class SyncConfig:
    """Time association of streams (seconds)."""

    depth_tolerance_s: float = 0.05  # nearest depth within this of the colour stamp
    pose_max_gap_s: float = 0.5  # a longer gap between two pose samples is a miss
    # The largest image decoded, width x height as the message declares it (an 8K frame
    # is 33 MP): a JPEG header can claim 60000 x 60000 in a few bytes, and decoding it
    # would allocate ~10 GB. A larger image skips its frame (counted).
    max_image_pixels: int = 40_000_000


# The largest [sync] max_image_pixels may be raised to: 1 GP (a 3 GB RGB frame)
MAX_IMAGE_PIXELS = 1_000_000_000


@dataclass
class TrajectoryConfig:
    """Future-path projection; None takes the robot profile's value."""

    horizon_s: float | None = None
    horizon_m: float | None = None
    footprint_width_m: float | None = None
    safety_buffer_m: float | None = None
    ground_offset_m: float | None = None
    occlusion_tolerance_m: float = 0.3  # measured depth nearer by more than this → occluded
    occlusion_tolerance_rel: float = 0.05  # ... or by this fraction of the range, if larger
    near_m: float = 0.1  # points nearer than this in front of the camera are dropped
    past_s: float = 10.0  # length of the past trail in the 3D view


@dataclass
class VizConfig:
    """What replay logs and how."""

    # Fixed colour range of depth images [0, depth_max_m]; unset: chosen once from the
    # first frame's depth (catviz.viz.log.depth_display_max_m), 10 m in catworld, 50 m on
    # a street. Never per frame: colours mean the same distance all through a replay.
    depth_max_m: float | None = None
    jpeg_quality: int = 85  # for raw colour images; JPEG input is passed through as is
    points: bool = False  # log a coloured depth point cloud in the 3D view
    points_stride: int = 4  # subsample depth pixels by this factor per axis


@dataclass
class ReplayConfig:
    """The whole replay configuration."""

    topics: TopicsConfig = field(default_factory=TopicsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    sync: SyncConfig = field(default_factory=SyncConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    viz: VizConfig = field(default_factory=VizConfig)
    profile: str = "wheeled"  # robot profile for footprint, horizon and fallback mount
    intrinsics: str | None = None  # "fx,fy,cx,cy" when the bag has no CameraInfo


# section.key -> (low, high, low is exclusive) for the numbers; every float must also be
# finite. Seconds and metres are bounded above as well (catviz.core.values): a horizon of
# 1e300 s would overflow when it becomes nanoseconds.
RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "sync.depth_tolerance_s": (0.0, MAX_SECONDS, False),
    "sync.pose_max_gap_s": (0.0, MAX_SECONDS, True),
    "sync.max_image_pixels": (1, MAX_IMAGE_PIXELS, False),
    "trajectory.horizon_s": (0.0, MAX_SECONDS, True),
    "trajectory.horizon_m": (0.0, MAX_METRES, True),
    "trajectory.footprint_width_m": (0.0, MAX_METRES, True),
    "trajectory.safety_buffer_m": (0.0, MAX_METRES, False),
    "trajectory.ground_offset_m": (-MAX_METRES, MAX_METRES, False),
    "trajectory.occlusion_tolerance_m": (0.0, MAX_METRES, False),
    "trajectory.occlusion_tolerance_rel": (0.0, None, False),
    "trajectory.near_m": (0.0, MAX_METRES, False),
    "trajectory.past_s": (0.0, MAX_SECONDS, False),
    "viz.depth_max_m": (0.0, MAX_METRES, True),
    "viz.jpeg_quality": (1, 100, False),
    "viz.points_stride": (1, 10_000, False),
}
_TYPES = {"str": str, "int": int, "float": float, "bool": bool}


def config_problems(obj: Any, where: str = "") -> list[str]:
    """Every value of ``obj`` (a config dataclass) of the wrong type, not finite, or out
    of :data:`RANGES`, as ``section.key: what is wrong`` lines (empty when all is well)."""
    problems: list[str] = []
    for f in dataclasses.fields(obj):
        name = f"{where}.{f.name}" if where else f.name
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            problems.extend(config_problems(value, name))
            continue
        allowed = [t.strip() for t in str(f.type).split("|")]
        if value is None:
            if "None" not in allowed:
                problems.append(f"{name}: must be set")
            continue
        kinds = [_TYPES[t] for t in allowed if t in _TYPES]
        ok = any(
            isinstance(value, k) and not (k is not bool and isinstance(value, bool)) for k in kinds
        ) or (float in kinds and isinstance(value, int) and not isinstance(value, bool))
        if not ok:
            shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
            problems.append(f"{name}: {shown} is not {' or '.join(allowed)}")
            continue
        if isinstance(value, float) and not math.isfinite(value):
            problems.append(f"{name}: {value} is not finite")
            continue
        if name in RANGES and not isinstance(value, bool):
            low, high, exclusive = RANGES[name]
            if low is not None and (value <= low if exclusive else value < low):
                problems.append(f"{name}: {value} must be {'>' if exclusive else '>='} {low}")
            elif high is not None and value > high:
                problems.append(f"{name}: {value} must be <= {high}")
    return problems


def validate_config(config: ReplayConfig, where: str = "config") -> ReplayConfig:
    """``config``, or one CatvizError listing every problem (:func:`config_problems`)."""
    problems = config_problems(config)
    if problems:
        raise CatvizError(f"{where}: {len(problems)} invalid value(s): {'; '.join(problems)}")
    return config


def _apply(obj: Any, table: dict[str, Any], where: str) -> None:
    names = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in table.items():
        if key not in names:
            raise CatvizError(f"{where}: unknown key {key!r} (known: {', '.join(names)})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise CatvizError(f"{where}: [{key}] must be a table")
            _apply(current, value, f"{where} [{key}]")
        else:
            setattr(obj, key, value)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file is a one-line CatvizError."""
    path = Path(path)
    require_regular_file(path, what)
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise CatvizError(
            f"{path}: not UTF-8 text (byte {exc.start}); TOML files are UTF-8"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise CatvizError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:  # tables or arrays nested thousands deep
        raise CatvizError(f"{path}: nested too deep to be a catviz {what}") from None


def load_config(path: Path | None) -> ReplayConfig:
    """Defaults, overridden by the TOML file at ``path`` when given."""
    config = ReplayConfig()
    if path is not None:
        _apply(config, read_toml(path, "config file"), str(path))
        validate_config(config, str(path))
    return config
