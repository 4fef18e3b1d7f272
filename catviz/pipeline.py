"""The one object that turns Frames into FrameResults.

Replay, label, train and eval are thin commands over it: each consumes the same
FrameResults, so nothing is computed twice and nothing in viz computes model outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.geometry.trajectory import (
    Footprint,
    OcclusionTest,
    ProjectedTrajectory,
    project_trajectory,
)
from catviz.io.frame import Frame
from catviz.planner.pursuit import Plan, plan_on_map
from catviz.profiles import RobotProfile


@dataclass
class ModelMaps:
    """The model's outputs for one frame at its square resolution (N x N, 224).

    The model saw the camera image squashed to N x N (not cropped or padded), so a map
    scaled by (W / N, H / N) lies exactly over the image: the viewer does that scaling
    (a static transform, :func:`catviz.viz.log.log_model_static`) instead of resizing
    every map here. Traversability is the display value (T + 1) / 2 in [0, 1].
    """

    semantic_classes: np.ndarray  # (N, N) uint8 argmax over the C prompts
    semantic_probs: np.ndarray  # (N, N, C) float32, sums to 1 per pixel
    suitability: dict[str, np.ndarray] = field(default_factory=dict)  # (N, N) in [0, 1]
    traversability: dict[str, np.ndarray] = field(default_factory=dict)  # (N, N) in [0, 1]
    timings_ms: dict[str, float] = field(default_factory=dict)


@dataclass
class FrameResult:
    """A frame with everything computed for it."""

    frame: Frame
    trajectory: ProjectedTrajectory | None  # None without a pose or camera extrinsic
    maps: ModelMaps | None = None
    # The future path with each model profile's own footprint (for the profile views).
    profile_trajectories: dict[str, ProjectedTrajectory | None] = field(default_factory=dict)
    # With planning on: each model profile's pure-pursuit plan on its own map (none for a
    # frame without the camera's pose in the base frame).
    plans: dict[str, Plan] = field(default_factory=dict)


def footprint_for(profile: RobotProfile, config: ReplayConfig) -> Footprint:
    """The profile's footprint with any config overrides applied."""
    t = config.trajectory
    return Footprint(
        width_m=t.footprint_width_m
        if t.footprint_width_m is not None
        else profile.footprint_width_m,
        safety_buffer_m=t.safety_buffer_m
        if t.safety_buffer_m is not None
        else profile.safety_buffer_m,
        ground_offset_m=t.ground_offset_m
        if t.ground_offset_m is not None
        else profile.ground_offset_m,
    )


class Pipeline:
    """Per-frame processing: the projected trajectory and, with a model, its maps.

    ``runner`` is a :class:`catviz.cat.inference.CATRunner` (or None for replay without a
    model); ``model_profiles`` the profiles it scores, all in one batched decoder pass;
    ``plan``: also plan each of them on its map (:mod:`catviz.planner`).
    """

    def __init__(
        self,
        config: ReplayConfig,
        profile: RobotProfile,
        runner=None,
        model_profiles: Sequence[RobotProfile] = (),
        plan: bool = False,
    ) -> None:
        self.config = config
        self.profile = profile
        self.footprint = footprint_for(profile, config)
        t = config.trajectory
        self.occlusion = OcclusionTest(t.occlusion_tolerance_m, t.occlusion_tolerance_rel, t.near_m)
        self.runner = runner
        self.model_profiles = list(model_profiles)
        self.model_footprints = {p.name: footprint_for(p, config) for p in self.model_profiles}
        self.plan = plan

    def _project(self, frame: Frame, footprint: Footprint) -> ProjectedTrajectory | None:
        T_world_cam = frame.T_world_cam
        if T_world_cam is None or frame.future_T_world_base is None:
            return None
        return project_trajectory(
            frame.camera,
            T_world_cam,
            frame.future_T_world_base,
            footprint,
            frame.depth_lookup,
            self.occlusion,
        )

    def process(self, frame: Frame) -> FrameResult:
        result = FrameResult(frame=frame, trajectory=self._project(frame, self.footprint))
        if self.runner is not None:
            result.maps = self._run_model(frame)
            for p in self.model_profiles:
                footprint = self.model_footprints[p.name]
                result.profile_trajectories[p.name] = (
                    result.trajectory
                    if footprint == self.footprint
                    else self._project(frame, footprint)
                )
            if self.plan and frame.T_base_cam is not None:
                result.plans = self._plans(frame, result.maps)
        return result

    def _plans(self, frame: Frame, maps: ModelMaps) -> dict[str, Plan]:
        T_base_cam = frame.T_base_cam
        if T_base_cam is None:  # process() plans only frames with a camera extrinsic
            raise CatvizError(f"frame {frame.index}: no camera extrinsic to plan with")
        return {
            p.name: plan_on_map(
                maps.traversability[p.name],
                frame.camera,
                T_base_cam,
                frame.depth,
                p.planner,
                self.model_footprints[p.name],
                p.horizon_m,
            )
            for p in self.model_profiles
        }

    def _run_model(self, frame: Frame) -> ModelMaps:
        depth = frame.depth
        if depth is None:  # the encoder treats NaN as "no depth"
            depth = np.full((frame.height, frame.width), np.nan, np.float32)
        out = self.runner(frame.rgb, depth, [p.name for p in self.model_profiles])
        return model_maps(out)


def model_maps(out) -> ModelMaps:
    """The runner's maps (a ``FrameMaps``) as the viewer shows them (square, N x N)."""
    maps = ModelMaps(
        semantic_classes=np.argmax(out.semantic, axis=-1).astype(np.uint8),
        semantic_probs=out.semantic,
        timings_ms=dict(out.timings_ms),
    )
    for name, scores in out.traversability.items():
        maps.suitability[name] = out.suitability[name]
        maps.traversability[name] = (scores + 1.0) / 2.0
    return maps
