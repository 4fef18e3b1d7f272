"""The grid planner on constructed grids and maps with a known answer: fusion and memory,
the search round a wall through its gap, turning on the spot, backing out of a blocked
cell, the depth-edge filter that keeps an obstacle's value off the ground behind it, and
the geometry layer that masks a kerb the map calls free.

The maps of :func:`ground_map` are drawn on the ground (as in test_planner.py): every map
cell is lifted to the ground plane of a camera 0.5 m up, pitched 12 deg down."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catviz.planner.grid import (
    Goal,
    GridPlanner,
    GridSettings,
    LocalGrid,
    StepLimits,
    cost_grid,
    depth_edges,
)
from catviz.profiles import PlannerLimits
from tests.planner._rig import CAMERA, FOOTPRINT, HIGH, LOW, T_BASE_CAM, N, ground_map

LIMITS = PlannerLimits(threshold=0.5, lookahead_m=2.0, speed_mps=0.8, min_turn_radius_m=0.5)


def planner(goal_x: float = 6.0, steps: StepLimits | None = None, **settings) -> GridPlanner:
    return GridPlanner(
        CAMERA,
        T_BASE_CAM,
        LIMITS,
        FOOTPRINT,
        8.0,
        Goal((1.0, 0.0), goal_x),
        GridSettings(**settings),
        body_length_m=0.5,
        steps=steps,
    )


def paint(p: GridPlanner, blocked, value_free: float = HIGH) -> None:
    """Every cell of ``p``'s window seen now: LOW where ``blocked(x, y)`` (odom)."""
    g = p.grid
    rr, cc = np.mgrid[0 : g.n, 0 : g.n]
    xy = g.centres(rr, cc)
    g.value[:] = np.where(blocked(xy[..., 0], xy[..., 1]), LOW, value_free)
    g.seen_s[:] = 0.0


def test_fusion_averages_a_cell_blends_with_memory_and_forgets_after_it():
    g = LocalGrid(0.1, 21)
    g.centre_on(0.0, 0.0)
    g.fuse(np.array([[0.0, 0.0], [0.02, 0.01], [0.5, 0.5]]), np.array([0.2, 0.4, 1.0]), 0.0, 8, 0.5)
    r, c = g.cell_of(np.array([[0.0, 0.0], [0.5, 0.5]]))
    assert g.value[r[0], c[0]] == pytest.approx(0.3)  # the mean of its two points
    g.fuse(np.array([[0.0, 0.0]]), np.array([0.9]), 1.0, 8, 0.5)
    assert g.value[r[0], c[0]] == pytest.approx(0.6)  # blended with what it held
    g.forget(8.5, 8.0)  # (0.5, 0.5) was seen at 0 s, (0, 0) at 1 s
    assert np.isnan(g.value[r[1], c[1]]) and g.value[r[0], c[0]] == pytest.approx(0.6)
    g.fuse(np.array([[0.5, 0.5]]), np.array([0.1]), 9.0, 8, 0.5)
    assert g.value[r[1], c[1]] == pytest.approx(0.1)  # forgotten: replaced, not blended


def test_recentring_keeps_what_the_cells_hold_in_odom():
    g = LocalGrid(0.1, 21)
    g.centre_on(0.0, 0.0)
    g.fuse(np.array([[0.3, -0.4]]), np.array([0.25]), 0.0, 8, 0.5)
    g.centre_on(0.6, 0.2)
    r, c = g.cell_of(np.array([[0.3, -0.4]]))
    assert g.value[r[0], c[0]] == pytest.approx(0.25)
    assert np.isfinite(g.value).sum() == 1


def test_the_search_goes_round_a_wall_through_its_gap():
    p = planner(goal_x=6.0)
    p.command((0.0, 0.0, 0.0), 0.0)  # centres the window on the robot
    # a masked band across x in [2, 2.3] except a gap at y in [1.2, 2.4]
    paint(p, lambda x, y: (x >= 2.0) & (x <= 2.3) & ~((y >= 1.2) & (y <= 2.4)))
    plan = p.command((0.0, 0.0, 0.0), 0.0)
    assert plan.has_path and not plan.crossing
    xs, ys = plan.path_odom[:, 0], plan.path_odom[:, 1]
    assert xs[-1] >= 6.0 - 1e-9  # it ends in the goal
    at_wall = ys[(xs >= 2.0) & (xs <= 2.3)]
    # through the gap, the body's circumscribed radius (0.35 m) clear of its sides
    assert at_wall.min() >= 1.2 + 0.35 - 0.1 and at_wall.max() <= 2.4 - 0.35 + 0.1
    assert plan.command.v_mps == LIMITS.speed_mps and plan.command.omega_rps > 0  # left


def test_the_plan_keeps_its_side_of_a_wall_unless_the_other_is_clearly_cheaper():
    def gaps(x, y):  # a wall across x in [2, 2.3] with a gap either side of the robot
        return (x >= 2.0) & (x <= 2.3) & ~((np.abs(y) >= 1.2) & (np.abs(y) <= 2.4))

    def side(commit: float, shift_m: float) -> float:
        p = planner(goal_x=6.0, commit=commit)
        p.command((0.0, 0.0, 0.0), 0.0)
        paint(p, gaps)
        first = p.command((0.0, 0.0, 0.0), 0.0)
        s = float(np.sign(first.path_odom[:, 1].sum()))
        # a step toward the other gap: now that side is a little shorter
        plan = p.command((0.0, -s * shift_m, 0.0), 0.1)
        return s * float(np.sign(plan.path_odom[:, 1].sum()))

    assert side(0.0, 0.2) == -1  # without commitment the plan flips to the other gap
    assert side(0.25, 0.2) == 1  # with it the plan keeps its side
    assert side(0.25, 1.5) == -1  # unless the other side is clearly cheaper


def test_a_goal_behind_the_robot_is_a_turn_on_the_spot():
    p = planner(goal_x=3.0)
    plan = p.command((0.0, 0.0, math.pi), 0.0)  # facing away from the goal
    assert plan.turning_in_place
    assert plan.command.v_mps == 0.0
    assert abs(plan.command.omega_rps) == pytest.approx(math.radians(60.0))


def test_a_robot_just_short_of_the_goal_whose_cell_is_past_it_still_drives_on():
    p = planner(goal_x=0.08)
    p.command((0.06, 0.0, 0.0), 0.0)  # centres the window: the robot's cell is at x 0.1
    g = p.grid
    r, c = g.cell_of(np.array([[0.06, 0.0]]))
    assert g.centres(r, c)[0, 0] >= 0.08  # the cell's centre is in the goal, the robot not
    paint(p, lambda x, y: np.zeros_like(x, bool))
    plan = p.command((0.06, 0.0, 0.0), 0.0)
    assert plan.has_path and plan.command.v_mps > 0  # it drives into the goal


def test_walled_in_is_no_path_and_a_blocked_start_backs_out():
    p = planner(goal_x=6.0)
    p.command((0.0, 0.0, 0.0), 0.0)
    paint(p, lambda x, y: np.abs(np.hypot(x, y) - 1.5) < 0.1)  # a masked ring
    plan = p.command((0.0, 0.0, 0.0), 0.0)
    assert not plan.has_path and plan.command.v_mps == 0.0 and "no path" in plan.note
    # 0.2 m from a masked wall ahead: inside its blocked zone, but not walled in
    paint(p, lambda x, y: (x >= 0.2) & (x <= 0.4) & (np.abs(y) < 3))
    g = p.grid
    rows, cols = g.cell_of(np.array([[0.0, 0.0]]))
    start = (int(rows[0]), int(cols[0]))
    cost, blocked = cost_grid(g, 0.5, FOOTPRINT, 0.5, p.settings, start)
    assert blocked[start] and np.isfinite(cost[start])  # escape: costly, not blocked
    plan = p.command((0.0, 0.0, 0.0), 0.0)
    assert plan.has_path and plan.crossing
    x, y = plan.path_odom[:, 0], plan.path_odom[:, 1]
    assert x.max() >= 6.0  # round the wall's end, not through it
    assert not ((x > 0.2) & (x < 0.4) & (np.abs(y) < 3)).any()


def test_observe_puts_a_mapped_patch_where_it_is_on_the_ground():
    p = planner()
    m = ground_map(lambda x, y: (x > 3.0) & (x < 3.5) & (np.abs(y) < 0.5))
    # the robot at (1, 2) heading +y: base (x, y) = odom (1 - y_b, 2 + x_b)
    p.observe(m, None, (1.0, 2.0, math.pi / 2), 0.0)
    g = p.grid
    r, c = g.cell_of(np.array([[1.0, 5.25], [1.0, 4.0], [2.0, 5.25]]))
    assert g.value[r[0], c[0]] == pytest.approx(LOW)  # the patch, 3.25 m ahead
    assert g.value[r[1], c[1]] == pytest.approx(HIGH)  # free ground before it
    assert g.value[r[2], c[2]] == pytest.approx(HIGH)  # beside it


def flat_ground_depth(max_m: float) -> np.ndarray:
    """(H, W) depth (m along the optical axis) of the ground plane, NaN beyond ``max_m``."""
    v, u = np.mgrid[0 : CAMERA.height, 0 : CAMERA.width].astype(float)
    K = CAMERA.K
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    down = rays @ T_BASE_CAM[:3, :3].T  # base-frame directions of z = 1 rays
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(down[..., 2] < 0, -T_BASE_CAM[2, 3] / down[..., 2], np.nan)
    return np.where(s <= max_m, s, np.nan).astype(np.float32)


def test_depth_edges_flag_silhouettes_not_flat_ground():
    depth = flat_ground_depth(8.0)
    ok = np.isfinite(depth)
    inner = ok & np.roll(ok, 1, 0) & np.roll(ok, -1, 0)
    assert inner.sum() > 0.3 * depth.size
    assert not depth_edges(depth)[inner].any()  # flat ground out to 8 m is not an edge
    box = depth.copy()
    box[112:130, 100:140] = 1.0  # something standing 1 m away, before 2-3 m of ground
    edges = depth_edges(box)
    assert edges[111:113, 100:140].all() and edges[112:130, 99].all()
    assert not edges[114:128, 102:138].any()  # its inside is not


def kerb_ahead_depth(at_x: float, rise: float) -> np.ndarray:
    """(H, W) depth (m along the optical axis) of flat ground with a ``rise`` kerb across
    the way at base x = ``at_x``, ray-cast exactly; NaN where a ray meets nothing."""
    v, u = np.mgrid[0 : CAMERA.height, 0 : CAMERA.width].astype(float)
    K = CAMERA.K
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    d = rays @ T_BASE_CAM[:3, :3].T  # base-frame directions of z = 1 rays
    c = T_BASE_CAM[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_low = -c[2] / d[..., 2]
        t_face = (at_x - c[0]) / d[..., 0]
        t_high = (rise - c[2]) / d[..., 2]
    x_low = c[0] + t_low * d[..., 0]
    z_face = c[2] + t_face * d[..., 2]
    t = np.where((d[..., 2] < 0) & (x_low < at_x), t_low, np.where(z_face <= rise, t_face, t_high))
    return np.where((t > 0) & (t < 20), t, np.nan).astype(np.float32)


def test_the_geometry_layer_masks_a_kerb_the_map_calls_free_for_whom_it_is_too_high():
    depth = kerb_ahead_depth(3.0, 0.12)
    free = np.full((N, N), HIGH)  # a map that sees no kerb
    wheeled = StepLimits(max_step_m=0.05, max_slope_deg=15.0, window_m=0.5)
    legged = StepLimits(max_step_m=0.25, max_slope_deg=35.0, window_m=0.5)
    values = {}
    for name, steps in (("map alone", None), ("wheeled", wheeled), ("legged", legged)):
        p = planner(steps=steps)
        p.observe(free, depth, (0.0, 0.0, 0.0), 0.0)
        r, c = p.grid.cell_of(np.array([[3.05, 0.0], [2.0, 0.0], [4.0, 0.0], [3.05, 0.6]]))
        values[name] = p.grid.value[r, c]
    # the riser's cells: masked for the wheeled robot only; flat ground before and after
    # the kerb stays free for everyone
    assert values["wheeled"][0] < LIMITS.threshold and values["wheeled"][3] < LIMITS.threshold
    assert values["map alone"][0] == pytest.approx(HIGH)
    assert values["legged"][0] == pytest.approx(HIGH)
    for name in values:
        assert values[name][1] == pytest.approx(HIGH) and values[name][2] == pytest.approx(HIGH)
