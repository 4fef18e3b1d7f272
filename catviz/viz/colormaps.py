"""Fixed colormaps: one for traversability in [0, 1], one diverging for differences.

Never per-frame min-max: a colour means the same value in every frame and every run,
so saturation stays visible. Traversability follows the paper: blue = traversable (1),
red = obstacle (0). Differences are centred on 0: blue where the first profile scores
higher, red where the second does, white where they agree.
"""

from __future__ import annotations

import cv2
import numpy as np


def _jet_reversed_lut() -> np.ndarray:
    """(256, 3) RGB: index 255 (traversable) is blue, index 0 (obstacle) red."""
    ramp = np.arange(256, dtype=np.uint8)[::-1].reshape(-1, 1)
    return cv2.cvtColor(cv2.applyColorMap(ramp, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)[:, 0]


def _diverging_lut() -> np.ndarray:
    """(255, 3) RGB: 0 → red, 127 → white, 254 → blue (index = 127 * (x + 1)).

    An odd length puts exactly 0 on the white entry.
    """
    t = np.linspace(-1.0, 1.0, 255)[:, None]
    red, white, blue = np.array([200, 30, 30]), np.array([255, 255, 255]), np.array([30, 60, 200])
    lut = np.where(t < 0, white + (red - white) * -t, white + (blue - white) * t)
    return np.round(lut).astype(np.uint8)


TRAVERSABILITY_LUT = _jet_reversed_lut()
DIVERGING_LUT = _diverging_lut()


def _apply(lut: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Look up (H, W) uint8 indices in a (256, 3) LUT with OpenCV (much faster than numpy)."""
    table = np.zeros((256, 1, 3), np.uint8)
    table[: len(lut), 0] = lut
    return cv2.LUT(cv2.cvtColor(idx, cv2.COLOR_GRAY2RGB), table)


def _to_index(values: np.ndarray, lo: float, scale: float) -> np.ndarray:
    """round((clip(v) - lo) * scale) as uint8; convertScaleAbs saturates to [0, 255]."""
    v = np.asarray(values, dtype=np.float32)
    return cv2.convertScaleAbs(np.maximum(v - np.float32(lo), 0), alpha=scale)


def traversability_rgb(values: np.ndarray) -> np.ndarray:
    """(H, W) values in [0, 1] (clipped) → (H, W, 3) uint8 on the fixed traversability map."""
    return _apply(TRAVERSABILITY_LUT, _to_index(values, 0.0, 255.0))


def difference_rgb(values: np.ndarray) -> np.ndarray:
    """(H, W) differences in [-1, 1] (clipped) → (H, W, 3) uint8, white at 0."""
    idx = np.minimum(_to_index(values, -1.0, 127.0), 254)
    return _apply(DIVERGING_LUT, idx)
