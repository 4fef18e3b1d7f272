"""The greedy pure-pursuit planner on constructed maps with a known answer.

The maps are drawn on the ground: every map cell is lifted to the ground plane of a
camera 0.5 m up, pitched 12 deg down, and its value set by where it lands. So the answer
(where the gap is, where the hazard is) is known in metres in the base frame."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from catviz.core.errors import CatvizError
from catviz.planner.pursuit import (
    advance,
    arc_poses,
    clear_lines,
    curvature_to,
    ground_points,
    plan_on_map,
    pursuit_path,
)
from catviz.profiles import DEFAULT_PROFILES_PATH, PlannerLimits, load_profiles
from tests.planner._rig import CAMERA, FOOTPRINT, LOW, T_BASE_CAM, N, ground_map

LIMITS = PlannerLimits(threshold=0.5, lookahead_m=2.0, speed_mps=1.0, min_turn_radius_m=0.5)


def plan(m: np.ndarray, depth=None):
    return plan_on_map(m, CAMERA, T_BASE_CAM, depth, LIMITS, FOOTPRINT, max_range_m=8.0)


def y_at(arc: np.ndarray, x: float) -> float:
    """The arc's lateral offset where it crosses ``x`` (it runs forward)."""
    xs, ys = arc[:, 0, 3], arc[:, 1, 3]
    assert np.all(np.diff(xs) > 0)
    return float(np.interp(x, xs, ys))


def test_ground_points_of_flat_ground_match_the_ray_and_depth_lifts():
    xy = ground_points(CAMERA, T_BASE_CAM, None, N, 0.0)
    # the bottom-centre cell looks down at about 0.5 / tan(12 + 31 deg) ahead of the lens
    x0, y0 = xy[-1, N // 2]
    assert 0.5 < x0 < 0.9 and abs(y0) < 0.02
    # the top rows look above the horizon: no ground
    assert np.isnan(xy[0]).all()
    # depth of the same flat ground gives the same points
    rows, cols = np.mgrid[0:240, 0:320].astype(float)
    ray = np.stack([(cols - 160) / 200, (rows - 120) / 200, np.ones_like(cols)], -1)
    ray_base = ray @ T_BASE_CAM[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -T_BASE_CAM[2, 3] / ray_base[..., 2]
    depth = np.where(s > 0, s, np.nan).astype(np.float32)
    lifted = ground_points(CAMERA, T_BASE_CAM, depth, N, 0.0)
    # nearest-pixel depth: grazing far ground moves by a pixel row's metres
    ok = np.isfinite(xy[..., 0]) & (np.hypot(xy[..., 0], xy[..., 1]) < 8)
    np.testing.assert_allclose(lifted[ok], xy[ok], rtol=0.03, atol=0.03)


def test_wall_with_a_gap_target_beyond_the_gap_and_the_arc_passes_through_it():
    def blocked(x, y):
        wall = (x > 3.0) & (x < 3.4) & (np.abs(y - 0.8) > 0.9)  # gap: y in [-0.1, 1.7]
        corridor_walls = (x >= 3.4) & (np.abs(y - 0.8) > 0.9)
        return wall | corridor_walls | (x > 7.0)

    p = plan(ground_map(blocked))
    assert p.note == ""
    tx, ty = p.target_base[:2]
    assert 5.5 < tx < 7.0 and -0.1 < ty < 1.7, "the target is beyond the gap"
    # the footprint (0.25 m either side) clears both posts of the gap at the wall
    for x in (3.0, 3.2, 3.4):
        assert -0.1 + 0.25 <= y_at(p.arc_base, x) <= 1.7 - 0.25
    assert p.hazard_share < 0.02 and p.hazard_length_m == 0.0
    assert p.curvature > 0, "the gap is to the left"
    assert np.linalg.norm(p.arc_base[-1, :2, 3] - p.target_base[:2]) < 0.1


def patch_ahead(x, y):
    """Side walls at |y| > 1.2 m and a masked patch 2 to 3 m ahead across |y| < 0.7 m."""
    return (np.abs(y) > 1.2) | ((x > 2.0) & (x < 3.0) & (np.abs(y) < 0.7))


def test_hazard_between_the_robot_and_a_distant_target_is_reported():
    # the paper's rule (clear_line false): the furthest reachable point, whatever lies
    # on the straight way there
    p = plan_on_map(
        ground_map(patch_ahead),
        CAMERA,
        T_BASE_CAM,
        None,
        replace(LIMITS, clear_line=False),
        FOOTPRINT,
        max_range_m=8.0,
    )
    assert p.target_base is not None and p.target_base[0] > 6.0, "the target is far ahead"
    assert abs(p.target_base[1]) < 0.3
    # greedy: the straight pursuit cuts through the masked patch, 2 to 3 m ahead (near
    # ground fills most of the footprint's pixels, so that metre is a few % of them)
    assert p.hazard_share > 0.03
    assert 0.8 <= p.hazard_length_m <= 1.3
    assert p.hazard.any() and p.hazard.sum() < p.footprint.sum()
    # the flagged pixels lie on the patch: lift them to the ground
    rows, cols = np.nonzero(p.hazard)
    xy = ground_points(CAMERA, T_BASE_CAM, None, N, 0.0)
    cells = xy[(rows * N // 240), (cols * N // 320)]
    assert np.mean((cells[:, 0] > 1.8) & (cells[:, 0] < 3.2)) > 0.9


def test_nothing_traversable_at_the_footprint_is_no_plan_with_a_reason():
    p = plan(np.full((N, N), LOW))
    assert p.target_base is None and p.target_cell is None
    assert "footprint" in p.note
    assert np.isnan(p.hazard_share) and np.isnan(p.target_distance_m)


def test_a_region_cut_off_from_the_robot_is_not_a_target():
    # a near strip blocks the way: the far open ground is visible but not reachable
    def blocked(x, y):
        return (x > 1.5) & (x < 2.0) | ((x >= 2.0) & (x < 2.5) & (np.abs(y) < 10))

    p = plan(ground_map(blocked))
    assert p.target_base is not None and p.target_base[0] < 1.6
    far = ground_points(CAMERA, T_BASE_CAM, None, N, 0.0)[..., 0] > 2.6
    assert not (p.reachable & far).any()


def test_arc_geometry_is_a_circle_of_the_given_curvature():
    kappa = 0.4
    T = arc_poses(kappa, 3.0)
    xy = T[:, :2, 3]
    # every pose 1/kappa from the centre (0, 1/kappa), heading = kappa * arc length
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1] - 1 / kappa), 1 / kappa, atol=1e-9)
    s = 3.0
    np.testing.assert_allclose(
        xy[-1], [np.sin(kappa * s) / kappa, (1 - np.cos(kappa * s)) / kappa], atol=1e-9
    )
    yaw = np.arctan2(T[-1, 1, 0], T[-1, 0, 0])
    assert yaw == pytest.approx(kappa * s)
    # composing two advances is one advance of the summed length
    np.testing.assert_allclose(
        advance(kappa, 1.0) @ advance(kappa, 2.0), advance(kappa, 3.0), atol=1e-9
    )


def test_pure_pursuit_curvature_passes_the_arc_through_the_goal_point():
    for goal in ([2.0, 0.5], [1.0, -1.5], [3.0, 0.0]):
        kappa = curvature_to(np.array(goal), PlannerLimits(min_turn_radius_m=0.01))
        # the formula 2 y / L^2 (Coulter 1992): the circle through the origin, tangent to
        # x, through the goal
        assert kappa == pytest.approx(2 * goal[1] / (goal[0] ** 2 + goal[1] ** 2))
        if kappa:
            centre = np.array([0.0, 1 / kappa])
            assert np.hypot(*(np.array(goal) - centre)) == pytest.approx(abs(1 / kappa))
    # the turning limit caps it
    assert curvature_to(np.array([0.1, 0.5]), LIMITS) == pytest.approx(1 / 0.5)
    assert curvature_to(np.array([0.1, -0.5]), LIMITS) == pytest.approx(-1 / 0.5)


def test_pursuit_path_converges_onto_the_line_and_ends_at_the_target():
    target = np.array([6.0, 2.0])
    path = pursuit_path(target, LIMITS)
    assert np.hypot(*(path[-1, :2, 3] - target)) < 0.1
    # it starts heading +x, so it lags the line at first, then joins it
    u = target / np.hypot(*target)
    off = np.abs(path[:, 0, 3] * u[1] - path[:, 1, 3] * u[0])
    assert off[len(off) // 2 :].max() < 0.15
    # steps of ARC_STEP_M of arc length: their chords are a hair shorter on the bends
    steps = np.hypot(*np.diff(path[:, :2, 3], axis=0).T)
    np.testing.assert_allclose(steps, 0.1, atol=1e-5)


def test_profiles_planner_limits_are_read_and_checked(tmp_path):
    profiles = load_profiles()
    assert profiles["atv"].planner.min_turn_radius_m > profiles["legged"].planner.min_turn_radius_m
    text = tmp_path / "p.toml"
    base = DEFAULT_PROFILES_PATH.read_text()
    text.write_text(base.replace("lookahead_m = 2.0", "lookahead_m = -1", 1))
    with pytest.raises(CatvizError, match=r"lookahead_m = -1 must be finite and in \(0, 10000\]"):
        load_profiles(text)
    text.write_text(base.replace("lookahead_m = 2.0", "look_ahead = 2.0", 1))
    with pytest.raises(CatvizError, match="unknown key"):
        load_profiles(text)


def test_clear_line_passes_over_targets_behind_a_masked_patch():
    m = ground_map(patch_ahead)
    p = plan(m)  # clear_line: the default
    assert p.target_base is not None
    tx, ty = p.target_base[:2]
    # not behind the patch: short of it, or beside it in a side corridor
    assert tx < 2.0 or (abs(ty) > 0.7 and tx < 3.0)
    # the pursuit's arc bends off the straight line: at most one arc step grazes a
    # masked cell, against the metre the paper's rule drives across the patch
    assert p.hazard_length_m <= 0.1 + 1e-6
    # and the lines themselves: straight ahead to 6 m crosses the patch, to 1.5 m not;
    # a line that runs into the side wall is not clear either
    targets = np.array([[6.0, 0.0], [1.5, 0.0], [4.0, 2.0]])
    assert clear_lines(p.reachable, CAMERA, T_BASE_CAM, FOOTPRINT, targets).tolist() == [
        False,
        True,
        False,
    ]


def test_goal_heading_picks_the_target_furthest_towards_the_goal():
    # open ground: straight ahead the furthest point is ahead; with the goal to the
    # left (heading 45 deg left), the target moves left of the centre line
    m = ground_map(lambda x, y: x > 6.0)
    ahead = plan(m)
    left = plan_on_map(
        m, CAMERA, T_BASE_CAM, None, LIMITS, FOOTPRINT, 8.0, heading=(0.7071, 0.7071)
    )
    assert abs(ahead.target_base[1]) < 0.3
    assert left.target_base[1] > 1.0
