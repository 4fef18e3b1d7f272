"""Health of a label per frame: is it one to trust, or one for a human to look at?

Three numbers per frame, each in [0, 1]:

- **confidence** (paper Sec. III-A): the backend's own score of a tracked mask (SAM 2:
  its predicted IoU; classic: the forward-backward consistency of the optical flow over
  the propagated mask, see :mod:`catviz.labels.propagate`);
- **temporal IoU** (paper Sec. III-A): IoU between the previous frame's mask carried onto
  this frame by optical flow and this frame's mask;
- **trajectory support**: the share of the frame's label that its own trajectory vouches
  for (visible footprint pixels / label pixels). A label grown far beyond a barely visible
  path rests on little: on the catworld training runs, labels with support below 0.1
  had a mean IoU against the ground truth of 0.5-0.6 and more leaks onto ground the robot
  cannot take, against 0.8 above 0.2 (catviz/labels/README.md "Health").

A frame is *flagged* for human review when any falls below its threshold; the reason
names which and by how much. A frame whose *tracking* failed (confidence or temporal IoU)
is then re-proposed from its own trajectory, so one bad frame does not poison the frames
after it; support is judged on the label that is stored, and a low one only flags. A
fresh proposal (first frame, after a flag, or after a human mask) has no confidence or
temporal IoU; a frame without trajectory seeds has no support (nothing to judge it by).

The confidence threshold depends on the backend, because the two confidences are
different quantities: see :data:`MIN_CONFIDENCE`. Where the defaults come from is in
``catviz/labels/README.md`` ("Health").
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from catviz.scoring.overlap import mask_iou

# Flag a tracked frame whose confidence is below this, per backend. classic: chosen on
# the catworld training runs (catviz/labels/README.md "Health"); grounded-sam2: SAM 2's
# predicted IoU, never measured here (no weights can be downloaded), kept at the value set by hand.
MIN_CONFIDENCE: dict[str, float] = {"classic": 0.0, "grounded-sam2": 0.6}
DEFAULT_MIN_CONFIDENCE = MIN_CONFIDENCE["classic"]
DEFAULT_MIN_IOU = 0.8  # chosen on the catworld training runs (catviz/labels/README.md "Health")
DEFAULT_MIN_SUPPORT = 0.1  # chosen on the catworld training runs (catviz/labels/README.md "Health")

# The names of the checks, as the reasons spell them (reason_kinds reads them back).
CONFIDENCE = "confidence"
TEMPORAL_IOU = "temporal IoU"
SUPPORT = "trajectory support"


@dataclass(frozen=True)
class HealthThresholds:
    """Flag a frame when confidence < min_confidence, temporal IoU < min_iou or
    trajectory support < min_support."""

    min_confidence: float = DEFAULT_MIN_CONFIDENCE
    min_iou: float = DEFAULT_MIN_IOU
    min_support: float = DEFAULT_MIN_SUPPORT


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


def trajectory_support(foreground: np.ndarray, mask: np.ndarray) -> float | None:
    """Share of the (H, W) bool ``mask`` covered by the sure foreground (visible footprint);
    None when either is empty (no label, or no trajectory to vouch for it)."""
    n = int(np.count_nonzero(mask))
    if n == 0 or not foreground.any():
        return None
    return int(np.count_nonzero(foreground & mask)) / n


def assess(confidence: float | None, iou: float | None, thresholds: HealthThresholds) -> Health:
    """The tracking checks: confidence and temporal IoU against their thresholds; the
    reason lists every failure."""
    reasons = []
    if confidence is not None and confidence < thresholds.min_confidence:
        reasons.append(f"{CONFIDENCE} {confidence:.2f} < {thresholds.min_confidence:.2f}")
    if iou is not None and iou < thresholds.min_iou:
        reasons.append(f"{TEMPORAL_IOU} {iou:.2f} < {thresholds.min_iou:.2f}")
    return Health(confidence, iou, bool(reasons), "; ".join(reasons) or None)


def add_support(health: Health, support: float | None, thresholds: HealthThresholds) -> Health:
    """``health`` with the support check of the stored label added (flag and reason)."""
    if support is None or support >= thresholds.min_support:
        return health
    failed = f"{SUPPORT} {support:.2f} < {thresholds.min_support:.2f}"
    reason = "; ".join(r for r in (health.reason, failed) if r)
    return Health(health.confidence, health.iou, True, reason)


def reason_kinds(reason: str | None) -> list[str]:
    """The checks a stored reason names, e.g. ``"confidence 0.05 < 0.10; temporal IoU
    0.40 < 0.60"`` -> ``["confidence", "temporal IoU"]``: each ``"; "``-separated part up
    to its first number (a part without a number is kept whole)."""
    if not reason:
        return []
    return [re.split(r"\s*[-\d.<]*\d", part, maxsplit=1)[0].strip() for part in reason.split("; ")]
