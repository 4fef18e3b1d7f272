"""Projection, footprint ribbon and occlusion on analytic scenes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from catviz.geometry.camera import (
    CameraModel,
    MillimetreDepth,
    millimetres_to_metres,
    project_points,
)
from catviz.geometry.trajectory import Footprint, OcclusionTest, project_trajectory
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T

FX, FY, CX, CY = 200.0, 210.0, 160.0, 120.0
W, H = 320, 240
CAM_HEIGHT = 0.5


def camera(D=None) -> CameraModel:
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    return CameraModel(
        K, np.zeros(5) if D is None else np.asarray(D, float), W, H, "plumb_bob", "cam"
    )


def straight_path(x0: float, x1: float, n: int = 60) -> np.ndarray:
    """Base poses along +x on the ground (z = 0), facing +x."""
    return np.stack([make_T(np.eye(3), np.array([x, 0.0, 0.0])) for x in np.linspace(x0, x1, n)])


def T_world_cam() -> np.ndarray:
    """Camera at the origin, CAM_HEIGHT above the ground, looking along +x (level)."""
    return make_T(R_BODY_OPTICAL, np.array([0.0, 0.0, CAM_HEIGHT]))


def test_known_point_to_known_pixel():
    uv = project_points(camera(), np.array([[1.0, 0.5, 4.0]]))
    np.testing.assert_allclose(uv, [[FX * 0.25 + CX, FY * 0.125 + CY]])


def test_plumb_bob_distortion_by_hand():
    k1, k2, p1, p2 = -0.2, 0.05, 0.001, -0.002
    x, y = 0.3, -0.2
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    uv = project_points(camera([k1, k2, p1, p2, 0.0]), np.array([[x * 2.0, y * 2.0, 2.0]]))
    np.testing.assert_allclose(uv, [[FX * xd + CX, FY * yd + CY]], atol=1e-9)


def test_ground_point_lands_on_the_row_of_its_distance():
    traj = project_trajectory(camera(), T_world_cam(), straight_path(0.0, 8.0), Footprint(0.5, 0.1))
    # Ground at distance z is seen at row v = cy + fy * h / z.
    for z, u, v in zip(traj.path_depth, traj.path_px[:, 0], traj.path_px[:, 1], strict=True):
        assert abs(u - CX) < 1e-6
        assert abs(v - (CY + FY * CAM_HEIGHT / z)) < 1e-6


def test_ribbon_width_in_pixels_at_a_known_distance():
    width = 0.6
    traj = project_trajectory(
        camera(), T_world_cam(), straight_path(0.0, 10.0, 200), Footprint(width, 0.2)
    )
    for z in (2.0, 4.0):
        row = round(CY + FY * CAM_HEIGHT / z)
        z_row = FY * CAM_HEIGHT / (row + 0.5 - CY)  # pixel centres sit at row + 0.5
        px = traj.ribbon[row].sum()
        assert abs(px - FX * width / z_row) <= 2, (z, px, FX * width / z_row)
        wide = traj.buffered[row].sum()
        assert abs(wide - FX * (width + 0.4) / z_row) <= 2


def test_points_behind_the_camera_are_dropped():
    traj = project_trajectory(
        camera(), T_world_cam(), straight_path(-5.0, 5.0, 101), Footprint(0.5, 0.1)
    )
    assert traj.n_behind > 0
    assert np.all(traj.path_depth > 0)
    assert traj.ribbon.any()


def test_occlusion_by_a_nearer_obstacle():
    """A wall 3 m ahead in the left half hides the left part of the path beyond 3 m."""
    v = np.arange(H)[:, None] + 0.5
    with np.errstate(divide="ignore"):
        ground = np.where(v > CY, FY * CAM_HEIGHT / (v - CY), np.nan)
    depth = np.broadcast_to(ground, (H, W)).astype(np.float32).copy()
    depth[:, : int(CX) - 20] = np.minimum(depth[:, : int(CX) - 20], 3.0)
    # a path veering left so part of it runs behind the wall
    poses = np.stack(
        [make_T(np.eye(3), np.array([x, 0.15 * x, 0.0])) for x in np.linspace(0.5, 8.0, 80)]
    )
    traj = project_trajectory(
        camera(),
        T_world_cam(),
        poses,
        Footprint(0.5, 0.1),
        depth,
        OcclusionTest(tolerance_m=0.3, tolerance_rel=0.05),
    )
    occluded_z = traj.path_depth[traj.path_occluded]
    visible_z = traj.path_depth[~traj.path_occluded]
    assert len(occluded_z) > 0 and len(visible_z) > 0
    assert occluded_z.min() > 3.0  # nothing nearer than the wall is occluded
    assert traj.ribbon_occluded.any()
    assert not (traj.ribbon & traj.ribbon_occluded).any()
    # occluded ribbon pixels all lie in the wall's columns, visible ones in front of it
    cols = np.nonzero(traj.ribbon_occluded)[1]
    assert cols.max() < int(CX) - 20
    assert 0 < traj.visible_fraction < 1
    # without depth nothing is occluded
    plain = project_trajectory(camera(), T_world_cam(), poses, Footprint(0.5, 0.1), None)
    assert not plain.path_occluded.any() and not plain.ribbon_occluded.any()
    # the same depth recorded as 16UC1 millimetres (0 = no return), read lazily
    mm = np.nan_to_num(np.round(depth * 1000), nan=0).clip(0, 65535).astype(np.uint16)
    lazy = project_trajectory(
        camera(),
        T_world_cam(),
        poses,
        Footprint(0.5, 0.1),
        MillimetreDepth(mm),
        OcclusionTest(tolerance_m=0.3, tolerance_rel=0.05),
    )
    full = project_trajectory(
        camera(),
        T_world_cam(),
        poses,
        Footprint(0.5, 0.1),
        millimetres_to_metres(mm),
        OcclusionTest(tolerance_m=0.3, tolerance_rel=0.05),
    )
    for name in ("path_occluded", "ribbon", "ribbon_occluded", "buffered"):
        np.testing.assert_array_equal(getattr(lazy, name), getattr(full, name))
    assert lazy.ribbon_occluded.any()


def test_millimetre_depth_reads_as_metres_where_indexed():
    mm = np.array([[0, 1000, 2500], [65535, 1, 0]], np.uint16)
    lazy = MillimetreDepth(mm)
    want = np.array([[np.nan, 1.0, 2.5], [65.535, 0.001, np.nan]], np.float32)
    np.testing.assert_array_equal(lazy[:, :], want)
    np.testing.assert_array_equal(
        lazy[np.array([1, 0]), np.array([0, 2])], np.array([65.535, 2.5], np.float32)
    )
    assert lazy.shape == (2, 3) and lazy[(slice(0, 1), slice(1, 3))].dtype == np.float32


def test_buffered_mask_is_clipped_to_the_image():
    poses = np.stack([make_T(np.eye(3), np.array([x, 3.0, 0.0])) for x in np.linspace(1, 6, 40)])
    traj = project_trajectory(camera(), T_world_cam(), poses, Footprint(1.3, 0.5))
    assert traj.buffered.shape == (H, W)
    # the path runs off the left edge: the mask touches column 0 and no error is raised
    assert traj.buffered[:, 0].any()
    assert cv2.countNonZero(traj.buffered.astype(np.uint8)) < W * H


@pytest.mark.parametrize("offset", [(0.0, 30.0, 0.0), (0.0, 0.0, 30.0)], ids=["beside", "above"])
def test_path_entirely_outside_the_image_gives_empty_masks(offset):
    """Beside the camera (columns off the image) or far above it (rows off the image)."""
    poses = np.stack(
        [make_T(np.eye(3), np.array([x, 0.0, 0.0]) + offset) for x in np.linspace(-2, 3, 30)]
    )
    traj = project_trajectory(
        camera(), T_world_cam(), poses, Footprint(0.6, 0.2), np.full((H, W), 5.0, np.float32)
    )
    assert len(traj.path_px) == 0
    assert not traj.ribbon.any() and not traj.buffered.any() and not traj.ribbon_occluded.any()
    assert traj.visible_fraction == 1.0
