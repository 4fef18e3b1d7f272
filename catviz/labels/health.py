"""Health of a label per frame: the backend's confidence and temporal consistency.

Two numbers per tracked frame (paper Sec. III-A):

- **confidence**: the backend's own score (SAM 2: its predicted IoU; classic: the
  forward-backward consistency of the optical flow over the propagated mask, see
  :mod:`catviz.labels.propagate`), in [0, 1];
- **temporal IoU**: IoU between the previous frame's mask carried onto this frame by
  optical flow and this frame's mask, in [0, 1].

A frame is *flagged* for human review when either falls below its threshold; the reason
names which and by how much. The labelling loop then starts a new proposal from the
frame's trajectory, so one bad frame does not poison the frames after it. A fresh
proposal (first frame, after a flag, or after a human mask) has neither number and is
never flagged by them.

The confidence threshold depends on the backend, because the two confidences are
different quantities: see :data:`MIN_CONFIDENCE`. Where the defaults come from is in
``catviz/labels/README.md`` ("Health").
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from catviz.scores import mask_iou

# Flag a tracked frame whose confidence is below this, per backend. classic: chosen on
# the catworld training runs (README "Health"); grounded-sam2: SAM 2's predicted IoU,
# never measured here (no weights can be downloaded), kept at the value set by hand.
MIN_CONFIDENCE: dict[str, float] = {"classic": 0.1, "grounded-sam2": 0.6}
DEFAULT_MIN_CONFIDENCE = MIN_CONFIDENCE["classic"]
DEFAULT_MIN_IOU = 0.6  # chosen on the catworld training runs (README "Health")

# The names of the checks, as the reasons spell them (reason_kinds reads them back).
CONFIDENCE = "confidence"
TEMPORAL_IOU = "temporal IoU"


@dataclass(frozen=True)
class HealthThresholds:
    """Flag a frame when confidence < min_confidence or temporal IoU < min_iou."""

    min_confidence: float = DEFAULT_MIN_CONFIDENCE
    min_iou: float = DEFAULT_MIN_IOU


def default_thresholds(backend: str) -> HealthThresholds:
    """The default thresholds for a backend by its CLI name (``classic``, ...)."""
    return HealthThresholds(min_confidence=MIN_CONFIDENCE.get(backend, DEFAULT_MIN_CONFIDENCE))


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
        reasons.append(f"{CONFIDENCE} {confidence:.2f} < {thresholds.min_confidence:.2f}")
    if iou is not None and iou < thresholds.min_iou:
        reasons.append(f"{TEMPORAL_IOU} {iou:.2f} < {thresholds.min_iou:.2f}")
    return Health(confidence, iou, bool(reasons), "; ".join(reasons) or None)


def reason_kinds(reason: str | None) -> list[str]:
    """The checks a stored reason names, e.g. ``"confidence 0.05 < 0.10; temporal IoU
    0.40 < 0.60"`` -> ``["confidence", "temporal IoU"]``: each ``"; "``-separated part up
    to its first number (a part without a number is kept whole)."""
    if not reason:
        return []
    return [re.split(r"\s*[-\d.<]*\d", part, maxsplit=1)[0].strip() for part in reason.split("; ")]
