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

from catviz.geometry.camera import CameraModel, MillimetreDepth, in_image, project_points
from catviz.geometry.transforms import inv_T, transform_points

# Spacing of footprint quads along the path: 20 cm still draws a smooth ribbon at turning
# radii of about 1 m, at half the polygons of 10 cm.
RESAMPLE_STEP_M = 0.2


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


def ground_path(T_world_base: np.ndarray, footprint: Footprint) -> tuple[np.ndarray, np.ndarray]:
    """Ground centre points (N, 3) and unit lateral (left) vectors (N, 3), world frame."""
    origin = T_world_base[:, :3, 3]
    up = T_world_base[:, :3, 2]
    left = T_world_base[:, :3, 1]
    return origin - footprint.ground_offset_m * up, left


def _resample(centre: np.ndarray, left: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample the path every ``step_m`` of arc length (densifies sparse poses, thins dense).

    Odometry at 50 Hz gives points 2 cm apart at walking speed; 10 cm quads look the same
    on the image and cost a fifth. Sparse poses are filled in so the ribbon has no holes.
    """
    if len(centre) < 2:
        return centre, left
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centre, axis=0), axis=1))])
    if arc[-1] <= 0:
        return centre[:1], left[:1]
    s = np.append(np.arange(0.0, arc[-1], step_m), arc[-1])
    c = np.stack([np.interp(s, arc, centre[:, k]) for k in range(3)], axis=1)
    lat = np.stack([np.interp(s, arc, left[:, k]) for k in range(3)], axis=1)
    lat /= np.maximum(np.linalg.norm(lat, axis=1, keepdims=True), 1e-9)
    return c, lat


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


Roi = tuple[slice, slice]
EMPTY_ROI: Roi = (slice(0, 0), slice(0, 0))


Polygon = tuple[np.ndarray, float]  # (K, 2) pixel vertices, mean optical-frame z (m)


def _ribbon_polygons(
    camera: CameraModel,
    centre_cam: np.ndarray,
    left_cam: np.ndarray,
    half_width: float,
    near: float,
) -> list[Polygon]:
    """The quads between consecutive centre points, projected, clipped at the near plane."""
    if len(centre_cam) < 2:
        return []
    L = centre_cam + half_width * left_cam
    R = centre_cam - half_width * left_cam
    quads = np.stack([L[:-1], R[:-1], R[1:], L[1:]], axis=1)  # (N-1, 4, 3)
    in_front = quads[:, :, 2] >= near
    whole = in_front.all(axis=1)
    # Quads wholly in front are projected in one call; the few crossing the near plane
    # are clipped one by one.
    polys: list[Polygon] = []
    if whole.any():
        uv = project_points(camera, quads[whole].reshape(-1, 3)).reshape(-1, 4, 2)
        polys.extend(zip(uv, quads[whole, :, 2].mean(axis=1), strict=True))
    for quad in quads[in_front.any(axis=1) & ~whole]:
        clipped = _clip_near(quad, near)
        if len(clipped) >= 3:
            polys.append((project_points(camera, clipped), float(clipped[:, 2].mean())))
    # Projections can blow up far outside the image (points near the near plane, strong
    # distortion); such polygons are dropped rather than overflow OpenCV's fixed point.
    return [(uv, z) for uv, z in polys if np.isfinite(uv).all() and np.abs(uv).max() < 1e5]


def _fixed_point(polys: list[Polygon], offset: np.ndarray) -> list[np.ndarray]:
    """Each polygon's vertices for cv2 with 4 fractional bits (which keeps thin far quads
    from vanishing), converted in one pass over all of them."""
    every = np.round((np.concatenate([uv for uv, _ in polys]) - offset) * 16).astype(np.int32)
    ends = np.cumsum([len(uv) for uv, _ in polys])[:-1]
    return [p.reshape(-1, 1, 2) for p in np.split(every, ends)]


def _zbuffer(polys: list[Polygon], width: int, height: int) -> tuple[np.ndarray, Roi]:
    """Z-buffer of the polygons inside their bounding box ``roi`` of the image.

    Returns (zbuf, roi): zbuf has the shape of the box and holds the z of each covered
    pixel, inf elsewhere. Polygons are drawn far to near so the nearer surface wins where
    the path folds over itself. Per-pixel work stays inside the box: the ribbon usually
    covers a small part of the image.
    """
    if not polys:
        return np.zeros((0, 0), np.float32), EMPTY_ROI
    every = np.concatenate([uv for uv, _ in polys])
    x0, y0 = np.clip(np.floor(every.min(axis=0)).astype(int) - 1, 0, [width, height])
    x1, y1 = np.clip(np.ceil(every.max(axis=0)).astype(int) + 2, 0, [width, height])
    if x1 <= x0 or y1 <= y0:  # every polygon lies outside the image
        return np.zeros((0, 0), np.float32), EMPTY_ROI
    zbuf = np.full((y1 - y0, x1 - x0), np.inf, np.float32)
    offset = np.array([x0, y0])
    pts = _fixed_point(polys, offset)
    for i in sorted(range(len(polys)), key=lambda i: -polys[i][1]):
        cv2.fillPoly(zbuf, [pts[i]], polys[i][1], lineType=cv2.LINE_8, shift=4)
    return zbuf, (slice(y0, y1), slice(x0, x1))


def _coverage(polys: list[Polygon], width: int, height: int) -> np.ndarray:
    """(H, W) bool: pixels inside any polygon (one OpenCV call: no depth order needed)."""
    mask = np.zeros((height, width), np.uint8)
    if polys:
        cv2.fillPoly(mask, _fixed_point(polys, np.zeros(2)), 1, lineType=cv2.LINE_8, shift=4)
    return mask.view(bool)


def _occluded(depth: np.ndarray | None, z_expected: np.ndarray, test: OcclusionTest) -> np.ndarray:
    """Where measured depth is nearer than expected by more than the tolerance.

    ``depth < z - max(tol, rel * z)``, written as ``depth < min(z - tol, (1 - rel) z)``
    to make one pass less. Works on arrays of any shape; NaN depth (invalid) is never
    occluded.
    """
    if depth is None:
        return np.zeros(z_expected.shape, bool)
    limit = np.minimum(
        z_expected - np.float32(test.tolerance_m), z_expected * np.float32(1.0 - test.tolerance_rel)
    )
    with np.errstate(invalid="ignore"):
        return depth < limit  # NaN compares False


def _split_by_occlusion(
    depth: np.ndarray | MillimetreDepth | None,
    zbuf: np.ndarray,
    roi: Roi,
    shape: tuple[int, int],
    test: OcclusionTest,
) -> tuple[np.ndarray, np.ndarray]:
    """(visible, occluded) masks of the image ``shape`` from a ribbon z-buffer of ``roi``."""
    visible = np.zeros(shape, bool)
    occluded = np.zeros(shape, bool)
    covered = np.isfinite(zbuf)
    if depth is not None:
        occ = covered & _occluded(depth[roi], zbuf, test)
        occluded[roi] = occ
        visible[roi] = covered & ~occ
    else:
        visible[roi] = covered
    return visible, occluded


def project_trajectory(
    camera: CameraModel,
    T_world_cam: np.ndarray,
    T_world_base_future: np.ndarray,
    footprint: Footprint,
    depth: np.ndarray | MillimetreDepth | None = None,
    test: OcclusionTest | None = None,
) -> ProjectedTrajectory:
    """Project the future path of the base (poses in the world frame) into the camera.

    ``T_world_cam`` is the pose of the optical frame in the world at the image's stamp;
    ``depth`` (H, W) float32 metres with NaN invalid, at the camera's resolution (or a
    :class:`~catviz.io.messages.MillimetreDepth` that reads as such), or None.
    """
    test = test or OcclusionTest()
    centre_w, left_w = ground_path(T_world_base_future, footprint)
    T_cam_world = inv_T(T_world_cam)
    centre_dense, left_dense = _resample(centre_w, left_w, step_m=RESAMPLE_STEP_M)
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

    # (c) the buffered ribbon is depth-tested once; (b) the footprint ribbon inside it
    # reuses that test, since both follow the same quads at the same depths.
    half_wide = footprint.width_m / 2 + footprint.safety_buffer_m
    wide = _ribbon_polygons(camera, centre_cam, left_cam, half_wide, test.near_m)
    zbuf, roi = _zbuffer(wide, camera.width, camera.height)
    buffered, occluded = _split_by_occlusion(depth, zbuf, roi, (camera.height, camera.width), test)
    narrow = _coverage(
        _ribbon_polygons(camera, centre_cam, left_cam, footprint.width_m / 2, test.near_m),
        camera.width,
        camera.height,
    )
    ribbon = narrow & buffered
    ribbon_occluded = narrow & occluded

    return ProjectedTrajectory(
        ground_world=centre_w,
        path_px=uv,
        path_occluded=path_occ,
        path_depth=z,
        ribbon=ribbon,
        ribbon_occluded=ribbon_occluded,
        buffered=buffered,
        n_behind=int((~front).sum()),
    )
