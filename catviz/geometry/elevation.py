"""Step and slope under every pixel, from one frame's metric depth: a one-frame elevation map.

A robot's traversability vector says which *terrain classes* it can cross; its
``max_step_m`` and ``max_slope_deg`` say which *geometry* it can. Training uses the second
where a profile borrows another robot's route (a route a legged robot walked over a kerb
is no label for a robot that cannot climb 3 cm): route pixels whose geometry exceeds the
profile's limits are demoted as its vector demotes classes (:mod:`catviz.train.loop`).
The grid planner's geometry layer masks them whatever the map says
(:func:`catviz.planner.grid.rough_cells`).

The rules mirror catworld's ground truth (:mod:`catviz.synth.groundtruth`) on a grid built
from what the camera sees instead of the scene's height field:

1. back-project every valid depth pixel into the world frame (z up) and bin the points
   into square cells of ``cell_m`` within ``range_m`` of the camera;
2. **step** of a cell: the height range (highest point minus lowest) over its 3 x 3
   neighbourhood, spread over ``spread_m`` (so a riser blocks the cells before and after
   it, as the ground truth's ``STEP_SPREAD_M`` does);
3. **slope** of a cell: the gradient of the mean cell height averaged over a square as
   wide as the robot (``slope_windows_m``; normalised convolution, so cells nobody saw do
   not count);
4. every pixel reads its cell. Pixels without depth or beyond ``range_m`` have no verdict
   (NaN): callers treat them as "no evidence", never as a step. A cell seen by one point
   counts as seen; its neighbours nobody saw add nothing to its step.

Units: metres and degrees; images (H, W) in the camera's pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from catviz.geometry.camera import CameraModel, depth_image_points


@dataclass(frozen=True)
class ElevationGrid:
    """Cell size, reach and spread of the one-frame grid (metres)."""

    cell_m: float = 0.025  # catworld's scene grid (catviz.synth.scenes.GRID_RES_M)
    range_m: float = 8.0  # farther ground is seen too coarsely to call a 3 cm step
    spread_m: float = 0.1  # catviz.synth.groundtruth.STEP_SPREAD_M


@dataclass(frozen=True)
class PixelGeometry:
    """(H, W) float32 per pixel, NaN = unknown: ``step_m`` of its cell, and ``slope_deg``
    of its cell averaged over each window asked for (window in metres -> image)."""

    step_m: np.ndarray
    slope_deg: dict[float, np.ndarray]

    def exceeds(self, max_step_m: float, max_slope_deg: float, window_m: float) -> np.ndarray:
        """(H, W) bool: pixels whose step, or slope over ``window_m``, is known to exceed
        the limits."""
        with np.errstate(invalid="ignore"):
            return (self.step_m > max_step_m) | (self.slope_deg[window_m] > max_slope_deg)


def pixel_geometry(
    camera: CameraModel,
    depth: np.ndarray,
    T_world_cam: np.ndarray,
    slope_windows_m: Sequence[float],
    grid: ElevationGrid | None = None,
) -> PixelGeometry:
    """Step and slope of the ground under every pixel of a depth image.

    depth: (H, W) float32 metres along the optical axis at ``camera``'s size, NaN or 0
    invalid. T_world_cam: (4, 4) pose of the camera optical frame in a z-up world frame.
    slope_windows_m: the averaging squares of the slope (robots' footprint widths).
    """
    g = grid or ElevationGrid()
    unknown = np.full(depth.shape, np.nan, np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(depth) & (depth > 0)
    pts_cam = depth_image_points(camera, depth)[valid]  # (n, 3)
    T = np.asarray(T_world_cam, np.float64)
    pts = pts_cam @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32)
    near = np.hypot(pts[:, 0] - T[0, 3], pts[:, 1] - T[1, 3]) <= g.range_m
    if near.sum() < 3:
        return PixelGeometry(unknown, {wm: unknown.copy() for wm in slope_windows_m})
    # Cells of a grid over the near points' bounding box, (row, col) of every near point.
    xy = pts[near, :2]
    origin = xy.min(axis=0)
    cells = np.floor((xy - origin) / g.cell_m).astype(np.int64)
    # at least 2 x 2 (a gradient needs two cells a side): a camera facing a wall sees
    # one column of cells
    ny, nx = max(2, int(cells[:, 1].max()) + 1), max(2, int(cells[:, 0].max()) + 1)
    flat = cells[:, 1] * nx + cells[:, 0]
    height = pts[near, 2]
    # Empty cells hold the lowest (highest) height any point has, so they add nothing.
    hi_flat = np.full(ny * nx, height.min(), np.float32)
    lo_flat = np.full(ny * nx, height.max(), np.float32)
    np.maximum.at(hi_flat, flat, height)
    np.minimum.at(lo_flat, flat, height)
    hi, lo = hi_flat.reshape(ny, nx), lo_flat.reshape(ny, nx)
    count = np.bincount(flat, minlength=ny * nx).reshape(ny, nx).astype(np.float32)
    total = np.bincount(flat, weights=height, minlength=ny * nx).reshape(ny, nx)
    seen = count > 0

    # Step: height range over the 3 x 3 neighbourhood (empty cells add nothing), spread.
    k3 = np.ones((3, 3), np.uint8)
    jump = cv2.dilate(hi, k3) - cv2.erode(lo, k3)
    k = max(1, round(g.spread_m / g.cell_m)) | 1
    step = cv2.dilate(np.where(seen, jump, 0.0).astype(np.float32), np.ones((k, k), np.uint8))
    step = np.where(seen, step, np.nan)

    step_px = unknown.copy()
    idx = np.flatnonzero(valid.ravel())[near]
    step_px.ravel()[idx] = step.ravel()[flat]

    # Slope: gradient of the mean cell height averaged over the robot's width, as the
    # ground truth defines it. Where the window runs past the seen ground the average
    # leans towards what was seen, so wide windows read a little flat at the edges.
    mean = np.where(seen, total / np.maximum(count, 1.0), 0.0).astype(np.float32)
    wgt = seen.astype(np.float32)
    slopes = {}
    for wm in slope_windows_m:
        kw = max(3, round(wm / g.cell_m)) | 1
        num = cv2.blur(mean, (kw, kw), borderType=cv2.BORDER_CONSTANT)
        den = cv2.blur(wgt, (kw, kw), borderType=cv2.BORDER_CONSTANT)
        smooth = np.where(den > 1e-3, num / np.maximum(den, 1e-3), np.nan)
        gy, gx = np.gradient(smooth, g.cell_m)
        slope = np.degrees(np.arctan(np.hypot(gx, gy))).astype(np.float32)
        slope_px = unknown.copy()
        slope_px.ravel()[idx] = np.where(seen, slope, np.nan).ravel()[flat]
        slopes[wm] = slope_px
    return PixelGeometry(step_px, slopes)
