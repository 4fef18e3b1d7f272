"""Pinhole projection with lens distortion, and depth back-projection.

Points are in the camera *optical* frame (x right, y down, z forward, metres). Images are
kept as recorded (distorted); projected points go through the camera's distortion model
(plumb_bob or rational_polynomial, via OpenCV) so that they land on the raw image. This
is the usual choice for overlays: undistorting every image would cost time per frame and
blur it, and the model would then see images unlike the ones it was trained on.
"""

from __future__ import annotations

import cv2
import numpy as np

from catviz.io.messages import CameraModel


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
