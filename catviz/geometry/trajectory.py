"""Project the robot's future path and footprint into the image (paper eq. 1), with occlusion.

Input: the future base poses T_world_base (N, 4, 4), the camera pose T_world_cam and the
robot's footprint. The ground-contact centre line is the base origin lowered by the
profile's ground offset along the base z axis; the footprint edges are ± width/2 along the
base y axis. The output has three layers, as the paper's labels need them:

(a) path pixels: the projected centre line, each point flagged visible or occluded;
(b) the footprint ribbon: the filled area between the edges, split into visible and
    occluded pixels;
(c) the safety-buffered mask: the ribbon widened by the buffer on each side, visible
    pixels only, clipped to the image.

A point is *occluded* when the measured depth at its pixel is nearer than the projected
point by more than ``max(tolerance_m, tolerance_rel * z)``: something stands between the
camera and the ground the robot will drive over. Pixels without valid depth count as
visible (unknown). Parts of the path behind the camera are clipped at the near plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from catviz.geometry.camera import in_image, project_points
from catviz.geometry.transforms import inv_T, transform_points
from catviz.io.messages import CameraModel


@dataclass(frozen=True)
class Footprint:
    """What the projection needs of a robot profile (metres)."""

    width_m: float
    safety_buffer_m: float
    ground_offset_m: float = 0.0


@dataclass(frozen=True)
class OcclusionTest:
    """Tolerances of the depth occlusion test and the near clipping plane (metres)."""

    tolerance_m: float = 0.3
    tolerance_rel: float = 0.05
    near_m: float = 0.1


@dataclass
class ProjectedTrajectory:
    """The future path in one image. Pixel coordinates are (u, v) = (column, row)."""

    ground_world: np.ndarray  # (N, 3) centre line on the ground, world frame
    path_px: np.ndarray  # (M, 2) projected centre points in front of the camera and in the image
    path_occluded: np.ndarray  # (M,) bool
    path_depth: np.ndarray  # (M,) z of each point in the optical frame, metres
    ribbon: np.ndarray  # (H, W) bool: footprint area, visible
    ribbon_occluded: np.ndarray  # (H, W) bool: footprint area hidden behind something nearer
    buffered: np.ndarray  # (H, W) bool: widened by the safety buffer, visible only
    n_behind: int  # centre points behind the camera (dropped)

    @property
    def visible_fraction(self) -> float:
        """Share of the footprint's pixels that are visible (1.0 when it has none)."""
        total = int(self.ribbon.sum() + self.ribbon_occluded.sum())
        return 1.0 if total == 0 else float(self.ribbon.sum()) / total


def ground_path(
    T_world_base: np.ndarray, footprint: Footprint
) -> tuple[np.ndarray, np.ndarray]:
    """Ground centre points (N, 3) and unit lateral (left) vectors (N, 3), world frame."""
    origin = T_world_base[:, :3, 3]
    up = T_world_base[:, :3, 2]
    left = T_world_base[:, :3, 1]
    return origin - footprint.ground_offset_m * up, left


def _densify(centre: np.ndarray, left: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert points so consecutive centre points are at most ``step_m`` apart."""
    if len(centre) < 2:
        return centre, left
    seg = np.linalg.norm(np.diff(centre, axis=0), axis=1)
    n_sub = np.maximum(1, np.ceil(seg / step_m).astype(int))
    if np.all(n_sub == 1):
        return centre, left
    out_c, out_l = [], []
    for i, k in enumerate(n_sub):
        u = (np.arange(k) / k)[:, None]
        out_c.append(centre[i] + u * (centre[i + 1] - centre[i]))
        out_l.append(left[i] + u * (left[i + 1] - left[i]))
    out_c.append(centre[-1:])
    out_l.append(left[-1:])
    lat = np.concatenate(out_l)
    lat /= np.maximum(np.linalg.norm(lat, axis=1, keepdims=True), 1e-9)
    return np.concatenate(out_c), lat


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a 3D polygon (K, 3) in the optical frame to z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            u = (near - a[2]) / (b[2] - a[2])
            out.append(a + u * (b - a))
    return np.array(out).reshape(-1, 3)


def _render_ribbon(
    camera: CameraModel, centre_cam: np.ndarray, left_cam: np.ndarray, half_width: float,
    near: float,
) -> np.ndarray:
    """Z-buffer (H, W) float32 of the ribbon: optical-frame z per covered pixel, inf elsewhere.

    Each quad between consecutive centre points is filled with its mean depth; quads are
    drawn far to near so the nearer surface wins where the path folds over itself.
    """
    zbuf = np.full((camera.height, camera.width), np.inf, np.float32)
    if len(centre_cam) < 2:
        return zbuf
    L = centre_cam + half_width * left_cam
    R = centre_cam - half_width * left_cam
    quads = np.stack([L[:-1], R[:-1], R[1:], L[1:]], axis=1)  # (N-1, 4, 3)
    order = np.argsort(-quads[:, :, 2].mean(axis=1))
    for quad in quads[order]:
        if np.all(quad[:, 2] < near):
            continue
        poly = quad if np.all(quad[:, 2] >= near) else _clip_near(quad, near)
        if len(poly) < 3:
            continue
        uv = project_points(camera, poly)
        if not np.all(np.isfinite(uv)):
            continue
        # Fixed-point vertices (4 fractional bits) keep thin far-away quads from vanishing.
        pts = np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(zbuf, [pts], float(poly[:, 2].mean()), lineType=cv2.LINE_8, shift=4)
    return zbuf


def _occluded(depth: np.ndarray | None, z_expected: np.ndarray, test: OcclusionTest) -> np.ndarray:
    """Where measured depth is nearer than expected by more than the tolerance."""
    if depth is None:
        return np.zeros(z_expected.shape, bool)
    tol = np.maximum(test.tolerance_m, test.tolerance_rel * z_expected)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth < z_expected - tol)


def project_trajectory(
    camera: CameraModel,
    T_world_cam: np.ndarray,
    T_world_base_future: np.ndarray,
    footprint: Footprint,
    depth: np.ndarray | None = None,
    test: OcclusionTest | None = None,
) -> ProjectedTrajectory:
    """Project the future path of the base (poses in the world frame) into the camera.

    ``T_world_cam`` is the pose of the optical frame in the world at the image's stamp;
    ``depth`` (H, W) float32 metres with NaN invalid, at the camera's resolution, or None.
    """
    test = test or OcclusionTest()
    centre_w, left_w = ground_path(T_world_base_future, footprint)
    T_cam_world = inv_T(T_world_cam)
    centre_dense, left_dense = _densify(centre_w, left_w, step_m=0.1)
    centre_cam = transform_points(T_cam_world, centre_dense)
    left_cam = left_dense @ T_cam_world[:3, :3].T

    # (a) centre points
    front = centre_cam[:, 2] >= test.near_m
    uv = project_points(camera, centre_cam[front])
    z = centre_cam[front, 2]
    keep = in_image(camera, uv)
    uv, z = uv[keep], z[keep]
    if depth is not None and len(uv):
        d = depth[uv[:, 1].astype(int), uv[:, 0].astype(int)]
        path_occ = _occluded(d, z, test)
    else:
        path_occ = np.zeros(len(uv), bool)

    # (b) ribbon and (c) buffered ribbon
    z_ribbon = _render_ribbon(camera, centre_cam, left_cam, footprint.width_m / 2, test.near_m)
    covered = np.isfinite(z_ribbon)
    occ = covered & _occluded(depth, z_ribbon, test)
    half_wide = footprint.width_m / 2 + footprint.safety_buffer_m
    z_wide = _render_ribbon(camera, centre_cam, left_cam, half_wide, test.near_m)
    wide = np.isfinite(z_wide) & ~_occluded(depth, z_wide, test)

    return ProjectedTrajectory(
        ground_world=centre_w,
        path_px=uv,
        path_occluded=path_occ,
        path_depth=z,
        ribbon=covered & ~occ,
        ribbon_occluded=occ,
        buffered=wide,
        n_behind=int((~front).sum()),
    )
