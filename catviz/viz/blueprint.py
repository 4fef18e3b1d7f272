"""The default viewer layout, built in one function."""

from __future__ import annotations

import rerun.blueprint as rrb

from catviz.viz import paths


def replay_blueprint(ground_truth_entities: list[str] | None = None) -> rrb.Blueprint:
    """Camera with the projected path, depth and ground truth on the left; 3D, health, log right."""
    camera_view = rrb.Spatial2DView(
        name="Camera + future path",
        origin=paths.CAMERA,
        contents=["$origin/rgb", "$origin/trajectory/**"],
    )
    depth_view = rrb.Spatial2DView(name="Depth", origin=paths.CAMERA, contents=["$origin/depth"])
    lower: list = [depth_view]
    for entity in ground_truth_entities or []:
        lower.append(
            rrb.Spatial2DView(name=entity.removeprefix(f"{paths.GROUND_TRUTH}/"), origin=entity)
        )
    left = rrb.Vertical(
        camera_view,
        rrb.Tabs(*lower, name="Depth and ground truth") if len(lower) > 1 else depth_view,
        row_shares=[3, 2],
    )
    right = rrb.Vertical(
        rrb.Spatial3DView(
            name="3D",
            origin="/",
            contents=[f"{paths.WORLD}/**", f"{paths.CAMERA}/**",
                      f"- {paths.CAMERA_TRAJECTORY}/**"],
        ),
        rrb.TimeSeriesView(name="Health", origin="health"),
        rrb.TextLogView(name="Log", origin=paths.LOG),
        row_shares=[3, 2, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]), collapse_panels=True)
