"""Per-frame traversability metrics (paper Sec. IV-B), computed from raw score maps.

All take a score map (H, W) (higher = more traversable; T_r or its display (T_r + 1) / 2,
rank metrics do not care) and a positive mask (H, W) bool, and return a float, or NaN
when the frame has no positives or no negatives (such frames are left out of the
averages, which are over frames, as in the paper).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np


def _split(scores: np.ndarray, positive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=np.float64).ravel()
    p = np.asarray(positive, dtype=bool).ravel()
    return s[p], s[~p]


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of positives vs the rest (Mann-Whitney U, ties count 1/2)."""
    pos, neg = _split(scores, positive)
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    allv = np.concatenate([pos, neg])
    order = np.argsort(allv, kind="mergesort")
    ranks = np.empty(len(allv), np.float64)
    sorted_v = allv[order]
    # average ranks over ties (1-based)
    uniq, start, counts = np.unique(sorted_v, return_index=True, return_counts=True)
    del uniq
    avg = start + (counts + 1) / 2.0
    ranks[order] = np.repeat(avg, counts)
    r_pos = ranks[: len(pos)].sum()
    return float((r_pos - len(pos) * (len(pos) + 1) / 2.0) / (len(pos) * len(neg)))


def average_precision(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the precision-recall curve (average precision, step-wise)."""
    pos, neg = _split(scores, positive)
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    s = np.concatenate([pos, neg])
    y = np.concatenate([np.ones(len(pos)), np.zeros(len(neg))])
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    # one operating point per distinct threshold
    last = np.r_[np.nonzero(np.diff(s))[0], len(s) - 1]
    tp = np.cumsum(y)[last]
    fp = (last + 1) - tp
    precision = tp / (tp + fp)
    recall = tp / len(pos)
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def mean_inside(scores: np.ndarray, positive: np.ndarray) -> float:
    """Mean score inside the positive mask ("Mean Trav." on (T + 1) / 2)."""
    pos, _ = _split(scores, positive)
    return float(pos.mean()) if len(pos) else math.nan


def exterior_activation(scores: np.ndarray, positive: np.ndarray, recall: float = 0.9
                        ) -> float:
    """Share of exterior pixels at or above the threshold that keeps ``recall`` of the
    positives ("Ext. Act.@90R", lower is better)."""
    pos, neg = _split(scores, positive)
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    threshold = np.quantile(pos, 1.0 - recall)
    return float((neg >= threshold).mean())


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two bool masks; NaN when both are empty."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = int((a | b).sum())
    return math.nan if union == 0 else float((a & b).sum()) / union


def nanmean(values: Iterable[float]) -> float:
    """Mean of the finite values (NaN when there are none)."""
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


def path_metrics(scores: np.ndarray, positive: np.ndarray) -> dict[str, float]:
    """The four held-out-split metrics of Table II for one frame; scores in [0, 1]."""
    return {"mean_trav": mean_inside(scores, positive), "auroc": auroc(scores, positive),
            "auprc": average_precision(scores, positive),
            "ext_act_90r": exterior_activation(scores, positive)}
