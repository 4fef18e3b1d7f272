"""Ground and obstacle pixels from metric depth and the camera's height above the road.

The real-image metric (``catviz eval --real``) and the segmenter's real-frame targets need
to know, per pixel, whether it lies on the ground the robot stands on or on something that
stands up from it. A recording with metric depth and the camera mount says so without any
human label:

1. back-project every valid depth pixel into the base frame (``T_base_cam``: pose of the
   camera optical frame in base_link, whose origin lies on the ground; REP 103, z up);
2. fit the road plane z = a x + b y + c to the points near z = 0: rounds of least squares
   on the points within a band of the last plane, the band halving from ``fit_band_m`` to
   ``fit_min_band_m`` (the foot of a wall, within the first band, then drops out), so a
   pitching camera or a sloping street does not tilt the answer;
3. ground: within ``ground_band_m`` of that plane; obstacle: at least ``obstacle_min_m``
   above it and nearer than ``obstacle_max_range_m`` (monocular depth far away, and the sky,
   is too coarse to call); every other pixel is neither.

Thresholds live in :class:`GroundRule` (defaults: the issue's 0.25 m, 0.6 m, 30 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catviz.core.errors import CatvizError
from catviz.geometry.camera import CameraModel, depth_image_points


@dataclass(frozen=True)
class GroundRule:
    """Metres. See the module docstring for what each threshold decides."""

    ground_band_m: float = 0.25
    obstacle_min_m: float = 0.6
    obstacle_max_range_m: float = 30.0
    fit_band_m: float = 0.3  # the first round's band around the mount's plane z = 0
    fit_min_band_m: float = 0.05  # the band halves down to this
    fit_max_range_m: float = 25.0  # only nearer points fit the plane (depth noise grows)
    min_fit_points: int = 50  # fewer near-ground points: keep the mount's plane z = 0

    def __post_init__(self) -> None:
        values = (
            self.ground_band_m,
            self.obstacle_min_m,
            self.obstacle_max_range_m,
            self.fit_band_m,
            self.fit_min_band_m,
            self.fit_max_range_m,
        )
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise CatvizError(f"ground rule thresholds must be finite and > 0: {self}")
        if self.obstacle_min_m <= self.ground_band_m:
            raise CatvizError(
                f"obstacle_min_m {self.obstacle_min_m} must be above ground_band_m "
                f"{self.ground_band_m}"
            )


@dataclass(frozen=True)
class GroundMasks:
    """(H, W) bool masks of one image, and the fitted plane z = a x + b y + c (base frame,
    metres); ``height_m`` (H, W) float32 is each pixel's height above it (NaN: no depth)."""

    ground: np.ndarray
    obstacle: np.ndarray
    height_m: np.ndarray
    plane: tuple[float, float, float]


def ground_masks(
    camera: CameraModel,
    depth: np.ndarray,
    T_base_cam: np.ndarray,
    rule: GroundRule | None = None,
) -> GroundMasks:
    """Ground / obstacle masks of a depth image (H, W) float32 metres along the optical
    axis, NaN invalid; ``camera`` the intrinsics at that size; ``T_base_cam`` (4, 4) the
    pose of the camera optical frame in base_link."""
    rule = rule or GroundRule()
    z = depth.astype(np.float32)
    pts_cam = np.concatenate(
        [depth_image_points(camera, depth), np.ones_like(z)[..., None]], axis=-1
    )  # (H, W, 4)
    pts = pts_cam @ np.asarray(T_base_cam, np.float32).T
    x, y, height = pts[..., 0], pts[..., 1], pts[..., 2]
    valid = np.isfinite(z) & (z > 0)
    near = valid & (z < rule.fit_max_range_m)
    plane = np.zeros(3)
    band = rule.fit_band_m
    while True:
        above = height - (plane[0] * x + plane[1] * y + plane[2])
        fit = near & (np.abs(above) < band)
        if fit.sum() < rule.min_fit_points:
            break
        A = np.stack([x[fit], y[fit], np.ones(int(fit.sum()), np.float32)], axis=1)
        plane, *_ = np.linalg.lstsq(A, height[fit], rcond=None)
        if band <= rule.fit_min_band_m:
            break
        band = max(band / 2, rule.fit_min_band_m)
    above = height - (plane[0] * x + plane[1] * y + plane[2])
    above = np.where(valid, above, np.nan).astype(np.float32)
    with np.errstate(invalid="ignore"):
        ground = valid & (np.abs(above) <= rule.ground_band_m)
        obstacle = valid & (above >= rule.obstacle_min_m) & (z < rule.obstacle_max_range_m)
    return GroundMasks(ground, obstacle, above, (float(plane[0]), float(plane[1]), float(plane[2])))
