"""Robot profiles (embodiments): footprint, horizon, camera mount, capabilities.

Profiles live in ``model/profiles.toml``; this module reads them into
:class:`RobotProfile` objects. The traversability vector is re-ordered to the class order
of :mod:`catviz.core.terrain`, so a TOML file that lists classes in another order, or misses
one, is caught here rather than silently misaligned.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from catviz.config import read_toml
from catviz.core.assets import PROFILES_FILE
from catviz.core.errors import CatvizError
from catviz.core.paths import check_name
from catviz.core.terrain import TERRAIN_NAMES
from catviz.core.values import MAX_METRES, MAX_SECONDS
from catviz.geometry.mount import Mount
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T, rpy_to_matrix

DEFAULT_PROFILES_PATH = PROFILES_FILE
M = MAX_METRES
MAX_SPEED_MPS = 100.0  # the fastest a profile may plan to drive, m/s
PROFILE_NAMES = ("wheeled", "legged", "differential", "atv")


@dataclass(frozen=True)
class PlannerLimits:
    """What the greedy pure-pursuit planner (:mod:`catviz.planner`) may ask of a profile.

    ``threshold``: a pixel is traversable when its map value (T + 1) / 2 is at least this
    (0.5 is T = 0: nearer the prototype than orthogonal to it). ``lookahead_m``: the
    pursuit's lookahead distance; ``speed_mps``: forward speed along the arc;
    ``min_turn_radius_m``: the tightest arc the robot can drive (caps the curvature).
    ``clear_line``: pass over targets whose straight line from the robot leaves the
    reachable ground (false: the paper's rule, which cuts through masked hazards to
    reach a distant target).
    """

    threshold: float = 0.5
    lookahead_m: float = 2.0
    speed_mps: float = 1.0
    min_turn_radius_m: float = 0.5
    clear_line: bool = True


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

    @property
    def mount(self) -> Mount:
        """The numbers a recording's reader needs of this robot: camera mount, horizon."""
        return Mount(self.T_base_cam, self.horizon_s, self.horizon_m, self.name)


def _parse_profile(name: str, table: dict, source: Path) -> RobotProfile:
    where = f"{source} [profiles.{name}]"
    try:
        vec_table = _table(table, "traversability", where)
        missing = [c for c in TERRAIN_NAMES if c not in vec_table]
        unknown = [c for c in vec_table if c not in TERRAIN_NAMES]
        if missing or unknown:
            raise CatvizError(
                f"{where}: traversability must list exactly the classes {list(TERRAIN_NAMES)}"
                f" (missing {missing}, unknown {unknown})"
            )
        # each a number in [0, 1]: not NaN, not true/false, not a string of digits
        vector = np.array(
            [
                _number(vec_table, c, f"{where}.traversability", low=0.0, high=1.0)
                for c in TERRAIN_NAMES
            ],
            dtype=np.float32,
        )
        mount = _table(table, "camera_mount", where)
        description = table.get("description", "")
        if not isinstance(description, str):
            raise CatvizError(f"{where}: description must be a string, got {description!r:.40}")
        return RobotProfile(
            name=name,
            description=description.strip(),
            footprint_width_m=_number(
                table, "footprint_width_m", where, low=0.0, high=M, open_low=True
            ),
            ground_offset_m=_number(table, "ground_offset_m", where, default=0.0, low=-M, high=M),
            horizon_s=_number(table, "horizon_s", where, low=0.0, high=MAX_SECONDS, open_low=True),
            horizon_m=_number(table, "horizon_m", where, low=0.0, high=M, open_low=True),
            safety_buffer_m=_number(table, "safety_buffer_m", where, low=0.0, high=M),
            max_step_m=_number(table, "max_step_m", where, low=0.0, high=M),
            max_slope_deg=_number(table, "max_slope_deg", where, low=0.0, high=90.0),
            camera_xyz=_triple(mount, "xyz", f"{where}.camera_mount", M),
            camera_rpy_deg=_triple(mount, "rpy_deg", f"{where}.camera_mount", 360.0),
            traversability=vector,
            planner=_parse_planner(table.get("planner", {}), where),
        )
    except KeyError as exc:
        raise CatvizError(f"{where}: missing key {exc.args[0]!r}") from None


def _table(table: dict, key: str, where: str) -> dict:
    """``table[key]``, which must be a TOML table (KeyError when missing)."""
    value = table[key]
    if not isinstance(value, dict):
        raise CatvizError(f"{where}: {key} must be a table ([...{key}]), got {value!r:.40}")
    return value


def _number(
    table: dict,
    key: str,
    where: str,
    *,
    default: float | None = None,
    low: float = -math.inf,
    high: float = math.inf,
    open_low: bool = False,
) -> float:
    """``table[key]`` as a finite float in [low, high] (or (low, high] when ``open_low``);
    a one-line CatvizError naming the key otherwise. A missing key raises KeyError unless
    there is a ``default``."""
    raw = table[key] if default is None else table.get(key, default)
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise CatvizError(f"{where}: {key} must be a number, got {raw!r}")
    value = float(raw)
    if not math.isfinite(value) or value > high or value < low or (open_low and value == low):
        if math.isinf(low) and math.isinf(high):
            raise CatvizError(f"{where}: {key} = {value:g} must be a finite number")
        bounds = f"{'(' if open_low else '['}{low:g}, {high:g}]"
        raise CatvizError(f"{where}: {key} = {value:g} must be finite and in {bounds}")
    return value


def _triple(table: dict, key: str, where: str, bound: float) -> tuple[float, float, float]:
    """``table[key]`` as three finite floats in [-bound, bound] (a camera position or
    roll/pitch/yaw)."""
    raw = table[key]
    if not isinstance(raw, list | tuple) or len(raw) != 3:
        raise CatvizError(f"{where}: {key} must be a list of three numbers, got {raw!r}")
    values = [_number({key: v}, key, where, low=-bound, high=bound) for v in raw]
    return values[0], values[1], values[2]


def _parse_planner(table: dict, where: str) -> PlannerLimits:
    """``[profiles.<name>.planner]``; a key left out takes :class:`PlannerLimits`' default."""
    if not isinstance(table, dict):
        raise CatvizError(f"{where}: planner must be a table ([...planner]), got {table!r:.40}")
    unknown = [k for k in table if k not in PLANNER_KEYS]
    if unknown:
        raise CatvizError(f"{where}.planner: unknown key(s) {unknown}; known: {list(PLANNER_KEYS)}")
    flags = {k: v for k, v in table.items() if k == "clear_line"}
    if any(not isinstance(v, bool) for v in flags.values()):
        raise CatvizError(f"{where}.planner: clear_line must be true or false")
    # threshold is a map value in [0, 1]; the others are positive lengths and a speed
    highs = {"threshold": 1.0, "speed_mps": MAX_SPEED_MPS}
    values: dict[str, Any] = {
        k: _number(
            table, k, f"{where}.planner", low=0.0, high=highs.get(k, M), open_low=k != "threshold"
        )
        for k in table
        if k not in flags
    }
    return PlannerLimits(**values, **flags)


def load_profiles(path: Path | None = None) -> dict[str, RobotProfile]:
    """Read every profile of a profiles TOML file (default ``model/profiles.toml``)."""
    path = Path(path) if path is not None else DEFAULT_PROFILES_PATH
    return profiles_from_toml(read_toml(path, "robot profiles file"), path)


def profiles_from_toml(data: dict[str, Any], path: Path) -> dict[str, RobotProfile]:
    """Every profile of a parsed profiles file (``path`` names it in errors): each one
    valid, or one CatvizError naming the first problem."""
    tables = data.get("profiles")
    if not isinstance(tables, dict) or not tables:
        raise CatvizError(f"{path}: no [profiles.<name>] tables")
    for name, table in tables.items():
        check_name(name, f"{path}: profile name")
        if not isinstance(table, dict):
            raise CatvizError(f"{path}: [profiles.{name}] must be a table, got {table!r:.40}")
    return {name: _parse_profile(name, t, path) for name, t in tables.items()}


def get_profile(name: str, path: Path | None = None) -> RobotProfile:
    """One profile by name, with an error that lists the known names."""
    profiles = load_profiles(path)
    if name not in profiles:
        raise CatvizError(f"unknown robot profile {name!r}; known: {', '.join(profiles)}")
    return profiles[name]


@dataclass(frozen=True)
class ProfileSet(Mapping[str, RobotProfile]):
    """The robot profiles one command works with, read once (:meth:`load`) and handed to
    whatever needs them: a mapping of name to :class:`RobotProfile`.

    ``path``: the file they came from; ``replaces_vectors``: whether the user named it
    (``--profiles-file``), in which case its vectors replace a checkpoint's for the
    profiles both have (:meth:`catviz.cat.inference.CATRunner.from_checkpoint` does it);
    the default file only gives footprints, horizons and mounts.
    """

    path: Path
    profiles: Mapping[str, RobotProfile] = field(repr=False)
    replaces_vectors: bool = False

    @classmethod
    def load(cls, path: Path | None = None) -> ProfileSet:
        """The profiles of ``path`` (None: the default ``model/profiles.toml``)."""
        if path is None:
            return cls(DEFAULT_PROFILES_PATH, load_profiles(DEFAULT_PROFILES_PATH), False)
        return cls(Path(path), load_profiles(path), True)

    def __getitem__(self, name: str) -> RobotProfile:
        return self.profiles[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.profiles)

    def __len__(self) -> int:
        return len(self.profiles)

    def get_profile(self, name: str) -> RobotProfile:
        """One profile by name, with an error that lists the known names."""
        if name not in self.profiles:
            raise CatvizError(f"unknown robot profile {name!r}; known: {', '.join(self.profiles)}")
        return self.profiles[name]
