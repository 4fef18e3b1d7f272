"""Positive masks for evaluation (paper Sec. IV-A), all widened by the safety buffer.

Three sources, named in every result so a reader knows what was compared:

- ``trajectory``: the recording robot's own future path over the horizon, projected
  with its footprint plus the safety buffer, depth-tested and clipped to the image
  (the same mask replay shows as ``trajectory/buffered``);
- ``gt``: catworld's per-profile ground-truth traversable mask
  (``/gt/traversable/<profile>``);
- ``traces``: NaviTrace-style human traces, pixel polylines per embodiment drawn
  with a width (:func:`catviz.eval.navitrace.trace_mask`).

For the embodiment metrics (Table III, Embodiment AUROC) every frame needs a wheeled
and a legged path in the same image. NaviTrace has both traces; on catworld the second
path is the OTHER robot's executed route through the same scene (the paired run,
``rocky-passage_wheeled`` for ``rocky-passage_legged``), projected into this frame from
the point of that route nearest to this robot, over that robot's horizon
(:func:`route_ahead`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from catviz.config import ReplayConfig
from catviz.geometry.trajectory import Footprint, ProjectedTrajectory, project_trajectory
from catviz.io.frame import Frame
from catviz.io.index import index_recording

PositiveSource = Literal["trajectory", "gt", "traces"]
POSITIVE_SOURCES: dict[str, str] = {
    "trajectory": "the recording robot's own future trajectory, footprint + safety buffer",
    "gt": "catworld's per-profile ground-truth traversable mask",
    "traces": "NaviTrace-style human traces per embodiment, widened by the safety buffer",
}
ROUTE_MAX_OFFSET_M = 3.0  # the other route must pass within this of the robot (xy)
ROUTE_STEP_S = 0.1  # the other route is sampled at 10 Hz


def to_square(mask: np.ndarray, size: int) -> np.ndarray:
    """(H, W) camera-image mask -> (size, size) bool in the model's squashed frame
    (nearest, like the images the model saw)."""
    m = np.ascontiguousarray(mask).astype(np.uint8)
    return cv2.resize(m, (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)


def load_route(path: Path, config: ReplayConfig | None = None) -> np.ndarray:
    """A recording's whole base path in its world frame: (N, 4, 4) T_world_base at
    ``ROUTE_STEP_S`` steps from its pose stream (empty when it has no poses)."""
    return index_recording(Path(path), config or ReplayConfig()).base_path(step_s=ROUTE_STEP_S)


def route_ahead(
    route: np.ndarray,
    T_world_base: np.ndarray,
    horizon_m: float,
    max_offset_m: float = ROUTE_MAX_OFFSET_M,
) -> np.ndarray | None:
    """The part of ``route`` (N, 4, 4) that starts at its point nearest to the robot
    (xy distance, metres) and runs ``horizon_m`` along it; None when the route never
    comes within ``max_offset_m`` of the robot."""
    if len(route) < 2:
        return None
    d = np.linalg.norm(route[:, :2, 3] - T_world_base[:2, 3], axis=1)
    i = int(np.argmin(d))
    if d[i] > max_offset_m:
        return None
    ahead = route[i:]
    step = np.linalg.norm(np.diff(ahead[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(step)])
    ahead = ahead[dist <= horizon_m]
    return ahead if len(ahead) >= 2 else None


def project_route(
    frame: Frame, route: np.ndarray, footprint: Footprint, horizon_m: float
) -> ProjectedTrajectory | None:
    """Another robot's ``route`` seen from this frame's camera (footprint ribbon and
    safety-buffered mask, depth-tested against this frame's depth); None when the frame
    has no pose or the route does not pass near."""
    T_world_cam = frame.T_world_cam
    if T_world_cam is None or frame.T_world_base is None:
        return None
    ahead = route_ahead(route, frame.T_world_base, horizon_m)
    if ahead is None:
        return None
    return project_trajectory(frame.camera, T_world_cam, ahead, footprint, frame.depth_lookup)


def route_mask(
    frame: Frame, route: np.ndarray, footprint: Footprint, horizon_m: float
) -> np.ndarray | None:
    """The safety-buffered mask (H, W) bool of :func:`project_route`, or None."""
    projected = project_route(frame, route, footprint, horizon_m)
    return None if projected is None else projected.buffered


def paired_run(path: Path, robot: str) -> Path | None:
    """The other robot's run of the same catworld scene next to ``path``
    (``<scene>_legged`` for ``<scene>_wheeled`` and back), or None."""
    other = {"wheeled": "legged", "legged": "wheeled"}.get(robot)
    stem, _, tail = path.name.rpartition("_")
    if other is None or tail.split(".")[0] != robot:
        return None
    for candidate in (path.with_name(f"{stem}_{other}"), path.with_name(f"{stem}_{other}.bag")):
        if candidate.exists():
            return candidate
    return None
