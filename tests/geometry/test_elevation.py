"""Step and slope from depth on analytic terrains: a 10 cm kerb and a 20 degree ramp,
ray-cast exactly for a camera 0.5 m up and pitched 20 degrees down."""

from __future__ import annotations

import numpy as np

from catviz.geometry.camera import CameraModel
from catviz.geometry.elevation import pixel_geometry
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T, rpy_to_matrix

W, H = 320, 240
K = np.array([[200.0, 0, 160.0], [0, 200.0, 120.0], [0, 0, 1.0]])
CAMERA = CameraModel(K, np.zeros(5), W, H, "plumb_bob", "cam")
T_WORLD_CAM = make_T(rpy_to_matrix(0.0, np.radians(20.0), 0.0) @ R_BODY_OPTICAL, [0, 0, 0.5])


def _rays() -> tuple[np.ndarray, np.ndarray]:
    """Camera centre (3,) and per-pixel world ray (H, W, 3) scaled so that t = depth."""
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    r_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    return T_WORLD_CAM[:3, 3], r_cam @ T_WORLD_CAM[:3, :3].T


def kerb_depth(at_x: float = 3.0, rise: float = 0.10) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) of flat ground with a ``rise`` kerb at x = ``at_x``, and each pixel's
    world x (NaN: sky)."""
    c, d = _rays()
    with np.errstate(divide="ignore", invalid="ignore"):
        t_low = (0.0 - c[2]) / d[..., 2]
        t_face = (at_x - c[0]) / d[..., 0]
        z_face = c[2] + t_face * d[..., 2]
        t_high = (rise - c[2]) / d[..., 2]
    x_low = c[0] + t_low * d[..., 0]
    t = np.where(x_low < at_x, t_low, np.where(z_face <= rise, t_face, t_high))
    t = np.where(d[..., 2] < 0, t, np.nan).astype(np.float32)
    return t, c[0] + t * d[..., 0]


def ramp_depth(start_x: float = 1.0, deg: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth of flat ground that turns into a ``deg`` ramp at x = ``start_x``."""
    c, d = _rays()
    g = np.tan(np.radians(deg))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_low = (0.0 - c[2]) / d[..., 2]
        # on the ramp z = g (x - start_x): c_z + t d_z = g (c_x + t d_x - start_x)
        t_ramp = (g * (c[0] - start_x) - c[2]) / (d[..., 2] - g * d[..., 0])
    x_low = c[0] + t_low * d[..., 0]
    t = np.where((d[..., 2] < 0) & (x_low < start_x), t_low, t_ramp)
    t = np.where(t > 0, t, np.nan).astype(np.float32)
    return t, c[0] + t * d[..., 0]


def test_a_kerb_is_a_step_for_a_wheeled_robot_and_none_for_a_legged_one():
    depth, x = kerb_depth()
    geo = pixel_geometry(CAMERA, depth, T_WORLD_CAM, [0.5])
    with np.errstate(invalid="ignore"):
        flat = (x > 0.8) & (x < 2.6)
        edge = (x > 2.95) & (x < 3.05)
    assert flat.sum() > 1000 and edge.sum() > 50
    assert np.nanmax(geo.step_m[flat]) < 0.02  # flat ground: no step at all
    assert np.nanmin(geo.step_m[edge]) > 0.08  # the 10 cm riser, measured
    wheeled = geo.exceeds(0.05, 15.0, 0.5)  # the wheeled profile's limits
    legged = geo.exceeds(0.25, 35.0, 0.5)
    assert wheeled[edge].all() and not wheeled[flat].any()
    assert not legged[flat | edge].any()


def test_a_ramp_has_its_slope_and_no_step():
    depth, x = ramp_depth(deg=20.0)
    geo = pixel_geometry(CAMERA, depth, T_WORLD_CAM, [0.45, 1.3])
    with np.errstate(invalid="ignore"):
        on_ramp = (x > 1.8) & (x < 3.5)
        before = (x > 0.5) & (x < 0.6)
    assert on_ramp.sum() > 1000
    slope = geo.slope_deg[0.45]
    assert abs(float(np.nanmedian(slope[on_ramp])) - 20.0) < 0.5
    assert float(np.nanmax(slope[before])) < 3.0
    # a window as wide as an ATV averages in the edges of what was seen: it reads flatter
    wide = float(np.nanmedian(geo.slope_deg[1.3][on_ramp]))
    assert 15.0 < wide < 20.5
    assert float(np.nanmedian(geo.step_m[on_ramp])) < 0.03  # a smooth slope is no step
    # the differential (10 degrees) may not drive up it; the legged robot (35) may
    assert geo.exceeds(0.03, 10.0, 0.45)[on_ramp].mean() > 0.9
    assert not geo.exceeds(0.25, 35.0, 1.3)[on_ramp].any()


def test_pixels_without_depth_or_beyond_the_range_have_no_verdict():
    depth, x = kerb_depth()
    depth[:, : W // 2] = np.nan  # the left half: no depth
    geo = pixel_geometry(CAMERA, depth, T_WORLD_CAM, [0.5])
    assert np.isnan(geo.step_m[:, : W // 2]).all()
    assert not geo.exceeds(0.0, 0.0, 0.5)[:, : W // 2].any()  # unknown is never "too rough"
    with np.errstate(invalid="ignore"):
        far = x > 9.0  # beyond the grid's 8 m reach
    assert far.any() and np.isnan(geo.step_m[far]).all()
    empty = pixel_geometry(CAMERA, np.full((H, W), np.nan, np.float32), T_WORLD_CAM, [0.5])
    assert np.isnan(empty.step_m).all() and np.isnan(empty.slope_deg[0.5]).all()


def test_a_camera_facing_a_wall_sees_one_column_of_cells_and_gets_its_step():
    level = make_T(R_BODY_OPTICAL, [0, 0, 0.5])  # looking along +x, not pitched
    depth = np.full((H, W), 1.0, np.float32)  # a wall 1 m ahead: x = 1 for every pixel
    depth[:, : W // 2] = np.nan  # half of it out of sight
    geo = pixel_geometry(CAMERA, depth, level, [0.5])
    seen = np.isfinite(depth)
    assert np.all(geo.step_m[seen] > 0.5)  # a wall is one tall step
    assert np.isnan(geo.step_m[~seen]).all()
