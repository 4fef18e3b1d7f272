"""Health of a label per frame: the backend's confidence and temporal consistency.

Two numbers per frame (paper Sec. III-A):

- **confidence**: the backend's own score (SAM 2: its predicted IoU; classic: the
  forward-backward consistency of the optical flow over the propagated mask, see
  :mod:`catviz.labels.propagate`), in [0, 1];
- **temporal IoU**: IoU between the previous frame's mask carried onto this frame by
  optical flow and this frame's mask, in [0, 1].

A frame is *flagged* for human review when either falls below its threshold; the reason
names which and by how much. The labelling loop then starts a new proposal from the
frame's trajectory, so one bad frame does not poison the frames after it.

Defaults: ``min_confidence`` 0.6 and ``min_iou`` 0.75, set by hand on the training run
forest-trail_wheeled (confidence median 0.94, 5th percentile 0.22; IoU median 0.98, 5th
percentile 0.74), never on the held-out runs. A fresh proposal (first frame, after a
flag, or after a human mask) has neither number and is never flagged by them. A frame
whose trajectory seeds are empty is flagged ``no trajectory seeds``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catviz.scores import mask_iou

DEFAULT_MIN_CONFIDENCE = 0.6
DEFAULT_MIN_IOU = 0.75


@dataclass(frozen=True)
class HealthThresholds:
    """Flag a frame when confidence < min_confidence or temporal IoU < min_iou."""

    min_confidence: float = DEFAULT_MIN_CONFIDENCE
    min_iou: float = DEFAULT_MIN_IOU


@dataclass
class Health:
    """The verdict for one frame. None means "not measured" (fresh proposal)."""

    confidence: float | None
    iou: float | None
    flagged: bool
    reason: str | None


def temporal_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two (H, W) bool masks; 1.0 when both are empty (they agree)."""
    return mask_iou(a, b, empty=1.0)


def assess(confidence: float | None, iou: float | None, thresholds: HealthThresholds) -> Health:
    """Compare the two numbers with their thresholds; the reason lists every failure."""
    reasons = []
    if confidence is not None and confidence < thresholds.min_confidence:
        reasons.append(f"confidence {confidence:.2f} < {thresholds.min_confidence:.2f}")
    if iou is not None and iou < thresholds.min_iou:
        reasons.append(f"temporal IoU {iou:.2f} < {thresholds.min_iou:.2f}")
    return Health(confidence, iou, bool(reasons), "; ".join(reasons) or None)
