"""Greedy pure pursuit on a traversability map (the paper's deployment planner, Sec. IV).

Frames: the base frame is REP 103 (x forward, y left, z up); the ground is the plane
``z = -ground_offset_m`` in it. The map is the model's square ``(N, N)`` output on the
(T + 1) / 2 scale, squashed over the whole camera image (like
:class:`catviz.pipeline.ModelMaps`); the camera's pixel ``(u, v)`` of map cell ``(r, c)``
is ``((c + 0.5) W / N - 0.5, (r + 0.5) H / N - 0.5)``.

One plan, per frame and profile:

1. traversable = map >= the profile's threshold, opened by a 3 x 3 erosion so that a
   one-pixel seam of noise does not join two regions across a hazard;
2. reachable = the traversable regions that touch the robot's footprint at the bottom of
   the image (the lowest rows of a straight footprint ribbon projected from the base);
3. every reachable cell is lifted to the ground: with depth, the back-projected point
   dropped to the ground; without it, the camera ray meets the ground plane;
4. target = the reachable ground point furthest ahead within the profile's horizon (the
   middle of the band of points within 2 % of the furthest); "ahead" is along the goal's
   direction when the caller has a goal (``catviz drive``), else straight ahead; with the
   profile's ``clear_line`` (the default), among the targets the robot can drive to in a
   straight line over reachable cells (the paper's rule, ``clear_line = false``, cuts
   through a masked hazard to reach a distant target);
5. the pure-pursuit path: the robot follows the straight line from where it stands to the
   target; at every step of ``ARC_STEP_M`` the goal point is on that line at the
   lookahead distance ahead of the robot's projection onto it (the target itself at the
   end), the curvature ``2 y_g / (x_g^2 + y_g^2)`` in the robot's frame, capped at
   ``1 / min_turn_radius_m``; the path ends at the target. Its first curvature is the
   command of this frame;
6. hazard share: of the image pixels the arc's footprint covers (without the occlusion
   test: a wall in front of the ground is what the arc would hit), the share whose map
   value is below the threshold. Near ground fills most of an image, so a hazard a few
   metres ahead is a small share of pixels; the hazard length (metres of the arc whose
   footprint, sampled across its width, lands on such a pixel) says how much of the
   drive crosses it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from catviz.geometry.camera import CameraModel, in_image, project_points
from catviz.geometry.trajectory import Footprint, project_trajectory
from catviz.geometry.transforms import inv_T, transform_points
from catviz.profiles import PlannerLimits

ARC_STEP_M = 0.1  # spacing of the arc's poses
SEED_LENGTH_M = 3.0  # the straight footprint whose lowest rows seed the reachable set
SEED_ROWS_FRAC = 0.06  # its lowest rows: this share of the map's height
TARGET_TIE_FRAC = 0.02  # points within 2 % of the furthest count as equally far
MAX_RANGE_M = 100.0  # ground points beyond this (grazing rays) are not ground
ACROSS_SAMPLES = 5  # points across the footprint's width per arc pose (hazard length)


@dataclass
class Plan:
    """One profile's plan for one frame. Base-frame metres; pixels (u, v) of the camera
    image; ``curvature`` 1/m, positive to the left. ``target_*`` are None and ``note``
    says why when nothing is reachable."""

    reachable: np.ndarray  # (N, N) bool in the map's square
    target_cell: tuple[int, int] | None  # (row, col) in the map's square
    target_px: np.ndarray | None  # (2,) camera pixel
    target_base: np.ndarray | None  # (3,) on the ground
    curvature: float
    arc_base: np.ndarray  # (M, 4, 4) poses along the path, the first the identity
    arc_px: np.ndarray  # (M, 2) each pose's ground point in the image, NaN out of view
    arc_crossing: np.ndarray  # (M,) bool: the step from this pose crosses a masked cell
    footprint: np.ndarray  # (H, W) bool: image pixels the arc's footprint covers
    hazard: np.ndarray  # (H, W) bool: footprint pixels the map calls untraversable
    hazard_share: float  # hazard / footprint pixels (NaN when the footprint is not in view)
    hazard_length_m: float = 0.0  # length of the arc whose footprint crosses such pixels
    note: str = ""

    @property
    def target_distance_m(self) -> float:
        """Ground distance to the target (NaN without one)."""
        if self.target_base is None:
            return float("nan")
        return float(np.hypot(*self.target_base[:2]))


def camera_pixels(camera: CameraModel, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) camera pixel coordinates (n, n) of the map cells' centres."""
    c = (np.arange(n) + 0.5) * camera.width / n - 0.5
    r = (np.arange(n) + 0.5) * camera.height / n - 0.5
    return np.meshgrid(c, r)


def ground_points(
    camera: CameraModel, T_base_cam: np.ndarray, depth: np.ndarray | None, n: int, ground_z: float
) -> np.ndarray:
    """(n, n, 2) base-frame (x, y) on the ground under each map cell, NaN where there is
    none (no depth and the ray misses the ground, or beyond :data:`MAX_RANGE_M`).

    ``depth``: (H, W) metres along the optical axis, NaN invalid. Lens distortion is
    ignored, as in :func:`catviz.geometry.camera.backproject_depth`."""
    u, v = camera_pixels(camera, n)
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    ray = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)  # z = 1
    R, t = T_base_cam[:3, :3], T_base_cam[:3, 3]
    ray_base = ray @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_z - t[2]) / ray_base[..., 2]  # where the ray meets the ground plane
    s = np.where(s > 0, s, np.nan)
    if depth is not None:
        rows = np.clip(np.round(v).astype(int), 0, depth.shape[0] - 1)
        cols = np.clip(np.round(u).astype(int), 0, depth.shape[1] - 1)
        d = depth[rows, cols]
        s = np.where(np.isfinite(d) & (d > 0), d, s)  # z = 1 rays: the scale is the depth
    xy = t[:2] + s[..., None] * ray_base[..., :2]
    far = ~(np.hypot(xy[..., 0], xy[..., 1]) <= MAX_RANGE_M)
    xy[far] = np.nan
    return xy


def arc_poses(curvature: float, length_m: float, step_m: float = ARC_STEP_M) -> np.ndarray:
    """(M, 4, 4) base-frame poses along a constant-curvature arc from the origin heading
    +x, every ``step_m`` up to ``length_m`` (the last pose at ``length_m``)."""
    s = np.append(np.arange(0.0, max(length_m, 0.0), step_m), max(length_m, 0.0))
    s = s[np.concatenate([[True], np.diff(s) > 1e-9])]
    yaw = curvature * s
    if abs(curvature) < 1e-9:
        x, y = s, np.zeros_like(s)
    else:
        x, y = np.sin(yaw) / curvature, (1.0 - np.cos(yaw)) / curvature
    T = np.tile(np.eye(4), (len(s), 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    T[:, 0, 3], T[:, 1, 3] = x, y
    return T


def pursuit_curvature(target_xy: np.ndarray, limits: PlannerLimits) -> float:
    """Pure pursuit toward ``target_xy`` (base frame): the goal point on the straight
    line to it at the lookahead distance (the target itself when nearer), curvature
    ``2 y_g / |g|^2``, capped at ``1 / min_turn_radius_m``."""
    d = float(np.hypot(*target_xy))
    if d < 1e-9:
        return 0.0
    return curvature_to(np.asarray(target_xy, float) * min(1.0, limits.lookahead_m / d), limits)


def curvature_to(goal_xy: np.ndarray, limits: PlannerLimits) -> float:
    """Pure pursuit's curvature ``2 y / (x^2 + y^2)`` toward a goal point in the robot's
    frame, capped at ``1 / min_turn_radius_m`` (positive: turn left)."""
    d2 = float(goal_xy[0] ** 2 + goal_xy[1] ** 2)
    if d2 < 1e-18:
        return 0.0
    cap = 1.0 / limits.min_turn_radius_m
    return float(np.clip(2.0 * goal_xy[1] / d2, -cap, cap))


def advance(curvature: float, distance_m: float) -> np.ndarray:
    """The 4 x 4 motion along a constant-curvature arc of ``distance_m``, in the frame of
    the pose it starts from."""
    return arc_poses(curvature, distance_m, step_m=max(distance_m, 1e-9))[-1]


def pursuit_path(
    target_xy: np.ndarray, limits: PlannerLimits, step_m: float = ARC_STEP_M
) -> np.ndarray:
    """(M, 4, 4) base-frame poses that pure pursuit drives from the origin (heading +x)
    along the straight line to ``target_xy``, every ``step_m``, until it is within one
    step of the target (or has driven three times the distance: a target it cannot turn
    toward)."""
    target = np.asarray(target_xy, float)
    d = float(np.hypot(*target))
    poses = [np.eye(4)]
    if d < step_m:
        return np.stack(poses)
    direction = target / d
    for _ in range(int(3 * d / step_m) + 1):
        T = poses[-1]
        here = T[:2, 3]
        if np.hypot(*(target - here)) < step_m:
            break
        along = float(np.clip(here @ direction, 0.0, d))
        goal = direction * min(along + limits.lookahead_m, d)
        goal_robot = T[:2, :2].T @ (goal - here)
        poses.append(T @ advance(curvature_to(goal_robot, limits), step_m))
    return np.stack(poses)


def _to_square(mask: np.ndarray, n: int) -> np.ndarray:
    return cv2.resize(mask.astype(np.uint8), (n, n), interpolation=cv2.INTER_NEAREST) > 0


def _to_image(square: np.ndarray, camera: CameraModel) -> np.ndarray:
    return cv2.resize(
        np.ascontiguousarray(square), (camera.width, camera.height), interpolation=cv2.INTER_NEAREST
    )


def seed_cells(
    camera: CameraModel, T_base_cam: np.ndarray, footprint: Footprint, n: int
) -> np.ndarray:
    """(n, n) bool: the robot's footprint at the bottom of the image, the lowest rows of a
    straight ribbon of its width from the base; the bottom row's middle half when that
    ribbon is not in view (a camera that sees no ground ahead)."""
    ribbon = project_trajectory(camera, T_base_cam, arc_poses(0.0, SEED_LENGTH_M), footprint).ribbon
    seeds = _to_square(ribbon, n)
    rows = np.nonzero(seeds.any(axis=1))[0]
    if len(rows) == 0:
        seeds[-1, n // 4 : n - n // 4] = True
        return seeds
    seeds[: rows.max() - max(1, round(SEED_ROWS_FRAC * n)) + 1] = False
    return seeds


def reachable_cells(traversability: np.ndarray, threshold: float, seeds: np.ndarray) -> np.ndarray:
    """(N, N) bool: traversable cells (eroded 3 x 3) 4-connected to a traversable seed."""
    trav: np.ndarray = (traversability >= threshold).astype(np.uint8)
    trav = cv2.erode(trav, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    _, labels = cv2.connectedComponents(trav, connectivity=4)
    touching = np.unique(labels[seeds & (trav > 0)])
    return np.isin(labels, touching[touching > 0])


def choose_target(
    reachable: np.ndarray,
    ground_xy: np.ndarray,
    max_range_m: float,
    heading: tuple[float, float] = (1.0, 0.0),
    clear: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[int, int] | None:
    """The reachable cell furthest along ``heading`` (a unit vector in the base frame;
    default straight ahead) on the ground within ``max_range_m``, among the cells ahead
    of the robot (base x > 0). Ahead, not furthest in any direction: when an obstacle
    blocks the way, the furthest point is often far to one side, and steering there
    leaves the course; ``catviz drive`` passes the goal's direction, so a robot that
    has turned to pass an obstacle turns back towards the goal instead of driving on
    sideways. Among the cells within :data:`TARGET_TIE_FRAC` of the furthest (a far
    edge is a band of cells), the one at their median bearing: the middle of the far
    edge.

    ``clear``: given ground points (K, 2), which of them the robot can drive to in a
    straight line (:func:`clear_lines`). With it, the candidates are two per map column
    (:func:`_candidates`) and the furthest clear one wins; only when none is clear does
    the rule above apply.
    """
    x = ground_xy[..., 0]
    dist = np.hypot(x, ground_xy[..., 1])
    along = x * heading[0] + ground_xy[..., 1] * heading[1]
    ok = reachable & np.isfinite(dist) & (dist <= max_range_m) & (x > 0)
    if not ok.any():
        return None
    if clear is not None:
        rows, cols = _candidates(ok, along)
        good = clear(ground_xy[rows, cols])
        if good.any():
            ok = np.zeros_like(ok)
            ok[rows[good], cols[good]] = True
    far = along[ok].max()
    # the band of "as far" cells: within 2 % of the furthest's distance along heading
    near_far = ok & (along >= far - abs(far) * TARGET_TIE_FRAC)
    rows, cols = np.nonzero(near_far)
    bearing = np.arctan2(ground_xy[rows, cols, 1], ground_xy[rows, cols, 0])
    i = int(np.argmin(np.abs(bearing - np.median(bearing))))
    return int(rows[i]), int(cols[i])


def _candidates(ok: np.ndarray, along: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Target candidates (rows, cols), two per map column at most: its furthest ``ok``
    cell, and the top of the run of ``ok`` cells that starts at the image's bottom (the
    free ground before the first obstacle in that direction)."""
    n_rows, n_cols = ok.shape
    masked = np.where(ok, along, -np.inf)
    far_rows = masked.argmax(axis=0)
    far_cols = np.flatnonzero(np.isfinite(masked[far_rows, np.arange(n_cols)]))
    run = np.where((~ok[::-1]).any(axis=0), (~ok[::-1]).argmax(axis=0), n_rows)
    run_cols = np.flatnonzero(run > 0)
    rows = np.concatenate([far_rows[far_cols], n_rows - run[run_cols]])
    cols = np.concatenate([far_cols, run_cols])
    return rows, cols


def clear_lines(
    reachable: np.ndarray,
    camera: CameraModel,
    T_base_cam: np.ndarray,
    footprint: Footprint,
    targets: np.ndarray,
) -> np.ndarray:
    """(K,) bool: whether the straight drive from the robot to each ground target (K, 2),
    base frame, stays on ``reachable`` map cells: its centre line and both edges of the
    footprint widened by its safety buffer, every :data:`ARC_STEP_M`, wherever they are in
    view (a detour's first metres are often beside the view). Occluded ground
    projects onto what hides it, so a line behind an obstacle is not clear."""
    k = len(targets)
    length = float(np.hypot(targets[:, 0], targets[:, 1]).max(initial=0.0))
    s = np.linspace(0.0, 1.0, max(2, int(np.ceil(length / ARC_STEP_M)) + 1))
    norm = np.maximum(np.hypot(targets[:, 0], targets[:, 1]), 1e-9)
    side = np.stack([-targets[:, 1], targets[:, 0]], axis=1) / norm[:, None]  # left normal
    # the footprint and its safety buffer: the pursuit's arc bends away from the line
    across = np.array([-0.5, 0.0, 0.5]) * (footprint.width_m + 2 * footprint.safety_buffer_m)
    xy = (
        s[None, :, None, None] * targets[:, None, None, :]
        + across[None, None, :, None] * side[:, None, None, :]
    )  # (K, S, 3, 2)
    pts = np.concatenate([xy, np.full((*xy.shape[:3], 1), -footprint.ground_offset_m)], -1)
    cam = transform_points(inv_T(T_base_cam), pts.reshape(-1, 3))
    n = reachable.shape[0]
    bad = np.zeros(len(cam), bool)
    front = np.flatnonzero(cam[:, 2] > 0.1)
    uv = project_points(camera, cam[front])
    seen = in_image(camera, uv)
    cols = np.clip(((uv[seen, 0] + 0.5) * n / camera.width).astype(int), 0, n - 1)
    rows = np.clip(((uv[seen, 1] + 0.5) * n / camera.height).astype(int), 0, n - 1)
    bad[front[seen]] = ~reachable[rows, cols]
    return cast(np.ndarray, ~bad.reshape(k, -1).any(axis=1))


def arc_on_map(
    traversability: np.ndarray,
    threshold: float,
    camera: CameraModel,
    T_base_cam: np.ndarray,
    arc: np.ndarray,
    footprint: Footprint,
) -> tuple[np.ndarray, np.ndarray]:
    """Where each arc pose's ground point is in the image, (M, 2) pixels with NaN out of
    view, and which poses' footprints cross a map cell below ``threshold``, (M,) bool:
    pose i stands for the step to pose i + 1 and counts when any of
    :data:`ACROSS_SAMPLES` ground points across its width lands on such a cell in view
    (the last pose has no step: False)."""
    n = traversability.shape[0]
    m = len(arc)
    across = np.linspace(-footprint.width_m / 2, footprint.width_m / 2, ACROSS_SAMPLES)
    across = np.concatenate([[0.0], across])  # the centre first: the drawn line
    pts = arc[:, None, :3, 3] + across[None, :, None] * arc[:, None, :3, 1]
    pts[..., 2] -= footprint.ground_offset_m
    cam = transform_points(inv_T(T_base_cam), pts.reshape(-1, 3))
    uv = np.full((len(cam), 2), np.nan)
    front = cam[:, 2] > 0.1  # the distortion polynomial means nothing behind the lens
    uv_front = project_points(camera, cam[front])
    seen = in_image(camera, uv_front)
    idx = np.flatnonzero(front)[seen]
    uv[idx] = uv_front[seen]
    low = np.zeros(len(cam), bool)
    cols = np.clip(((uv[idx, 0] + 0.5) * n / camera.width).astype(int), 0, n - 1)
    rows = np.clip(((uv[idx, 1] + 0.5) * n / camera.height).astype(int), 0, n - 1)
    low[idx] = traversability[rows, cols] < threshold
    # (M, A) -> (M,): an array, not the scalar numpy's stubs also allow for
    crossing = cast(np.ndarray, low.reshape(m, len(across))[:, 1:].any(axis=1))
    crossing[-1] = False
    return uv.reshape(m, len(across), 2)[:, 0], crossing


def plan_on_map(
    traversability: np.ndarray,
    camera: CameraModel,
    T_base_cam: np.ndarray,
    depth: np.ndarray | None,
    limits: PlannerLimits,
    footprint: Footprint,
    max_range_m: float,
    heading: tuple[float, float] = (1.0, 0.0),
) -> Plan:
    """The greedy pure-pursuit plan of one profile on its map (see the module docstring).

    ``traversability``: (N, N) on the (T + 1) / 2 scale; ``T_base_cam``: the optical
    frame's pose in the base frame; ``depth``: (H, W) metres, NaN invalid, or None;
    ``max_range_m``: the furthest a target may be (the profile's horizon); ``heading``:
    the unit direction (base frame) along which "furthest" is measured, the goal's
    when there is one (:func:`choose_target`)."""
    n = traversability.shape[0]
    ground_z = -footprint.ground_offset_m
    reachable = reachable_cells(
        traversability, limits.threshold, seed_cells(camera, T_base_cam, footprint, n)
    )
    empty = np.zeros((camera.height, camera.width), bool)
    cell = None
    ground_xy = None
    if reachable.any():
        ground_xy = ground_points(camera, T_base_cam, depth, n, ground_z)
        clear = None
        if limits.clear_line:

            def clear(targets: np.ndarray) -> np.ndarray:
                return clear_lines(reachable, camera, T_base_cam, footprint, targets)

        cell = choose_target(reachable, ground_xy, max_range_m, heading, clear)
    if cell is None or ground_xy is None:
        note = (
            "no traversable ground at the robot's footprint"
            if not reachable.any()
            else f"nothing reachable on the ground within {max_range_m:g} m"
        )
        return Plan(
            reachable,
            None,
            None,
            None,
            0.0,
            arc_poses(0.0, 0.0),
            np.full((1, 2), np.nan),
            np.zeros(1, bool),
            empty,
            empty.copy(),
            float("nan"),
            0.0,
            note,
        )
    target = np.array([*ground_xy[cell], ground_z])
    arc = pursuit_path(target[:2], limits)
    kappa = pursuit_curvature(target[:2], limits)
    projected = project_trajectory(camera, T_base_cam, arc, footprint)
    covered = projected.ribbon
    low = _to_image(traversability < limits.threshold, camera)
    hazard = covered & low
    n_cov = int(covered.sum())
    share = float(hazard.sum()) / n_cov if n_cov else float("nan")
    u, v = camera_pixels(camera, n)
    arc_px, crossing = arc_on_map(
        traversability, limits.threshold, camera, T_base_cam, arc, footprint
    )
    steps = np.append(np.hypot(*np.diff(arc[:, :2, 3], axis=0).T), 0.0)
    return Plan(
        reachable,
        cell,
        np.array([u[cell], v[cell]]),
        target,
        kappa,
        arc,
        arc_px,
        crossing,
        covered,
        hazard,
        share,
        float(steps[crossing].sum()),
    )
