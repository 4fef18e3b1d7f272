"""A minimal analytic RGB-D recording: a robot driving straight over flat ground.

Small and exact, for tests and the I/O benchmark (catworld, in :mod:`catviz.synth`, is
the realistic one). The camera looks straight ahead (optical z = base x) at
``camera_height_m`` above the ground, so the depth of ground pixels is known in closed
form: a pixel in row v below the horizon sees the ground at z = fy * h / (v - cy).
An optional wall across part of the view, ``wall_distance_m`` ahead of the camera,
occludes the path behind it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from catviz.geometry.transforms import R_BODY_OPTICAL, make_T
from catviz.io.writer import BagWriter, Storage

START_NS = 1_700_000_000 * 1_000_000_000  # a plausible wall-clock epoch for stamps


@dataclass(frozen=True)
class FlatWorld:
    """Parameters of the flat-ground recording (metres, seconds, pixels)."""

    width: int = 320
    height: int = 240
    fx: float = 250.0
    camera_height_m: float = 0.5
    camera_forward_m: float = 0.2
    speed_mps: float = 1.0
    rate_hz: float = 10.0
    odom_rate_hz: float = 50.0
    wall_distance_m: float | None = None  # wall in the left half of the image, camera frame
    max_range_m: float = 20.0

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.width / 2], [0, self.fx, self.height / 2], [0, 0, 1]])

    @property
    def T_base_cam(self) -> np.ndarray:
        return make_T(R_BODY_OPTICAL, np.array([self.camera_forward_m, 0.0, self.camera_height_m]))

    def T_odom_base(self, t_s: float) -> np.ndarray:
        return make_T(np.eye(3), np.array([self.speed_mps * t_s, 0.0, 0.0]))

    def depth(self) -> np.ndarray:
        """Analytic depth (H, W) float32 metres, NaN above the horizon / beyond range."""
        v = np.arange(self.height, dtype=np.float64)[:, None] + 0.5
        with np.errstate(divide="ignore"):
            below = v - self.height / 2
            z = np.where(below > 0, self.fx * self.camera_height_m / below, np.inf)
        z = np.broadcast_to(z, (self.height, self.width)).astype(np.float32).copy()
        if self.wall_distance_m is not None:
            left = np.s_[:, : self.width // 2]
            z[left] = np.minimum(z[left], self.wall_distance_m)
        z[z > self.max_range_m] = np.nan
        return z

    def rgb(self, i: int) -> np.ndarray:
        """A textured colour image that changes per frame (so JPEG sizes are realistic)."""
        rng = np.random.default_rng(i)
        img = np.empty((self.height, self.width, 3), np.uint8)
        img[: self.height // 2] = (135, 190, 235)
        img[self.height // 2 :] = (110, 140, 90)
        noise = rng.integers(0, 40, (self.height // 4, self.width // 4, 3), dtype=np.uint8)
        img = cv2.add(img, cv2.resize(noise, (self.width, self.height)))
        if self.wall_distance_m is not None:
            img[:, : self.width // 2] = (180, 80, 70)
        return img


def write_flat_bag(
    path: Path,
    storage: Storage = "mcap",
    n_frames: int = 20,
    world: FlatWorld | None = None,
    color: str = "jpeg",
    depth: str = "16UC1",
    with_camera_info: bool = True,
    pose: str = "odom",
    tf_camera: bool = True,
) -> FlatWorld:
    """Write the recording. Returns the world so tests can compute expected values.

    ``color``: "jpeg", "png" (CompressedImage) or an Image encoding (rgb8, bgr8, ...).
    ``depth``: "16UC1", "32FC1", "compressed16" or "none".
    ``pose``: "odom" (nav_msgs/Odometry), "pose" (PoseStamped), "tf" (odom→base_link on /tf).
    """
    w = world or FlatWorld()
    dt_ns = int(1e9 / w.rate_hz)
    odom_dt_ns = int(1e9 / w.odom_rate_hz)
    duration_ns = n_frames * dt_ns
    with BagWriter(Path(path), storage) as bag:
        if tf_camera:
            bag.write(
                "/tf_static",
                START_NS,
                bag.tf([(START_NS, "base_link", "camera_color_optical_frame", w.T_base_cam)]),
            )
        if with_camera_info:
            bag.write(
                "/camera/color/camera_info",
                START_NS,
                bag.camera_info(START_NS, "camera_color_optical_frame", w.K, w.width, w.height),
            )
        # Poses cover the images plus the look-ahead horizon.
        for t in range(START_NS, START_NS + duration_ns + int(8e9), odom_dt_ns):
            T = w.T_odom_base((t - START_NS) / 1e9)
            if pose == "odom":
                bag.write("/odom", t, bag.odometry(t, "odom", "base_link", T))
            elif pose == "pose":
                bag.write("/pose", t, bag.pose_stamped(t, "odom", T))
            elif pose == "tf":
                bag.write("/tf", t, bag.tf([(t, "odom", "base_link", T)]))
        d = w.depth()
        for i in range(n_frames):
            t = START_NS + i * dt_ns
            rgb = w.rgb(i)
            if color in ("jpeg", "png"):
                ok, buf = cv2.imencode(
                    f".{'jpg' if color == 'jpeg' else 'png'}", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
                )
                assert ok
                bag.write(
                    "/camera/color/image_raw/compressed",
                    t,
                    bag.compressed(t, "camera_color_optical_frame", buf.tobytes(), color),
                )
            else:
                arr = rgb if color == "rgb8" else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
                bag.write(
                    "/camera/color/image_raw",
                    t,
                    bag.image(t, "camera_color_optical_frame", arr, color),
                )
            if depth == "16UC1":
                mm = np.nan_to_num(d * 1000.0, nan=0.0).astype(np.uint16)
                bag.write(
                    "/camera/aligned_depth_to_color/image_raw",
                    t,
                    bag.image(t, "camera_color_optical_frame", mm, "16UC1"),
                )
            elif depth == "32FC1":
                bag.write(
                    "/camera/aligned_depth_to_color/image_raw",
                    t,
                    bag.image(t, "camera_color_optical_frame", d, "32FC1"),
                )
            elif depth == "compressed16":
                mm = np.nan_to_num(d * 1000.0, nan=0.0).astype(np.uint16)
                ok, buf = cv2.imencode(".png", mm)
                header = np.array([(0, 0.0, 0.0)], dtype="<i4,<f4,<f4").tobytes()
                bag.write(
                    "/camera/aligned_depth_to_color/image_raw/compressedDepth",
                    t,
                    bag.compressed(
                        t,
                        "camera_color_optical_frame",
                        header + buf.tobytes(),
                        "16UC1; compressedDepth png",
                    ),
                )
    return w
