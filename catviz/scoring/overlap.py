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


class SemanticScores:
    """Pixel accuracy and mean IoU of predicted class maps against ground truth, summed
    over frames. Pixels whose ground truth is not one of the ``num_classes`` (sky, person)
    are left out of both; the mean IoU is over the classes that occur (union > 0)."""

    def __init__(self, num_classes: int) -> None:
        self.num_classes = num_classes
        self.inter = np.zeros(num_classes)
        self.union = np.zeros(num_classes)
        self.correct = self.total = 0

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        """One frame (or a batch): integer class maps of the same shape."""
        pred, gt = np.asarray(pred), np.asarray(gt)
        valid = gt < self.num_classes
        self.correct += int(np.count_nonzero(pred[valid] == gt[valid]))
        self.total += int(np.count_nonzero(valid))
        for c in range(self.num_classes):
            p, g = (pred == c) & valid, gt == c
            self.inter[c] += np.count_nonzero(p & g)
            self.union[c] += np.count_nonzero(p | g)

    @property
    def pixel_acc(self) -> float:
        return self.correct / max(self.total, 1)

    @property
    def miou(self) -> float:
        seen = self.union > 0
        return float(np.mean(self.inter[seen] / self.union[seen])) if seen.any() else float("nan")
