"""Entity paths: the one place that names them.

The pinhole camera sits at ``camera`` (a child of the root, like ``world``), so the 3D
view rooted at ``/`` shows its frustum moving with the robot, while 2D views rooted at
``camera`` show the image with its overlays.
"""

from __future__ import annotations

WORLD = "world"
WORLD_PATH_ALL = "world/trajectory/recorded"  # the whole recorded base path, static
WORLD_PATH_PAST = "world/trajectory/past"
WORLD_PATH_FUTURE = "world/trajectory/future"
WORLD_FOOTPRINT = "world/trajectory/footprint"
WORLD_ROBOT = "world/robot"
WORLD_POINTS = "world/points"

CAMERA = "camera"
CAMERA_RGB = "camera/rgb"
CAMERA_DEPTH = "camera/depth"
CAMERA_TRAJECTORY = "camera/trajectory"
CAMERA_PATH_VISIBLE = "camera/trajectory/path_visible"
CAMERA_PATH_OCCLUDED = "camera/trajectory/path_occluded"
CAMERA_FOOTPRINT = "camera/trajectory/footprint"  # SegmentationImage: visible/occluded/buffer

GROUND_TRUTH = "ground_truth"
GT_SEMANTIC = "ground_truth/semantic"
GT_TRAVERSABLE = "ground_truth/traversable"  # + "/<profile>"

HEALTH_DEPTH_OFFSET = "health/sync/depth_offset_ms"
HEALTH_TF_OK = "health/tf/pose_ok"
HEALTH_VISIBLE_FRACTION = "health/trajectory/visible_fraction"
HEALTH_FUTURE_LENGTH = "health/trajectory/future_length_m"

LOG = "log"

TIMELINE_FRAME = "frame"
TIMELINE_TIME = "time"


def gt_traversable(profile: str) -> str:
    return f"{GT_TRAVERSABLE}/{profile}"
