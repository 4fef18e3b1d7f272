"""The camera rig both planner test files plan with: a 320x240 pinhole 0.5 m above the
base, pitched 12 degrees down, and a 0.5 m robot (the maps are N x N, model-square)."""

import numpy as np

from catviz.geometry.camera import CameraModel
from catviz.geometry.trajectory import Footprint
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T, rpy_to_matrix
from catviz.planner.pursuit import ground_points

N = 224
CAMERA = CameraModel(
    np.array([[200.0, 0, 160], [0, 200.0, 120], [0, 0, 1]]),
    np.zeros(0),
    320,
    240,
    "plumb_bob",
    "camera_optical",
)
T_BASE_CAM = make_T(
    rpy_to_matrix(0.0, np.radians(12.0), 0.0) @ R_BODY_OPTICAL, np.array([0.2, 0.0, 0.5])
)
FOOTPRINT = Footprint(width_m=0.5, safety_buffer_m=0.1)
HIGH, LOW = 0.9, 0.1  # a traversable and an obstacle score on the (T + 1) / 2 scale


def ground_map(blocked) -> np.ndarray:
    """A map that is LOW where ``blocked(x, y)`` (base-frame metres, on the ground) or off
    the ground (the sky), HIGH elsewhere."""
    xy = ground_points(CAMERA, T_BASE_CAM, None, N, 0.0)
    x, y = xy[..., 0], xy[..., 1]
    with np.errstate(invalid="ignore"):
        low = np.isnan(x) | blocked(x, y)
    return np.where(low, LOW, HIGH)
