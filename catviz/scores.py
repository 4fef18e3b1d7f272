"""Mask scores shared by label health, the viewer and evaluation (one definition each)."""

from __future__ import annotations

import numpy as np


def mask_iou(a: np.ndarray, b: np.ndarray, *, empty: float) -> float:
    """Intersection over union of two bool masks of one shape. ``empty``: the score when
    both are empty, which each caller must choose: evaluation leaves it undefined (NaN,
    left out of means), label health counts two empty masks as agreeing (1.0)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = int(np.count_nonzero(a | b))
    return empty if union == 0 else int(np.count_nonzero(a & b)) / union
