"""What a label backend is told about a frame: trajectory seeds and clear background.

The robot drove over its future footprint, so the *visible ribbon* (the footprint area
of the projected future path not hidden behind something nearer, see
:mod:`catviz.geometry.trajectory`) is sure foreground. Two cues mark ground that is
*clearly not* traversable ground, the sure background:

- **above the horizon**: pixels whose viewing ray points more than
  ``horizon_margin_deg`` above the world's horizontal plane (world z up, REP 103) cannot
  see the ground the robot stands on (sky, tree tops, building fronts);
- **high above the path**: pixels with valid depth whose 3D point (optical frame →
  world through ``T_world_cam``) lies more than ``bg_height_m`` above the nearest
  ground point of the future path (walls, trunks, boulders, parapets).

Everything else is unknown; the backend decides it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catviz.pipeline import FrameResult


@dataclass(frozen=True)
class SeedParams:
    """Tunables of the seeds (metres, degrees, points)."""

    horizon_margin_deg: float = 2.0
    bg_height_m: float = 0.5
    max_points: int = 8  # positive point prompts sampled along the visible path


@dataclass
class Seeds:
    """Per-frame seeds, all at the colour image's resolution (H, W).

    ``points`` are (u, v) pixels of the visible projected centre line, near to far,
    at most ``SeedParams.max_points`` of them, evenly spaced along the path.
    """

    foreground: np.ndarray  # (H, W) bool, sure traversable (visible ribbon)
    background: np.ndarray  # (H, W) bool, clearly not ground
    points: np.ndarray  # (K, 2) float32 (u, v)

    @property
    def has_foreground(self) -> bool:
        return bool(self.foreground.any())


def above_horizon(
    K: np.ndarray, T_world_cam: np.ndarray, width: int, height: int, margin_deg: float
) -> np.ndarray:
    """(H, W) bool: the ray of the pixel rises more than ``margin_deg`` above horizontal.

    ``K`` 3x3 intrinsics (pixels); ``T_world_cam`` the optical frame's pose in the world.
    """
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    up = rays @ T_world_cam[:3, :3].T[:, 2]  # world z of each ray (rows of R applied)
    return up > np.sin(np.radians(margin_deg)) * np.linalg.norm(rays, axis=-1)


def height_above_path(
    K: np.ndarray, T_world_cam: np.ndarray, depth: np.ndarray, ground_world: np.ndarray
) -> np.ndarray:
    """(H, W) float32 metres: world-z height of each depth pixel over the nearest path point.

    Nearest in the horizontal (x, y) plane; NaN where depth is invalid or there is no path.
    """
    h, w = depth.shape
    out = np.full((h, w), np.nan, np.float32)
    valid = np.isfinite(depth)
    if not valid.any() or len(ground_world) == 0:
        return out
    rows, cols = np.nonzero(valid)
    z = depth[rows, cols].astype(np.float64)
    pts = np.stack(
        [(cols + 0.5 - K[0, 2]) * z / K[0, 0], (rows + 0.5 - K[1, 2]) * z / K[1, 1], z], axis=1
    )
    world = pts @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    # Nearest of at most 32 path points (10 cm apart on the path: plenty for "nearest"),
    # by |w|^2 - 2 w.p + |p|^2 as one small matmul instead of an (N, P, 2) difference.
    path = ground_world[:: max(1, -(-len(ground_world) // 32))]
    w2 = world[:, :2].astype(np.float32)
    p2 = path[:, :2].astype(np.float32)
    d2 = (p2 * p2).sum(1)[None, :] - 2.0 * (w2 @ p2.T)
    nearest = path[np.argmin(d2, axis=1)]
    out[rows, cols] = (world[:, 2] - nearest[:, 2]).astype(np.float32)
    return out


def _sample_points(path_px: np.ndarray, occluded: np.ndarray, n: int) -> np.ndarray:
    vis = path_px[~occluded]
    if len(vis) <= n:
        return vis.astype(np.float32)
    idx = np.linspace(0, len(vis) - 1, n).round().astype(int)
    return vis[idx].astype(np.float32)


def make_seeds(result: FrameResult, params: SeedParams | None = None) -> Seeds:
    """Seeds of one processed frame; empty foreground when it has no trajectory."""
    params = params or SeedParams()
    frame, traj = result.frame, result.trajectory
    h, w = frame.height, frame.width
    background = np.zeros((h, w), bool)
    T_world_cam = frame.T_world_cam
    if T_world_cam is not None:
        K = frame.camera.K
        background |= above_horizon(K, T_world_cam, w, h, params.horizon_margin_deg)
        if frame.depth is not None and traj is not None:
            height = height_above_path(K, T_world_cam, frame.depth, traj.ground_world)
            with np.errstate(invalid="ignore"):
                background |= height > params.bg_height_m
    if traj is None:
        return Seeds(np.zeros((h, w), bool), background, np.zeros((0, 2), np.float32))
    foreground = traj.ribbon.copy()
    # The robot's own footprint wins: a seed is never background (e.g. a ramp rising
    # above the path's first point).
    background &= ~foreground
    points = _sample_points(traj.path_px, traj.path_occluded, params.max_points)
    return Seeds(foreground, background, points)
