"""Per-embodiment ground-truth traversability, from terrain class and geometry.

For each robot profile ``r`` of ``model/profiles.toml`` a scene cell is traversable when
all three hold:

1. **class**: the profile's traversability value for the cell's terrain class is at least
   :data:`CLASS_MIN_TRAVERSABILITY` (0.5). E.g. the wheeled robot: paved 1.0, gravel 0.7
   pass; mud 0.1, stairs 0.0 do not. The legged robot: stairs 0.9, rocks 0.7, mud 0.7
   pass. No profile value lies within :data:`CLASS_MARGIN` of the threshold, so no class
   passes "by a hair" (tests check this).
2. **slope** ≤ ``max_slope_deg``: the slope of the terrain averaged over a square as wide
   as the robot's footprint (``footprint_width_m``), i.e. the tilt the body would see. A
   flight of 15 cm x 35 cm steps is ~23° under a 0.6 m quadruped. Cells of walls and
   trunks are left out of the average (normalised convolution), so open ground next to
   a wall is not tilted by it.
3. **step** ≤ ``max_step_m``: the largest height jump (m) in a 3x3-cell neighbourhood,
   spread over :data:`STEP_SPREAD_M`, so a riser, a root or a kerb blocks the cells just
   before and after it too. A smooth slope gives almost no step (15° → 1.3 cm).

Pixels of ``sky`` and ``person`` are never traversable. These rules and numbers are
written into every recording's metadata.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import RobotProfile
from catviz.synth.scenes import CLS, Scene

CLASS_MIN_TRAVERSABILITY = 0.5
# Profile values keep at least this distance from the threshold (model/profiles.toml).
CLASS_MARGIN = 0.1
STEP_SPREAD_M = 0.1
# Classes excluded from the slope average: solid obstacles for every profile.
_SLOPE_EXCLUDED = (CLS["wall"], CLS["tree"])


@dataclass(frozen=True)
class GroundTruthRules:
    """The thresholds of one profile, as written to the metadata (metres, degrees)."""

    profile: str
    class_min_traversability: float
    traversable_classes: tuple[str, ...]
    max_slope_deg: float
    slope_window_m: float
    max_step_m: float
    step_spread_m: float


def rules_for(profile: RobotProfile) -> GroundTruthRules:
    """The ground-truth rules of a profile (see the module docstring)."""
    ok = tuple(
        n
        for n, v in zip(TERRAIN_NAMES, profile.traversability, strict=True)
        if v >= CLASS_MIN_TRAVERSABILITY
    )
    return GroundTruthRules(
        profile=profile.name,
        class_min_traversability=CLASS_MIN_TRAVERSABILITY,
        traversable_classes=ok,
        max_slope_deg=profile.max_slope_deg,
        slope_window_m=profile.footprint_width_m,
        max_step_m=profile.max_step_m,
        step_spread_m=STEP_SPREAD_M,
    )


def step_height(scene: Scene) -> np.ndarray:
    """Per-cell step height (m): local height range, spread over STEP_SPREAD_M."""
    k3 = np.ones((3, 3), np.uint8)
    jump = cv2.dilate(scene.height, k3) - cv2.erode(scene.height, k3)
    k = max(1, round(STEP_SPREAD_M / scene.res)) | 1
    return cv2.dilate(jump, np.ones((k, k), np.uint8))


def slope_deg(scene: Scene, window_m: float) -> np.ndarray:
    """Per-cell terrain slope (degrees) averaged over a ``window_m`` square."""
    k = max(3, round(window_m / scene.res)) | 1
    weight = (~np.isin(scene.classes, _SLOPE_EXCLUDED)).astype(np.float32)
    num = cv2.blur(scene.height * weight, (k, k), borderType=cv2.BORDER_REPLICATE)
    den = cv2.blur(weight, (k, k), borderType=cv2.BORDER_REPLICATE)
    smooth = np.where(den > 1e-3, num / np.maximum(den, 1e-3), scene.height)
    gy, gx = np.gradient(smooth, scene.res)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def traversable_cells(scene: Scene, profile: RobotProfile) -> np.ndarray:
    """Boolean (ny, nx) grid: which cells ``profile`` can traverse (cached on the scene)."""
    cache: dict[str, np.ndarray] = scene.__dict__.setdefault("_traversable", {})
    if profile.name not in cache:
        if "_step" not in scene.__dict__:
            scene.__dict__["_step"] = step_height(scene)
        ok_class = (profile.traversability >= CLASS_MIN_TRAVERSABILITY)[scene.classes]
        ok_slope = slope_deg(scene, profile.footprint_width_m) <= profile.max_slope_deg
        ok_step = scene.__dict__["_step"] <= profile.max_step_m
        cache[profile.name] = ok_class & ok_slope & ok_step
    return cache[profile.name]


def traversable_mask(scene: Scene, profile: RobotProfile, cell: np.ndarray) -> np.ndarray:
    """Per-pixel mask (uint8, 255 = traversable, 0 = not) from a render's hit-cell image.

    ``cell`` is :attr:`RenderResult.cell` (-1 for sky and persons: never traversable).
    """
    grid = traversable_cells(scene, profile).ravel()
    out = np.zeros(cell.shape, np.uint8)
    valid = cell >= 0
    out[valid] = np.where(grid[cell[valid]], 255, 0)
    return out
