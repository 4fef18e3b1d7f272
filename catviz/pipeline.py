"""The one object that turns Frames into FrameResults.

Replay, label, train and eval are thin commands over it: each consumes the same
FrameResults, so nothing is computed twice and nothing in viz computes model outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

from catviz.config import ReplayConfig
from catviz.geometry.trajectory import (
    Footprint,
    OcclusionTest,
    ProjectedTrajectory,
    project_trajectory,
)
from catviz.io.sync import Frame
from catviz.profiles import RobotProfile


@dataclass
class FrameResult:
    """A frame with everything computed for it."""

    frame: Frame
    trajectory: ProjectedTrajectory | None  # None without a pose or camera extrinsic


def footprint_for(profile: RobotProfile, config: ReplayConfig) -> Footprint:
    """The profile's footprint with any config overrides applied."""
    t = config.trajectory
    return Footprint(
        width_m=t.footprint_width_m if t.footprint_width_m is not None
        else profile.footprint_width_m,
        safety_buffer_m=t.safety_buffer_m if t.safety_buffer_m is not None
        else profile.safety_buffer_m,
        ground_offset_m=t.ground_offset_m if t.ground_offset_m is not None
        else profile.ground_offset_m,
    )


class Pipeline:
    """Per-frame processing: the projected trajectory (the model stages join here)."""

    def __init__(self, config: ReplayConfig, profile: RobotProfile) -> None:
        self.config = config
        self.profile = profile
        self.footprint = footprint_for(profile, config)
        t = config.trajectory
        self.occlusion = OcclusionTest(t.occlusion_tolerance_m, t.occlusion_tolerance_rel,
                                       t.near_m)

    def process(self, frame: Frame) -> FrameResult:
        traj = None
        T_world_cam = frame.T_world_cam
        if T_world_cam is not None and frame.future_T_world_base is not None:
            traj = project_trajectory(frame.camera, T_world_cam, frame.future_T_world_base,
                                      self.footprint, frame.depth, self.occlusion)
        return FrameResult(frame=frame, trajectory=traj)
