"""Viewer conventions that are easy to break silently."""

from __future__ import annotations

from catviz.viz import colors


def test_footprint_background_is_transparent():
    # Rerun colours class ids missing from an annotation context; id 0 must be listed.
    by_id = {i: c for i, _name, c in colors.FOOTPRINT_CLASSES}
    assert by_id[colors.FOOTPRINT_NONE][3] == 0
    assert all(c[3] > 0 for i, c in by_id.items() if i != colors.FOOTPRINT_NONE)


def test_footprint_image_layers():
    import numpy as np

    from catviz.geometry.trajectory import ProjectedTrajectory
    from catviz.viz.log import footprint_image

    shape = (4, 6)
    buffered = np.zeros(shape, bool)
    ribbon = np.zeros(shape, bool)
    occluded = np.zeros(shape, bool)
    buffered[:, 1:5] = True
    ribbon[:, 2:4] = True
    occluded[0, 0] = True  # occluded pixels lie outside the visible masks
    traj = ProjectedTrajectory(
        np.zeros((0, 3)),
        np.zeros((0, 2)),
        np.zeros(0, bool),
        np.zeros(0),
        ribbon,
        occluded,
        buffered,
        0,
    )
    seg = footprint_image(traj)
    assert seg[1].tolist() == [0, 1, 2, 2, 1, 0]
    assert seg[0, 0] == colors.FOOTPRINT_ID_OCCLUDED


def test_runs_split_a_path_by_occlusion():
    import numpy as np

    from catviz.viz.log import _runs

    pts = np.arange(16, dtype=float).reshape(8, 2)
    flags = np.array([0, 0, 1, 0, 1, 1, 1, 0], bool)
    visible = _runs(pts, flags, False)
    occluded = _runs(pts, flags, True)
    assert [r[:, 0].tolist() for r in visible] == [[0.0, 2.0]]  # single points are dropped
    assert [r[:, 0].tolist() for r in occluded] == [[8.0, 10.0, 12.0]]
    assert _runs(pts, np.zeros(8, bool), True) == []


def test_depth_colour_range_is_fixed_from_the_first_frame_unless_set():
    import numpy as np

    from catviz.viz.log import depth_display_max_m

    street = np.concatenate([np.linspace(3, 48, 90), np.full(10, 65.0)])  # 10 % sky
    assert depth_display_max_m(street.reshape(10, 10).astype(np.float32)) == 50.0
    room = np.full((4, 4), np.nan, np.float32)
    room[:2] = 7.2
    assert depth_display_max_m(room) == 10.0  # NaN pixels are left out
    assert depth_display_max_m(room, configured=3.0) == 3.0
    assert depth_display_max_m(None) == depth_display_max_m(np.full((2, 2), np.nan)) == 10.0
