"""The default viewer layout, built in one function."""

from __future__ import annotations

import rerun.blueprint as rrb

from catviz.viz import paths


def _spine_views(ground_truth_entities: list[str]) -> tuple[rrb.Container, rrb.Container]:
    """The camera/depth/ground-truth column and the 3D/health/log column."""
    camera_view = rrb.Spatial2DView(
        name="Camera + future path",
        origin=paths.CAMERA,
        contents=["$origin/rgb", "$origin/trajectory/**"],
    )
    depth_view = rrb.Spatial2DView(name="Depth", origin=paths.CAMERA, contents=["$origin/depth"])
    lower: list = [depth_view]
    for entity in ground_truth_entities:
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
            contents=[f"{paths.WORLD}/**", f"{paths.CAMERA}/**", f"- {paths.CAMERA_TRAJECTORY}/**"],
        ),
        rrb.TimeSeriesView(
            name="Health",
            origin="health",
            contents=["$origin/**", "- $origin/labels/**", f"- {paths.HEALTH_PLAN}/**"],
        ),
        rrb.TextLogView(name="Log", origin=paths.LOG),
        row_shares=[3, 2, 1],
    )
    return left, right


def _labels_row(with_ground_truth: bool) -> rrb.Container:
    """The label over the RGB, the ground truth beside it, and the label health."""
    views: list[rrb.Container | rrb.View] = [
        rrb.Spatial2DView(
            name="label (green), proposal (orange), path",
            origin=paths.LABELS,
            contents=["$origin/rgb", "$origin/proposal", "$origin/mask", "$origin/trajectory/**"],
        )
    ]
    if with_ground_truth:
        views.append(
            rrb.Spatial2DView(
                name="ground truth (blue)",
                origin=paths.LABELS,
                contents=["$origin/rgb", "$origin/ground_truth"],
            )
        )
    views.append(
        rrb.Vertical(
            rrb.TimeSeriesView(name="label health", origin="health/labels"),
            rrb.TextLogView(name="flagged frames", origin=paths.LOG),
        )
    )
    return rrb.Horizontal(*views, name="labels")


def replay_blueprint(
    ground_truth_entities: list[str] | None = None,
    model_profiles: list[str] | None = None,
    labels: bool = False,
    metrics: bool = False,
    plan: bool = False,
) -> rrb.Blueprint:
    """The default layout.

    Without a model: camera with the projected path, depth and ground truth on the left;
    3D, health and log on the right. With a model: the profiles' traversability side by
    side over the same RGB on top, the semantic map and the difference beside them, and
    the spine's views in tabs below, all on one timeline. With ``plan`` each profile's
    view also shows its plan (arc and target), and a tab plots the plans' health.
    """
    left, right = _spine_views(ground_truth_entities or [])
    if labels and not model_profiles:
        return rrb.Blueprint(
            rrb.Vertical(
                _labels_row(bool(ground_truth_entities)),
                rrb.Horizontal(left, right, column_shares=[3, 2]),
                row_shares=[1, 1],
            ),
            collapse_panels=True,
        )
    if not model_profiles:
        return rrb.Blueprint(
            rrb.Horizontal(left, right, column_shares=[3, 2]), collapse_panels=True
        )
    profile_views = [
        rrb.Spatial2DView(
            name=f"{name}: traversability",
            origin=paths.profile_root(name),
            contents=[
                "$origin/rgb",
                "$origin/traversability",
                "$origin/trajectory/**",
                *(["$origin/plan/**"] if plan else []),
            ],
        )
        for name in model_profiles
    ]
    # Each map's view is rooted at its parent, so the map's static scale (model square ->
    # camera image) applies and it shows with the camera's aspect ratio.
    side = [
        rrb.Spatial2DView(
            name="semantic classes", origin=paths.SEMANTIC, contents=[paths.SEMANTIC_CLASSES]
        )
    ]
    side += [
        rrb.Spatial2DView(name=f"{a} − {b}", origin=paths.COMPARE, contents=[paths.compare(a, b)])
        for a, b in paths.compare_pairs(model_profiles)
    ]
    modulated = [
        rrb.Spatial2DView(
            name=f"{name}: modulated",
            origin=paths.profile_root(name),
            contents=[paths.profile_modulated(name)],
        )
        for name in model_profiles
    ]
    top = rrb.Horizontal(*profile_views, rrb.Vertical(*side), name="profiles")
    bottom = rrb.Tabs(
        rrb.Horizontal(left, right, name="camera, depth, 3D"),
        *([_labels_row(bool(ground_truth_entities))] if labels else []),
        rrb.Horizontal(*modulated, name="modulated maps"),
        *([rrb.TimeSeriesView(name="path metrics", origin=paths.METRICS_PATH)] if metrics else []),
        *(
            [rrb.TimeSeriesView(name="plans: hazard and target distance", origin=paths.HEALTH_PLAN)]
            if plan
            else []
        ),
        rrb.TimeSeriesView(name="stage timings (ms)", origin=paths.METRICS_TIMING),
    )
    return rrb.Blueprint(rrb.Vertical(top, bottom, row_shares=[3, 2]), collapse_panels=True)
