"""The paired-path planner on tiny grids with known shortest routes, and the Embodiment
AUROC on its paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catviz.eval.paired_paths import (
    PlannedPaths,
    PlannerConfig,
    cell_grid,
    common_goal,
    embodiment_metrics,
    footprint_mask,
    footprint_widths_px,
    plan_paired_paths,
    shortest_paths,
    start_cells,
)

# 7 x 7 cells, row 0 at the top. Row 3 is a wall with a gap at column 0; its columns 2-4
# are stairs: the legged robot climbs them, the wheeled one must take the gap.
FREE = np.ones((7, 7), bool)
WALL = np.zeros((7, 7), bool)
WALL[3, 1:] = True
STAIRS = np.zeros((7, 7), bool)
STAIRS[3, 2:5] = True
WHEELED = FREE & ~WALL
LEGGED = FREE & ~(WALL & ~STAIRS)
ONE_CELL = PlannerConfig(cell_px=1)


def test_cells_and_start_band():
    m = np.zeros((8, 8), bool)
    m[:4, :4] = True
    m[4:, 4:6] = True  # half of each bottom-right cell
    np.testing.assert_array_equal(cell_grid(m, 4, 0.5), [[True, False], [False, True]])
    np.testing.assert_array_equal(cell_grid(m, 4, 0.6), [[True, False], [False, False]])
    assert start_cells(WHEELED, 0.3, 0.1).tolist() == [[6, 2], [6, 3], [6, 4]]


def test_shortest_routes_around_the_wall_and_over_the_stairs():
    plan = plan_paired_paths({"wheeled": WHEELED, "legged": LEGGED}, 1.0, ONE_CELL)
    assert isinstance(plan, PlannedPaths)
    assert plan.goal == (0, 3)  # top row, centre column
    # legged: straight up column 3, over the stairs
    assert plan.cells["legged"].tolist() == [[r, 3] for r in range(6, -1, -1)]
    assert plan.lengths["legged"] == pytest.approx(6.0)
    # wheeled: two diagonals to (4, 0), through the gap (no corner cutting past the
    # wall), then a side step and two diagonals to the goal: 4√2 + 3
    assert plan.lengths["wheeled"] == pytest.approx(4 * math.sqrt(2) + 3)
    wheeled = plan.cells["wheeled"].tolist()
    assert (
        wheeled[0] == [6, 2]
        and [4, 0] in wheeled
        and [3, 0] in wheeled
        and [2, 0] in wheeled
        and wheeled[-1] == [0, 3]
    )
    assert not any(WALL[r, c] for r, c in wheeled)
    # the footprint masks follow the cells (width 1 px = one cell here)
    assert plan.masks["legged"][3, 3] and not plan.masks["wheeled"][3, 3]
    assert plan.masks["wheeled"][3, 0] and not plan.masks["legged"][3, 0]


def test_distances_are_octile_and_unreachable_is_inf():
    grid = np.ones((3, 3), bool)
    grid[1, 1] = False
    dist, _ = shortest_paths(grid, np.array([[2, 0]]))
    assert dist[0, 2] == pytest.approx(4.0)  # round the centre, no corner cutting
    assert math.isinf(dist[1, 1])
    assert common_goal([dist], min_rise_rows=1) == (0, 1)  # top row, nearest the centre
    assert common_goal([dist], min_rise_rows=3) is None


def test_frames_without_a_pair_of_routes_say_why():
    low = np.zeros((7, 7), bool)
    low[5:] = True  # the wheeled robot can go nowhere ahead
    why = plan_paired_paths({"wheeled": low, "legged": LEGGED}, 1.0, ONE_CELL)
    assert why == "no common goal ahead reachable by every profile"
    blocked = WHEELED.copy()
    blocked[6, 1:6] = False
    why = plan_paired_paths({"wheeled": blocked, "legged": LEGGED}, 1.0, ONE_CELL)
    assert why == "no traversable start at the bottom centre for wheeled"


def test_planned_paths_in_pixels_and_their_embodiment_auroc():
    """The same scene at 4 px per cell: footprints clipped to each profile's mask."""
    w_px, l_px = (np.kron(m, np.ones((4, 4), bool)) for m in (WHEELED, LEGGED))
    plan = plan_paired_paths({"wheeled": w_px, "legged": l_px}, 3.0, PlannerConfig())
    assert isinstance(plan, PlannedPaths) and plan.goal == (0, 3)
    w, g = plan.masks["wheeled"], plan.masks["legged"]
    assert not (w & ~w_px).any() and not (g & ~l_px).any()  # clipped
    assert g[12:16, 12:16].any() and not w[12:16, 8:20].any()  # only legged on the stairs
    ramp = np.linspace(0.0, 1.0, w.size).reshape(w.shape)  # a profile-blind map
    perfect = {"wheeled": w_px.astype(float), "legged": l_px.astype(float)}
    m = embodiment_metrics(
        {"constant_map": {"wheeled": ramp, "legged": ramp}, "truth": perfect}, plan.masks, "pp"
    )
    assert m["pp/constant_map/emb_mean"] == pytest.approx(0.5)
    assert m["pp/constant_map/emb_w"] + m["pp/constant_map/emb_l"] == pytest.approx(1.0)
    assert m["pp/constant_map/contrast"] == 0.5  # T_l − T_w = 0: all ties
    assert m["pp/truth/emb_w"] > 0.5  # the wheeled truth is 0 on the stairs
    assert m["pp/truth/contrast"] > 0.5  # T_l − T_w = 1 on the stairs, 0 elsewhere


def test_footprint_width_follows_depth():
    depth = np.full((20, 20), 2.0, np.float32)
    depth[:10] = 4.0
    depth[5, 5] = np.nan
    pts = np.array([[5.0, 15.0], [5.0, 5.0], [5.0, 2.0]])
    w = footprint_widths_px(pts, depth, fx_px=20.0, width_m=0.8, fallback_px=3.0)
    np.testing.assert_allclose(w, [8.0, 6.0, 4.0])  # 20 * 0.8 / 2, interpolated, / 4
    assert footprint_widths_px(pts, None, 20.0, 0.8, 5.0).tolist() == [5.0] * 3
    mask = footprint_mask(np.array([[2.0, 10.0], [17.0, 10.0]]), 5.0, (20, 20))
    assert mask[8:13, 5].all() and not mask[6, 5] and not mask[14, 5]
