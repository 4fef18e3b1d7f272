"""The training objective: InfoNCE by hand, demotion, sampling, prototype EMA, metrics."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from catviz.cat.model import CATConfig, CATModel
from catviz.train.losses import (
    FrameMasks,
    LossConfig,
    Samples,
    cat_loss,
    demote,
    ema_update,
    info_nce,
    plan_frame,
    suitability,
)


def test_info_nce_equals_hand_computed_value():
    pos = torch.tensor([0.5, 0.2], dtype=torch.float64)
    neg = torch.tensor([0.1, -0.2], dtype=torch.float64)
    tau = 0.07
    got = info_nce(pos, neg, tau)
    # -log(e^{s/τ} / (e^{s/τ} + Σ e^{n/τ})) written out for each positive
    want = [
        -math.log(
            math.exp(s / tau) / (math.exp(s / tau) + math.exp(0.1 / tau) + math.exp(-0.2 / tau))
        )
        for s in (0.5, 0.2)
    ]
    assert got.tolist() == pytest.approx(want, rel=1e-6)
    assert want[0] == pytest.approx(math.log(1 + math.exp(-0.4 / tau) + math.exp(-0.7 / tau)))


def _unit(deg: float) -> list[float]:
    return [math.cos(math.radians(deg)), math.sin(math.radians(deg))]


def test_combined_loss_on_a_small_example():
    # One frame, one profile, D = 2, a 1 x 4 image: unit pixel features at known angles.
    angles = (10, 40, 20, 60)
    u = torch.tensor([_unit(a) for a in angles], dtype=torch.float64).T.reshape(1, 1, 2, 1, 4)
    z = torch.tensor([_unit(0)], dtype=torch.float64)  # prototype along x
    cfg = LossConfig()
    samples = {
        (0, "traj"): Samples(
            torch.tensor([0]), torch.tensor([0]), torch.tensor([0, 0]), torch.tensor([2, 3])
        ),
        (0, "mask"): Samples(
            torch.tensor([0, 0]), torch.tensor([0, 1]), torch.tensor([0]), torch.tensor([3])
        ),
    }
    out = cat_loss(u, z, samples, cfg, ("p",))
    tau = cfg.tau
    cos = [math.cos(math.radians(a)) for a in angles]
    l_traj = (
        math.log(math.exp(cos[0] / tau) + math.exp(cos[2] / tau) + math.exp(cos[3] / tau))
        - cos[0] / tau
    )
    l_mask = np.mean(
        [math.log(math.exp(cos[i] / tau) + math.exp(cos[3] / tau)) - cos[i] / tau for i in (0, 1)]
    )
    want = (1 - cfg.omega) * l_traj + cfg.omega * l_mask
    assert float(out.loss) == pytest.approx(want, rel=1e-5)
    assert out.parts["total"] == pytest.approx(want, rel=1e-5)
    assert out.counts == {"traj/p": 1, "mask/p": 2}
    assert out.positives[0].shape == (3, 2)  # both terms' positives feed the EMA


def test_demotion_moves_exactly_the_low_suitability_pixels():
    # 2 x 2 image, two of the C = 10 classes: paved (v = 1) and rocks (v = 0.05 wheeled).
    v = torch.zeros(1, 10)
    v[0, 0], v[0, 6] = 1.0, 0.05
    sem = torch.zeros(1, 10, 2, 2)
    p_paved = torch.tensor([[1.0, 0.5], [0.3, 0.0]])
    sem[0, 0], sem[0, 6] = p_paved, 1 - p_paved
    suit = suitability(sem, v)[0, 0]
    assert suit.numpy() == pytest.approx(p_paved.numpy() + 0.05 * (1 - p_paved.numpy()))
    positive = torch.tensor([[True, True], [True, False]])
    kept, demoted = demote(positive, suit, 0.4)
    # suit = [[1, 0.525], [0.335, 0.05]]: the 0.335 pixel is demoted, the unlabelled one is not
    assert kept.tolist() == [[True, True], [False, False]]
    assert demoted.tolist() == [[False, False], [True, False]]


def test_sampling_draws_positives_inside_and_negatives_outside_or_demoted():
    h = w = 8
    traj = torch.zeros(h, w, dtype=torch.bool)
    traj[5:, 2:6] = True
    buffered = torch.zeros_like(traj)
    buffered[4:, 1:7] = True
    dense = torch.zeros_like(traj)
    dense[4:, :] = True
    suit = torch.ones(h, w)
    suit[7, :] = 0.1  # the bottom row is impassable for this robot
    cfg = LossConfig(traj_positives=64, traj_negatives=256, mask_positives=64, mask_negatives=256)
    drawn = plan_frame(FrameMasks(traj, buffered, dense), suit, cfg, 1, (1, 2))
    for term, positive in (("traj", traj), ("mask", dense)):
        pos, neg, n_dem = drawn[term]
        rows, cols = pos // w, pos % w
        assert positive[rows, cols].all() and (rows != 7).all()
        nr, nc = neg // w, neg % w
        outside = ~(traj | buffered | dense)
        assert (outside[nr, nc] | (nr == 7)).all()
        assert (nr == 7).any()  # demoted pixels do appear among the negatives
        assert n_dem == int(positive[7].sum())
    # same seeds, same sample
    again = plan_frame(FrameMasks(traj, buffered, dense), suit, cfg, 1, (1, 2))
    assert all(torch.equal(drawn[t][0], again[t][0]) for t in drawn)


def test_a_share_of_negatives_comes_from_the_demoted_pixels_when_asked():
    h = w = 16
    traj = torch.zeros(h, w, dtype=torch.bool)
    traj[8:, 6:10] = True
    dense = traj.clone()
    dense[8:, 4:12] = True
    suit = torch.ones(h, w)
    suit[15, :] = 0.1  # one impassable row: 4 of 256 pixels on the ribbon
    masks = FrameMasks(traj, traj.clone(), dense)
    uniform = LossConfig(traj_negatives=400, mask_negatives=400, demoted_negatives=0.0)
    hard = LossConfig(traj_negatives=400, mask_negatives=400, demoted_negatives=0.5)
    for term in ("traj", "mask"):
        base = plan_frame(masks, suit, uniform, 1, (3, 4))[term][1]
        got = plan_frame(masks, suit, hard, 1, (3, 4))[term][1]
        assert len(got) == len(base) == 400
        share = float((got // w == 15).float().mean())
        assert 0.5 <= share < 0.6  # 200 drawn from the row, plus its share of the rest
        assert float((base // w == 15).float().mean()) < 0.1
    # no demoted pixels: the same draw as the paper's sampler
    clear = torch.ones(h, w)
    for term in ("traj", "mask"):
        assert torch.equal(
            plan_frame(masks, clear, hard, 1, (3, 4))[term][1],
            plan_frame(masks, clear, uniform, 1, (3, 4))[term][1],
        )


def test_ema_update_matches_its_formula():
    cfg = CATConfig(
        enc_dim=4,
        fused_dim=4,
        feat_dim=3,
        grid=1,
        decoder_channels=(4, 4, 4, 4),
        spade_hidden=4,
        profile_names=("a", "b"),
        profile_vectors=((1.0,) * 10, (0.5,) * 10),
    )
    model = CATModel(cfg)
    z0 = model.prototypes.clone()
    pos = F.normalize(torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]]), dim=-1)
    ema_update(model, {1: pos})
    m = cfg.ema_momentum
    target = F.normalize(pos.mean(0), dim=0)
    want = F.normalize(m * z0[1, 0] + (1 - m) * target, dim=0)
    assert torch.allclose(model.prototypes[1, 0], want, atol=1e-6)
    assert torch.equal(model.prototypes[0], z0[0])  # no positives: unchanged
