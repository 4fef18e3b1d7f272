"""Temporal propagation of a mask with dense optical flow (OpenCV DIS).

Flow convention: ``flow[v, u] = (du, dv)`` in pixels maps a pixel (u, v) of the *source*
image to (u + du, v + dv) in the *target* image. To carry a mask from the previous frame
to the current one the flow is taken from current to previous (backward) and the mask is
sampled there (``cv2.remap``), so every current pixel gets exactly one value and the
warped mask has no holes.

The forward-backward consistency of the two flows is the classic backend's confidence
(see :func:`fb_consistency`): where the scene is tracked correctly, going back and
forth lands on the starting pixel; a cut, a wrong frame or heavy occlusion breaks that.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# DIS presets: ULTRAFAST (0), FAST (1), MEDIUM (2). MEDIUM follows 320x240 catworld
# motion well at ~10 ms a flow on this CPU; FAST drifts on the low-texture gravel.
DEFAULT_PRESET = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM
# A round trip is consistent when it returns within max(FB_ABS_PX, FB_REL * |flow|).
FB_ABS_PX = 1.5
FB_REL = 0.1


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey, the input of the flow."""
    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def dense_flow(
    src_gray: np.ndarray, dst_gray: np.ndarray, preset: int = DEFAULT_PRESET
) -> np.ndarray:
    """Flow (H, W, 2) float32 pixels from ``src`` to ``dst`` (both (H, W) uint8)."""
    # cv2's stubs omit DISOpticalFlow_create (they list DISOpticalFlow.create)
    dis = cv2.DISOpticalFlow_create(preset)  # type: ignore[attr-defined]
    return dis.calc(src_gray, dst_gray, None)


def _sample(img: np.ndarray, flow: np.ndarray, interpolation: int) -> np.ndarray:
    """img sampled at (u + du, v + dv) for every pixel (u, v) of the flow's grid."""
    h, w = flow.shape[:2]
    grid_u, grid_v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return cv2.remap(
        img,
        grid_u + flow[..., 0],
        grid_v + flow[..., 1],
        interpolation,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def warp_mask(mask: np.ndarray, flow_cur_to_prev: np.ndarray) -> np.ndarray:
    """Carry a previous-frame mask (H, W) bool to the current frame.

    ``flow_cur_to_prev`` is the flow from the current to the previous image. Pixels whose
    source falls outside the previous image become False (nothing known there).
    Bilinear sampling of the 0/1 mask then a 0.5 threshold keeps sub-pixel shifts exact.
    """
    warped = _sample(mask.astype(np.float32), flow_cur_to_prev, cv2.INTER_LINEAR)
    return warped >= 0.5


def fb_error(flow_cur_to_prev: np.ndarray, flow_prev_to_cur: np.ndarray) -> np.ndarray:
    """Round-trip error (H, W) pixels at each current pixel: |B(x) + F(x + B(x))|."""
    fwd_at = np.dstack(
        [
            _sample(
                np.ascontiguousarray(flow_prev_to_cur[..., k]), flow_cur_to_prev, cv2.INTER_LINEAR
            )
            for k in range(2)
        ]
    )
    return np.linalg.norm(flow_cur_to_prev + fwd_at, axis=-1)


def fb_consistent(flow_cur_to_prev: np.ndarray, flow_prev_to_cur: np.ndarray) -> np.ndarray:
    """(H, W) bool: the round trip returns within max(FB_ABS_PX, FB_REL * |flow|)."""
    err = fb_error(flow_cur_to_prev, flow_prev_to_cur)
    tol = np.maximum(FB_ABS_PX, FB_REL * np.linalg.norm(flow_cur_to_prev, axis=-1))
    return err <= tol


@dataclass
class Propagation:
    """The previous mask carried to the current frame, and how trustworthy the flow was.

    ``consistency`` is the share of the warped mask's pixels whose forward-backward round
    trip is consistent, in [0, 1] (1.0 when the warped mask is empty: nothing to judge).
    """

    mask: np.ndarray  # (H, W) bool, current frame
    consistency: float
    flow: np.ndarray  # (H, W, 2) current -> previous, pixels
    consistent: np.ndarray  # (H, W) bool


def propagate(
    prev_gray: np.ndarray, gray: np.ndarray, prev_mask: np.ndarray, preset: int = DEFAULT_PRESET
) -> Propagation:
    """Warp ``prev_mask`` (previous frame) onto the current frame ``gray``, with its score."""
    back = dense_flow(gray, prev_gray, preset)
    fwd = dense_flow(prev_gray, gray, preset)
    mask = warp_mask(prev_mask, back)
    ok = fb_consistent(back, fwd)
    n = int(mask.sum())
    consistency = 1.0 if n == 0 else float((ok & mask).sum()) / n
    return Propagation(mask=mask, consistency=consistency, flow=back, consistent=ok)
