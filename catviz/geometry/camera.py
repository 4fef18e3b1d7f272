"""Pinhole projection with lens distortion, and depth back-projection.

Points are in the camera *optical* frame (x right, y down, z forward, metres). Images are
kept as recorded (distorted); projected points go through the camera's distortion model
(plumb_bob or rational_polynomial, via OpenCV) so that they land on the raw image. This
is the usual choice for overlays: undistorting every image would cost time per frame and
blur it, and the model would then see images unlike the ones it was trained on.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

MM_PER_M = 1000.0


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics of the colour camera (pixels), distortion and image size.

    ``distortion_model`` is the ROS name ("plumb_bob", "rational_polynomial", ...); ``D`` its
    coefficients in OpenCV order (k1, k2, p1, p2, k3, ...). ``frame_id`` is the optical frame.
    """

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    distortion_model: str
    frame_id: str

    @cached_property
    def has_distortion(self) -> bool:
        return bool(self.D.size) and bool(np.any(self.D != 0))

    def scaled_to(self, width: int, height: int) -> CameraModel:
        """The same camera for an image resized to width x height (a camera of unknown
        size, 0 x 0, takes that size unscaled)."""
        if self.width <= 0 or self.height <= 0:
            return CameraModel(
                self.K.copy(), self.D, width, height, self.distortion_model, self.frame_id
            )
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return CameraModel(K, self.D, width, height, self.distortion_model, self.frame_id)


def millimetres_to_metres(mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres (0 = invalid) to float32 metres, NaN invalid."""
    depth = mm.astype(np.float32)
    depth *= 1.0 / MM_PER_M
    depth[mm == 0] = np.nan  # integers: only 0 can be invalid
    return depth


class MillimetreDepth:
    """uint16 millimetre depth that reads as float32 metres (NaN invalid) where indexed.

    ``d[roi]`` and ``d[rows, cols]`` convert only what they select, so the trajectory's
    occlusion test needs no full-image conversion.
    """

    def __init__(self, mm: np.ndarray) -> None:
        self.mm = mm

    @property
    def shape(self) -> tuple[int, ...]:
        return self.mm.shape

    def __getitem__(self, key) -> np.ndarray:
        return millimetres_to_metres(np.asarray(self.mm[key]))


def project_points(camera: CameraModel, points_cam: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of points (N, 3) in front of the camera (z > 0).

    The caller removes points behind the camera first: the distortion polynomial is
    meaningless there.
    """
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros((0, 2))
    if not camera.has_distortion:
        uvw = pts @ camera.K.T
        return uvw[:, :2] / uvw[:, 2:3]
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), camera.K, camera.D)
    return uv.reshape(-1, 2)


def in_image(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    """Which pixel coordinates (N, 2) fall inside the image."""
    return (
        (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
    )


def depth_image_points(camera: CameraModel, depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32: the optical-frame point of every pixel of ``depth`` (H, W, metres
    along the optical axis at ``camera``'s size; NaN or 0 stays NaN or 0 in all three).
    Distortion is ignored, as in :func:`backproject_depth`."""
    h, w = depth.shape
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    u = np.arange(w, dtype=np.float32)[None, :]
    v = np.arange(h, dtype=np.float32)[:, None]
    z = depth.astype(np.float32)
    return np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)


def backproject_depth(
    camera: CameraModel, depth: np.ndarray, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """3D points (N, 3) in the optical frame of every ``stride``-th valid depth pixel.

    Returns the points and their (row, col) pixel indices (N, 2). Distortion is ignored
    here: the cloud is for viewing, and registered depth is already rectified by most drivers.
    """
    d = depth[::stride, ::stride]
    rows, cols = np.nonzero(np.isfinite(d))
    z = d[rows, cols]
    v = rows * stride
    u = cols * stride
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    pts = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1)
    return pts, np.stack([v, u], axis=1)
