"""Topic names of catworld recordings (what a RealSense-style ROS 2 driver publishes).

Stream discovery in :mod:`catviz.io.discovery` finds colour, depth, camera_info and pose
topics in *any* bag by rules; these names are only what catviz itself writes, plus the
ground-truth topics that replay and eval look for.
"""

from __future__ import annotations

COLOR_TOPIC = "/camera/color/image_raw/compressed"  # sensor_msgs/CompressedImage, JPEG
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"  # sensor_msgs/Image, 16UC1 mm
CAMERA_INFO_TOPIC = "/camera/color/camera_info"  # sensor_msgs/CameraInfo
ODOM_TOPIC = "/odom"  # nav_msgs/Odometry, odom -> base_link
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"

GT_PREFIX = "/gt/"
GT_SEMANTIC_TOPIC = "/gt/semantic"  # sensor_msgs/Image mono8, class ids of catviz.core.terrain
GT_TRAVERSABLE_PREFIX = "/gt/traversable/"  # + profile name; sensor_msgs/Image mono8, 0/255
METADATA_TOPIC = "/catworld/metadata"  # std_msgs/String, JSON, published once at start

WORLD_FRAME = "odom"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera_color_optical_frame"


def gt_traversable_topic(profile: str) -> str:
    """Ground-truth traversable mask topic of one robot profile."""
    return f"{GT_TRAVERSABLE_PREFIX}{profile}"
