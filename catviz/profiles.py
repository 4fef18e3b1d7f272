"""Robot profiles (embodiments): footprint, horizon, camera mount, capabilities.

Profiles live in ``model/profiles.toml``; this module reads them into
:class:`RobotProfile` objects. The traversability vector is re-ordered to the class order
of :mod:`catviz.terrain`, so a TOML file that lists classes in another order, or misses
one, is caught here rather than silently misaligned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from catviz.assets import MODEL_DIR
from catviz.config import read_toml
from catviz.errors import CatvizError
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T, rpy_to_matrix
from catviz.terrain import TERRAIN_NAMES

DEFAULT_PROFILES_PATH = MODEL_DIR / "profiles.toml"
PROFILE_NAMES = ("wheeled", "legged", "differential", "atv")


@dataclass(frozen=True)
class PlannerLimits:
    """What the greedy pure-pursuit planner (:mod:`catviz.planner`) may ask of a profile.

    ``threshold``: a pixel is traversable when its map value (T + 1) / 2 is at least this
    (0.5 is T = 0: nearer the prototype than orthogonal to it). ``lookahead_m``: the
    pursuit's lookahead distance; ``speed_mps``: forward speed along the arc;
    ``min_turn_radius_m``: the tightest arc the robot can drive (caps the curvature).
    """

    threshold: float = 0.5
    lookahead_m: float = 2.0
    speed_mps: float = 1.0
    min_turn_radius_m: float = 0.5


PLANNER_KEYS = tuple(PlannerLimits.__dataclass_fields__)


@dataclass(frozen=True)
class RobotProfile:
    """One embodiment. Lengths in metres, time in seconds, angles in degrees."""

    name: str
    description: str
    footprint_width_m: float
    ground_offset_m: float
    horizon_s: float
    horizon_m: float
    safety_buffer_m: float
    max_step_m: float
    max_slope_deg: float
    camera_xyz: tuple[float, float, float]
    camera_rpy_deg: tuple[float, float, float]
    traversability: np.ndarray = field(repr=False)  # (C,) in the order of TERRAIN_NAMES
    planner: PlannerLimits = PlannerLimits()

    @property
    def T_base_cam(self) -> np.ndarray:
        """Pose of the camera *optical* frame in base_link (4x4), from the mount."""
        roll, pitch, yaw = np.radians(self.camera_rpy_deg)
        R_base_body = rpy_to_matrix(roll, pitch, yaw)
        return make_T(R_base_body @ R_BODY_OPTICAL, np.asarray(self.camera_xyz, dtype=float))


def _parse_profile(name: str, table: dict, source: Path) -> RobotProfile:
    where = f"{source} [profiles.{name}]"
    try:
        vec_table = table["traversability"]
        missing = [c for c in TERRAIN_NAMES if c not in vec_table]
        unknown = [c for c in vec_table if c not in TERRAIN_NAMES]
        if missing or unknown:
            raise CatvizError(
                f"{where}: traversability must list exactly the classes {list(TERRAIN_NAMES)}"
                f" (missing {missing}, unknown {unknown})"
            )
        vector = np.array([float(vec_table[c]) for c in TERRAIN_NAMES], dtype=np.float32)
        if np.any(vector < 0) or np.any(vector > 1):
            raise CatvizError(f"{where}: traversability values must lie in [0, 1]")
        mount = table["camera_mount"]
        return RobotProfile(
            name=name,
            description=str(table.get("description", "")).strip(),
            footprint_width_m=float(table["footprint_width_m"]),
            ground_offset_m=float(table.get("ground_offset_m", 0.0)),
            horizon_s=float(table["horizon_s"]),
            horizon_m=float(table["horizon_m"]),
            safety_buffer_m=float(table["safety_buffer_m"]),
            max_step_m=float(table["max_step_m"]),
            max_slope_deg=float(table["max_slope_deg"]),
            # three values each in profiles.toml (their length is not checked here)
            camera_xyz=cast(tuple[float, float, float], tuple(float(v) for v in mount["xyz"])),
            camera_rpy_deg=cast(
                tuple[float, float, float], tuple(float(v) for v in mount["rpy_deg"])
            ),
            traversability=vector,
            planner=_parse_planner(table.get("planner", {}), where),
        )
    except KeyError as exc:
        raise CatvizError(f"{where}: missing key {exc.args[0]!r}") from None


def _parse_planner(table: dict, where: str) -> PlannerLimits:
    """``[profiles.<name>.planner]``; a key left out takes :class:`PlannerLimits`' default."""
    unknown = [k for k in table if k not in PLANNER_KEYS]
    if unknown:
        raise CatvizError(f"{where}.planner: unknown key(s) {unknown}; known: {list(PLANNER_KEYS)}")
    try:
        limits = PlannerLimits(**{k: float(v) for k, v in table.items()})
    except (TypeError, ValueError):
        raise CatvizError(f"{where}.planner: every value must be a number") from None
    if not 0.0 <= limits.threshold <= 1.0:
        raise CatvizError(f"{where}.planner: threshold must lie in [0, 1]")
    bad = [
        k
        for k in ("lookahead_m", "speed_mps", "min_turn_radius_m")
        if not (math.isfinite(getattr(limits, k)) and getattr(limits, k) > 0)
    ]
    if bad:
        raise CatvizError(f"{where}.planner: {', '.join(bad)} must be positive numbers")
    return limits


def load_profiles(path: Path | None = None) -> dict[str, RobotProfile]:
    """Read every profile of a profiles TOML file (default ``model/profiles.toml``)."""
    path = Path(path) if path is not None else DEFAULT_PROFILES_PATH
    data = read_toml(path, "robot profiles file")
    tables = data.get("profiles")
    if not isinstance(tables, dict) or not tables:
        raise CatvizError(f"{path}: no [profiles.<name>] tables")
    return {name: _parse_profile(name, t, path) for name, t in tables.items()}


def get_profile(name: str, path: Path | None = None) -> RobotProfile:
    """One profile by name, with an error that lists the known names."""
    profiles = load_profiles(path)
    if name not in profiles:
        raise CatvizError(f"unknown robot profile {name!r}; known: {', '.join(profiles)}")
    return profiles[name]
