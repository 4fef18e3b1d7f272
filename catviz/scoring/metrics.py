"""Per-frame traversability metrics (paper Sec. IV-B), computed from raw score maps.

Every metric takes a score map (H, W) (higher = more traversable: T_r, or its display
scale (T_r + 1) / 2 for Mean Trav.; the rank metrics do not care) and bool masks of the
same shape. A frame on which a metric is undefined (no positive or no negative pixels)
gives NaN; :class:`FrameAverages` leaves such frames out of the average and counts them,
because the paper's numbers are means over frames.

Ties are handled as scikit-learn does: one operating point per distinct score, so tied
positive/negative pairs count 1/2 in the AUROC (the trapezoid rule), and the
precision-recall curve is stepped (``average_precision_score``). One sort of the frame's
scores serves all four path metrics (:func:`path_metrics`), which keeps a 224 x 224
frame under 5 ms (``benchmarks/eval_metrics.py``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from catviz.scoring.overlap import mask_iou

EXT_ACT_RECALL = 0.9  # "Ext. Act.@90R": the share of positives the threshold keeps
PATH_METRICS = ("mean_trav", "auroc", "auprc", "ext_act_90r")


@dataclass(frozen=True)
class _Curve:
    """Cumulative true/false positives at each distinct score, highest score first."""

    tps: np.ndarray  # (K,) positives with score >= the k-th distinct score
    fps: np.ndarray  # (K,) negatives with score >= the k-th distinct score
    n_pos: int
    n_neg: int


def _curve(scores: np.ndarray, positive: np.ndarray) -> _Curve | None:
    """The ranking curve of ``scores`` (any shape) against ``positive``; None when there
    are no positives or no negatives."""
    s = np.asarray(scores).ravel()
    y = np.asarray(positive, dtype=bool).ravel()
    if s.shape != y.shape:
        raise ValueError(f"scores {np.shape(scores)} and mask {np.shape(positive)} differ")
    n_pos = int(np.count_nonzero(y))
    n_neg = y.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(s)[::-1]
    s, y = s[order], y[order]
    # the last index of each run of equal scores: one operating point per threshold
    last = np.flatnonzero(s[1:] != s[:-1])
    last = np.append(last, s.size - 1)
    tps = np.cumsum(y, dtype=np.int64)[last]
    fps = last + 1 - tps
    return _Curve(tps, fps, n_pos, n_neg)


def _auroc(c: _Curve) -> float:
    tpr = np.concatenate([[0.0], c.tps / c.n_pos])
    fpr = np.concatenate([[0.0], c.fps / c.n_neg])
    return float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1])) / 2.0)


def _average_precision(c: _Curve) -> float:
    precision = c.tps / (c.tps + c.fps)
    recall = c.tps / c.n_pos
    return float(np.sum(np.diff(np.concatenate([[0.0], recall])) * precision))


def _exterior_activation(c: _Curve, recall: float) -> float:
    # the highest threshold that keeps at least `recall` of the positives
    need = math.ceil(recall * c.n_pos - 1e-9)
    k = int(np.searchsorted(c.tps, need, side="left"))
    return float(c.fps[k] / c.n_neg)


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Path-vs-Rest AUROC: positives ranked above the rest (= ``roc_auc_score``)."""
    c = _curve(scores, positive)
    return math.nan if c is None else _auroc(c)


def average_precision(scores: np.ndarray, positive: np.ndarray) -> float:
    """Path-vs-Rest AUPRC as stepped average precision (= ``average_precision_score``)."""
    c = _curve(scores, positive)
    return math.nan if c is None else _average_precision(c)


def exterior_activation(
    scores: np.ndarray, positive: np.ndarray, recall: float = EXT_ACT_RECALL
) -> float:
    """Ext. Act.@90R (lower is better): the threshold is the highest score that keeps at
    least ``recall`` of the positive pixels at or above it; the result is the share of
    exterior (non-positive) pixels at or above that threshold."""
    c = _curve(scores, positive)
    return math.nan if c is None else _exterior_activation(c, recall)


def mean_inside(scores: np.ndarray, positive: np.ndarray) -> float:
    """Mean score inside the positive mask (Mean Trav. when the scores are (T + 1) / 2);
    NaN for an empty mask."""
    p = np.asarray(positive, dtype=bool)
    if not p.any():
        return math.nan
    return float(np.asarray(scores, dtype=np.float64)[p].mean())


def path_metrics(
    scores: np.ndarray, positive: np.ndarray, recall: float = EXT_ACT_RECALL
) -> dict[str, float]:
    """The four Table II metrics of one frame (keys :data:`PATH_METRICS`).

    ``scores`` on the display scale (T_r + 1) / 2 in [0, 1], so that Mean Trav. reads as
    in the paper. All four are NaN when the frame has no positive or no exterior pixel.
    """
    c = _curve(scores, positive)
    if c is None:
        return dict.fromkeys(PATH_METRICS, math.nan)
    return {
        "mean_trav": mean_inside(scores, positive),
        "auroc": _auroc(c),
        "auprc": _average_precision(c),
        "ext_act_90r": _exterior_activation(c, recall),
    }


def embodiment_auroc(scores: np.ndarray, queried: np.ndarray, other: np.ndarray) -> float:
    """Embodiment AUROC: the queried profile's map ranks pixels exclusive to its own path
    (``queried & ~other``) above pixels exclusive to the other profile's path
    (``other & ~queried``); shared pixels and pixels on neither path are left out.
    NaN when either exclusive region is empty."""
    q = np.asarray(queried, dtype=bool)
    o = np.asarray(other, dtype=bool)
    only_q, only_o = q & ~o, o & ~q
    keep = only_q | only_o
    return auroc(np.asarray(scores)[keep], only_q[keep])


#: A row counts in :func:`within_row_auroc` when it has at least this many pixels of each
#: side: a row with one ground pixel says little about how the map ranks that row.
WITHIN_ROW_MIN_PIXELS = 5


def within_row_auroc(
    scores: np.ndarray,
    positive: np.ndarray,
    negative: np.ndarray,
    min_pixels: int = WITHIN_ROW_MIN_PIXELS,
) -> tuple[float, int]:
    """(mean AUROC over rows, rows used): in each image row with at least ``min_pixels``
    positive and negative pixels, the AUROC of ``scores`` ranking that row's positives
    above its negatives (pixels in neither mask are left out); NaN and 0 when no row
    qualifies.

    Comparing pixels only within a row cancels whatever a map knows from the row alone:
    a prior that puts ground low in the image and obstacles high scores 0.5 here.
    """
    s = np.asarray(scores)
    p = np.asarray(positive, dtype=bool)
    n = np.asarray(negative, dtype=bool)
    if not (s.shape == p.shape == n.shape) or s.ndim != 2:
        raise ValueError(f"scores {s.shape}, positive {p.shape}, negative {n.shape}: (H, W) each")
    rows = np.flatnonzero((p.sum(1) >= min_pixels) & ((n & ~p).sum(1) >= min_pixels))
    values = []
    for r in rows:
        keep = p[r] | n[r]
        c = _curve(s[r][keep], p[r][keep])
        if c is not None:
            values.append(_auroc(c))
    return (float(np.mean(values)), len(values)) if values else (math.nan, 0)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two bool masks; NaN when both are empty (undefined: left out of means)."""
    return mask_iou(a, b, empty=math.nan)


def nanmean(values: Iterable[float]) -> float:
    """Mean of the finite values (NaN when there are none)."""
    v = [x for x in values if not math.isnan(x)]
    return float(np.mean(v)) if v else math.nan


@dataclass
class FrameAverages:
    """Per-frame metric values by name, averaged over the frames where they are defined.

    ``add("wheeled/auroc", value)`` once per frame; NaN values are counted in
    :attr:`skipped` (the frame had no positive or no negative pixel) and left out of
    :meth:`means`.
    """

    values: dict[str, list[float]] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, value: float) -> None:
        if math.isnan(value):
            self.skipped[name] = self.skipped.get(name, 0) + 1
            self.values.setdefault(name, [])
        else:
            self.values.setdefault(name, []).append(float(value))

    def add_all(self, prefix: str, metrics: dict[str, float]) -> None:
        for k, v in metrics.items():
            self.add(f"{prefix}/{k}", v)

    def means(self) -> dict[str, float]:
        return {k: nanmean(v) for k, v in sorted(self.values.items())}

    def counts(self) -> dict[str, int]:
        """Frames that contributed to each mean."""
        return {k: len(v) for k, v in sorted(self.values.items())}


def region_masks(legged: np.ndarray, wheeled: np.ndarray) -> dict[str, np.ndarray]:
    """The four capability regions (legged-only, wheeled-only, shared, neither) from two
    bool traversable masks of one shape; they partition the frame."""
    g, w = np.asarray(legged, bool), np.asarray(wheeled, bool)
    return {"legged_only": g & ~w, "wheeled_only": w & ~g, "shared": g & w, "neither": ~g & ~w}


def region_means(
    values: np.ndarray, regions: Mapping[str, np.ndarray], prefix: str
) -> dict[str, float]:
    """``<prefix>/<region>``: the mean of ``values`` (N, N) in each region (NaN empty)."""
    v = np.asarray(values, dtype=np.float64)
    return {
        f"{prefix}/{name}": float(v[m].mean()) if m.any() else math.nan
        for name, m in regions.items()
    }
