"""The paper's metrics against scikit-learn and against hand-computed values."""

import math

import numpy as np
import pytest

from catviz.scoring.metrics import (
    FrameAverages,
    auroc,
    average_precision,
    embodiment_auroc,
    exterior_activation,
    mean_inside,
    path_metrics,
)


def _cases():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(5, 3000))
        scores = rng.random(n)
        pos = rng.random(n) < rng.uniform(0.05, 0.95)
        yield scores, pos
    for levels in (2, 3, 10):  # heavy ties: few distinct scores
        scores = rng.integers(0, levels, 4000).astype(np.float32) / levels
        pos = rng.random(4000) < 0.3
        yield scores, pos
    # ties across classes on a 2-D map (the shape the replay passes)
    scores = np.round(rng.random((224, 224)), 2).astype(np.float32)
    yield scores, scores + rng.normal(0, 0.3, scores.shape) > 0.6


@pytest.mark.parametrize("scores,pos", list(_cases()))
def test_auroc_and_ap_match_scikit_learn(scores, pos):
    from sklearn.metrics import average_precision_score, roc_auc_score  # a second to import

    if pos.all() or not pos.any():
        pytest.skip("degenerate draw")
    y, s = pos.ravel(), scores.ravel()
    assert auroc(scores, pos) == pytest.approx(roc_auc_score(y, s), abs=1e-10)
    assert average_precision(scores, pos) == pytest.approx(average_precision_score(y, s), abs=1e-10)
    m = path_metrics(scores, pos)
    assert m["auroc"] == pytest.approx(roc_auc_score(y, s), abs=1e-10)
    assert m["auprc"] == pytest.approx(average_precision_score(y, s), abs=1e-10)


def test_all_tied_scores_give_chance_auroc():
    from sklearn.metrics import roc_auc_score

    pos = np.array([True, False, True, False, False])
    scores = np.full(5, 0.5)
    assert auroc(scores, pos) == 0.5 == roc_auc_score(pos, scores)
    assert average_precision(scores, pos) == pytest.approx(2 / 5)


def test_rank_metrics_on_known_values():
    scores = np.array([0.9, 0.8, 0.3, 0.7, 0.1, 0.2])
    pos = np.array([True, True, True, False, False, False])
    # pairs (pos > neg): 0.9 and 0.8 beat all 3; 0.3 beats 0.1, 0.2 -> 8 of 9
    assert auroc(scores, pos) == pytest.approx(8 / 9)
    # ranking 0.9+, 0.8+, 0.7-, 0.3+: AP = (1 + 1 + 3/4) / 3
    assert average_precision(scores, pos) == pytest.approx((1 + 1 + 0.75) / 3)


def test_exterior_activation_by_hand():
    scores = np.array([0.9, 0.8, 0.3, 0.7, 0.1, 0.2])
    pos = np.array([True, True, True, False, False, False])
    # 90 % of 3 positives -> all 3 kept -> threshold 0.3; exterior >= 0.3: only 0.7
    assert exterior_activation(scores, pos) == pytest.approx(1 / 3)
    # 10 positives 0.1 .. 1.0: 90 % keeps 9 -> threshold 0.2; exterior 0.15, 0.2, 0.5
    pos_s = np.arange(1, 11) / 10
    ext = np.array([0.05, 0.15, 0.2, 0.5])
    s = np.concatenate([pos_s, ext])
    m = np.r_[np.ones(10, bool), np.zeros(4, bool)]
    assert exterior_activation(s, m) == pytest.approx(2 / 4)  # 0.2 (tie counts) and 0.5
    assert exterior_activation(s, m, recall=0.5) == pytest.approx(0.0)  # threshold 0.6
    assert path_metrics(s, m)["ext_act_90r"] == pytest.approx(0.5)


def test_mean_traversability_by_hand():
    scores = np.array([[0.2, 0.4], [0.6, 1.0]])
    mask = np.array([[True, False], [True, True]])
    assert mean_inside(scores, mask) == pytest.approx((0.2 + 0.6 + 1.0) / 3)
    assert path_metrics(scores, mask)["mean_trav"] == pytest.approx(0.6)
    assert math.isnan(mean_inside(scores, np.zeros((2, 2), bool)))


def test_embodiment_auroc_on_a_constructed_scene():
    # wheeled path: columns 0-3; legged path: columns 2-7 (shared: 2-3)
    w = np.zeros((4, 8), bool)
    w[:, :4] = True
    g = np.zeros((4, 8), bool)
    g[:, 2:] = True
    # the legged map scores legged-only columns 4-7 above wheeled-only 0-1 -> 1.0
    legged_map = np.tile(np.array([0.1, 0.2, 0.0, 0.0, 0.8, 0.9, 0.7, 0.6]), (4, 1))
    assert embodiment_auroc(legged_map, g, w) == pytest.approx(1.0)
    # the shared columns are excluded: making them anything changes nothing
    legged_map[:, 2:4] = 5.0
    assert embodiment_auroc(legged_map, g, w) == pytest.approx(1.0)
    # queried the other way round, the same map ranks wheeled-only below -> 0.0
    assert embodiment_auroc(legged_map, w, g) == pytest.approx(0.0)
    # half the legged-only pixels tie with all wheeled-only pixels -> 0.5 + 0.5 * 0.5
    m = np.tile(np.array([0.5, 0.5, 0.0, 0.0, 0.5, 0.5, 0.9, 0.9]), (4, 1))
    assert embodiment_auroc(m, g, w) == pytest.approx(0.75)
    # no exclusive region -> undefined
    assert math.isnan(embodiment_auroc(m, w, w))


def test_frames_without_positives_or_negatives_are_skipped_and_counted():
    rng = np.random.default_rng(0)
    avg = FrameAverages()
    s = rng.random((8, 8))
    good = s > 0.5
    avg.add_all("cat", path_metrics(s, good))
    avg.add_all("cat", path_metrics(s, np.zeros((8, 8), bool)))  # no positives
    avg.add_all("cat", path_metrics(s, np.ones((8, 8), bool)))  # no exterior
    means, counts = avg.means(), avg.counts()
    assert means["cat/auroc"] == pytest.approx(1.0)
    assert counts["cat/auroc"] == 1
    assert avg.skipped["cat/auroc"] == 2
    assert all(avg.skipped[f"cat/{k}"] == 2 for k in ("auprc", "ext_act_90r", "mean_trav"))
    # a metric that never had a defined frame averages to NaN with 0 frames
    avg.add("x", math.nan)
    assert math.isnan(avg.means()["x"]) and avg.counts()["x"] == 0


def test_mismatched_shapes_are_an_error():
    with pytest.raises(ValueError, match="differ"):
        auroc(np.zeros((4, 4)), np.zeros((4, 5), bool))


def test_semantic_scores_against_sklearn():
    from sklearn.metrics import jaccard_score

    from catviz.scoring.overlap import SemanticScores

    rng = np.random.default_rng(0)
    gt = rng.integers(0, 6, (3, 20, 20))  # 5 = not a terrain class (left out)
    pred = np.where(rng.random(gt.shape) < 0.7, gt, rng.integers(0, 5, gt.shape))
    s = SemanticScores(5)
    for p, g in zip(pred, gt, strict=True):
        s.add(p, g)
    valid = gt < 5
    assert s.pixel_acc == pytest.approx(np.mean(pred[valid] == gt[valid]))
    # on the terrain pixels only: predictions on left-out pixels count nowhere
    per_class = jaccard_score(gt[valid], pred[valid], labels=range(5), average=None)
    assert s.miou == pytest.approx(per_class.mean())
