"""Viewer conventions that are easy to break silently."""

from __future__ import annotations

from catviz.viz import colors


def test_footprint_background_is_transparent():
    # Rerun colours class ids missing from an annotation context; id 0 must be listed.
    by_id = {i: c for i, _name, c in colors.FOOTPRINT_CLASSES}
    assert by_id[colors.FOOTPRINT_NONE][3] == 0
    assert all(c[3] > 0 for i, c in by_id.items() if i != colors.FOOTPRINT_NONE)
