"""``catviz drive --rrd``: the trials of several profiles seen from above, in one Rerun
recording, to compare the routes they take from the same start.

The view is the scene's grid from above, 1 pixel per :data:`PX_M` metres, +x (the course)
to the right and +y up: the terrain classes, each profile's ground-truth untraversable
cells (a layer per profile, in its colour), the goal line, and per control step (timeline
``frame``, and ``time`` in seconds) each profile's driven path so far, its plan and its
position. The file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from catviz.core.paths import check_output_file
from catviz.profiles import RobotProfile
from catviz.synth.groundtruth import traversable_cells
from catviz.synth.scenes import Scene
from catviz.viz import paths
from catviz.viz.colors import ROUTE_GOAL, ROUTE_PALETTE, SEMANTIC_CLASSES

PX_M = 0.025  # metres per pixel of the view from above (the scene's own cells)
BEHIND_M = 4.0  # the view starts this far behind the course's start (x = 0)
BEYOND_M = 2.0  # and ends this far past the goal line
HALF_WIDTH_M = 4.5  # and covers y in [-4.5, 4.5]
TERRAIN_ORDER, UNTRAVERSABLE_ORDER = -20.0, -10.0  # draw order: the terrain lowest
APP_ID = "catviz"


class RoutesView:
    """A recording of drives from above; :meth:`step` per control step, then :meth:`close`.
    The view covers the course: x from :data:`BEHIND_M` behind its start to
    :data:`BEYOND_M` past the goal line, y within :data:`HALF_WIDTH_M` (inside the
    scene)."""

    def __init__(self, out: Path, scene: Scene, profiles: list[RobotProfile], goal_x: float):
        self.final = check_output_file(Path(out), "--rrd")
        self.tmp = self.final.with_name(f".{self.final.name}.partial-{os.getpid()}")
        self.scene = scene
        ny, nx = scene.shape
        self.x_min = max(scene.x0, -BEHIND_M)
        self.x_max = min(scene.x0 + (nx - 1) * scene.res, goal_x + BEYOND_M)
        self.y_min = max(scene.y0, -HALF_WIDTH_M)
        self.y_max = min(scene.y0 + (ny - 1) * scene.res, HALF_WIDTH_M)
        self.colors = {
            p.name: ROUTE_PALETTE[i % len(ROUTE_PALETTE)] for i, p in enumerate(profiles)
        }
        self.driven: dict[str, list[tuple[float, float]]] = {p.name: [] for p in profiles}
        self.rec = rr.RecordingStream(APP_ID, recording_id=f"drive-{scene.name}-{scene.seed}")
        self.rec.save(self.tmp, default_blueprint=_blueprint())
        self._log_static(profiles, goal_x)

    def px(self, xy: np.ndarray) -> np.ndarray:
        """Odom (x, y) metres (K, 2) -> pixels (u, v) of the view."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x_min) / PX_M, (self.y_max - xy[:, 1]) / PX_M], 1)

    def _grid(self, values: np.ndarray) -> np.ndarray:
        """A scene-grid array resampled to the view (nearest cell, +y up)."""
        xs = self.x_min + np.arange(round((self.x_max - self.x_min) / PX_M) + 1) * PX_M
        ys = self.y_max - np.arange(round((self.y_max - self.y_min) / PX_M) + 1) * PX_M
        iy, ix = self.scene.cell_of(*np.meshgrid(xs, ys))
        return values[iy, ix]

    def _log_static(self, profiles: list[RobotProfile], goal_x: float) -> None:
        rec = self.rec
        rec.log(
            paths.ROUTES_TERRAIN,
            rr.AnnotationContext(
                [rr.AnnotationInfo(id=i, label=n, color=c) for i, n, c in SEMANTIC_CLASSES]
            ),
            static=True,
        )
        rec.log(
            paths.ROUTES_TERRAIN,
            rr.SegmentationImage(self._grid(self.scene.classes), draw_order=TERRAIN_ORDER),
            static=True,
        )
        for p in profiles:
            entity = paths.route_entity(p.name, "untraversable")
            color = self.colors[p.name]
            rec.log(
                entity,
                rr.AnnotationContext(
                    [
                        rr.AnnotationInfo(id=0, label="traversable", color=(0, 0, 0, 0)),
                        rr.AnnotationInfo(
                            id=1, label=f"{p.name}: untraversable", color=(*color[:3], 110)
                        ),
                    ]
                ),
                static=True,
            )
            blocked = ~self._grid(traversable_cells(self.scene, p))
            rec.log(
                entity,
                rr.SegmentationImage(blocked.astype(np.uint8), draw_order=UNTRAVERSABLE_ORDER),
                static=True,
            )
        line = self.px(np.array([[goal_x, self.y_min], [goal_x, self.y_max]]))
        rec.log(
            paths.ROUTES_GOAL,
            rr.LineStrips2D([line], colors=[ROUTE_GOAL], labels=["goal"]),
            static=True,
        )

    def step(
        self,
        profile: str,
        step: int,
        t_s: float,
        pose: tuple[float, float, float],
        plan_world: np.ndarray,
    ) -> None:
        """Log one control step of ``profile``: its pose (x, y, yaw in odom) and its plan
        (world poses (M, 4, 4))."""
        rec, color = self.rec, self.colors[profile]
        rec.set_time(paths.TIMELINE_FRAME, sequence=step)
        rec.set_time(paths.TIMELINE_TIME, duration=t_s)
        self.driven[profile].append((pose[0], pose[1]))
        rec.log(
            paths.route_entity(profile, "driven"),
            rr.LineStrips2D(
                [self.px(np.array(self.driven[profile]))],
                colors=[color],
                radii=[2.5],
            ),
        )
        rec.log(
            paths.route_entity(profile, "plan"),
            rr.LineStrips2D(
                [self.px(plan_world[:, :2, 3])], colors=[(*color[:3], 160)], radii=[1.2]
            ),
        )
        rec.log(
            paths.route_entity(profile, "robot"),
            rr.Points2D(
                self.px(np.array([pose[:2]])), colors=[color], radii=[6.0], labels=[profile]
            ),
        )

    def close(self) -> Path:
        """Finish the file and move it into place; returns its path."""
        self.rec.flush(timeout_sec=30.0)
        self.rec.disconnect()
        os.replace(self.tmp, self.final)
        return self.final


def _blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Spatial2DView(name="Drives from above", origin=paths.ROUTES),
        collapse_panels=True,
    )
