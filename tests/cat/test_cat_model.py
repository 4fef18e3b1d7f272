"""The CAT network: shapes, modulation, unit norm, scores, profiles, ablation variants."""

from __future__ import annotations

import itertools

import pytest
import torch

from catviz.cat.model import (
    CONDITIONINGS,
    PAPER_TRAINABLE_PARAMETERS,
    PROTOTYPES,
    CATConfig,
    CATModel,
    HeadFeatures,
    count_trainable_parameters,
    paper_config,
    unit,
)
from catviz.core.errors import CatvizError
from catviz.profiles import load_profiles


def tiny_cat_config(enc_dim: int = 16, grid: int = 2, **kw) -> CATConfig:
    """All four profiles, tiny widths; output side = 16 * grid (32 px)."""
    cfg = CATConfig(
        enc_dim=enc_dim,
        fused_dim=16,
        feat_dim=8,
        grid=grid,
        decoder_channels=(16, 8, 8, 8),
        spade_hidden=8,
        **kw,
    )
    return cfg.with_profiles(load_profiles())


def _inputs(cfg: CATConfig, batch: int = 1, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    f_vis = torch.randn(batch, cfg.grid, cfg.grid, 2 * cfg.enc_dim, generator=g)
    n = cfg.out_size
    s = torch.softmax(3 * torch.randn(batch, n, n, cfg.num_classes, generator=g), dim=-1)
    return f_vis, s


def test_paper_dims_parameter_count_and_real_shapes():
    """d=768, d'=384, D=64, 14x14 -> 224x224; count next to the paper's 8.74 M."""
    profiles = load_profiles()
    model = CATModel(paper_config(profiles)).eval()
    n = count_trainable_parameters(model)
    assert n == 8_743_616
    assert abs(n - PAPER_TRAINABLE_PARAMETERS) / PAPER_TRAINABLE_PARAMETERS < 0.01
    # Prototypes and traversability vectors are buffers, not trainable.
    assert {name for name, _ in model.named_buffers()} >= {"prototypes", "traversability"}
    f_vis, s = _inputs(model.config)
    assert f_vis.shape == (1, 14, 14, 1536) and s.shape == (1, 224, 224, 10)
    with torch.no_grad():
        out = model(f_vis, s, model.profile_index(["wheeled", "legged"]))
    assert out.features.shape == (1, 2, 64, 224, 224)
    assert out.scores.shape == (1, 2, 224, 224)
    assert out.modulated.shape == (1, 2, 10, 224, 224)


def test_modulation_scales_each_channel_by_the_profile_vector():
    cfg = tiny_cat_config()
    model = CATModel(cfg)
    _, s = _inputs(cfg)
    names = ["wheeled", "atv"]
    modulated = model.modulate(s.permute(0, 3, 1, 2), model.profile_index(names))
    profiles = load_profiles()
    for r, name in enumerate(names):
        v = profiles[name].traversability
        for c in range(cfg.num_classes):
            torch.testing.assert_close(modulated[0, r, c], s[0, ..., c] * float(v[c]))


def test_unit_norm_scores_in_range_and_profiles_differ():
    cfg = tiny_cat_config()
    model = CATModel(cfg).eval()
    f_vis, s = _inputs(cfg)
    with torch.no_grad():
        out = model(f_vis, s, model.profile_index(list(cfg.profile_names)))
    norms = out.features.norm(dim=2)
    torch.testing.assert_close(norms, torch.ones_like(norms), atol=1e-5, rtol=0)
    assert float(out.scores.min()) >= -1.0 and float(out.scores.max()) <= 1.0
    # Same frame, four profiles: four different decoder outputs and maps.
    for a, b in itertools.combinations(range(4), 2):
        assert (out.features[0, a] - out.features[0, b]).abs().max() > 1e-3
        assert (out.scores[0, a] - out.scores[0, b]).abs().max() > 1e-3


def test_profiles_batched_equal_one_at_a_time():
    """One decoder batch over R profiles gives what R separate passes give (eval mode)."""
    cfg = tiny_cat_config()
    model = CATModel(cfg).eval()
    f_vis, s = _inputs(cfg)
    names = ["legged", "wheeled", "differential"]
    with torch.no_grad():
        batched = model(f_vis, s, model.profile_index(names)).scores
        single = [model(f_vis, s, model.profile_index([n])).scores[:, 0] for n in names]
    torch.testing.assert_close(batched, torch.stack(single, dim=1), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    ("conditioning", "prototype"), list(itertools.product(CONDITIONINGS, PROTOTYPES))
)
def test_every_ablation_variant_runs_forward_and_backward(conditioning, prototype):
    cfg = tiny_cat_config(conditioning=conditioning, prototype=prototype)
    model = CATModel(cfg).train()
    f_vis, s = _inputs(cfg, batch=2)
    out = model(f_vis, s, model.profile_index(["wheeled", "legged"]))
    assert out.scores.shape == (2, 2, 32, 32)
    assert float(out.scores.detach().abs().max()) <= 1.0
    out.scores.mean().backward()
    assert model.fuse.weight.grad is not None and model.fuse.weight.grad.abs().sum() > 0
    assert all(p.grad is not None for p in model.blocks[-1].parameters())
    k = cfg.num_prototypes if prototype == "multiple" else 1
    slots = 1 if prototype == "shared" else len(cfg.profile_names)
    assert model.prototypes.shape == (slots, k, cfg.feat_dim)


def test_uniform_conditioning_ignores_the_vectors():
    cfg = tiny_cat_config(conditioning="uniform")
    model = CATModel(cfg).eval()
    f_vis, s = _inputs(cfg)
    with torch.no_grad():
        u = model(f_vis, s, model.profile_index(["wheeled", "legged"])).features
    torch.testing.assert_close(u[0, 0], u[0, 1])


@pytest.mark.parametrize("prototype", PROTOTYPES)
def test_ema_prototype_update_stays_unit_norm_and_moves_to_positives(prototype):
    cfg = tiny_cat_config(prototype=prototype)
    model = CATModel(cfg)
    target = torch.nn.functional.normalize(torch.randn(cfg.feat_dim), dim=0)
    positives = target + 0.01 * torch.randn(50, cfg.feat_dim)
    before = model.prototypes.clone()
    sim_before = (model.prototypes[0] @ target).max()
    for _ in range(600):  # 0.99^600 ~ 0.002 of the start is left
        model.update_prototype("wheeled", positives)
    norms = model.prototypes.norm(dim=-1)
    torch.testing.assert_close(norms, torch.ones_like(norms))
    assert (model.prototypes[0] @ target).max() > max(0.95, float(sim_before))
    if prototype != "shared":  # the other robots' prototypes are untouched
        assert torch.equal(model.prototypes[1:], before[1:])


def test_config_errors_are_user_errors():
    with pytest.raises(CatvizError, match="conditioning"):
        CATConfig(conditioning="film")
    with pytest.raises(CatvizError, match="prototype"):
        CATConfig(prototype="none")
    with pytest.raises(CatvizError, match="terrain classes"):
        CATConfig(profile_names=("a",), profile_vectors=((1.0, 0.5),))
    model = CATModel(tiny_cat_config())
    with pytest.raises(CatvizError, match="not in this checkpoint"):
        model.profile_index(["hovercraft"])


def test_unit_matches_f_normalize_including_zero_vectors():
    x = torch.randn(2, 32, 9, 7)
    x[0, :, 3, 4] = 0.0  # a zero feature stays zero, as F.normalize leaves it
    got = unit(x, dim=1)
    want = torch.nn.functional.normalize(x, dim=1)
    assert torch.allclose(got, want, atol=3e-7)
    assert torch.count_nonzero(got[0, :, 3, 4]) == 0


@pytest.mark.parametrize(
    ("low_side", "size", "k"), [(112, 224, 1), (16, 32, 3), (7, 13, 2), (1, 2, 1), (5, 5, 1)]
)
def test_low_resolution_scores_equal_the_full_size_formula(low_side, size, k):
    """HeadFeatures.scores (quadratic form of neighbour products, no (D, 224, 224) map)
    against max_k zᵀ u of the full-size unit features, borders, odd sizes and a zero
    feature included."""
    g = torch.Generator().manual_seed(low_side)
    low = torch.randn(2, 3, 8, low_side, low_side, generator=g)
    low[0, 1, :, 0, 0] = 0.0
    z = torch.nn.functional.normalize(torch.randn(3, k, 8, generator=g), dim=-1)
    head = HeadFeatures(low, size)
    want = torch.einsum("rkd,brdhw->brkhw", z, head.full()).amax(dim=2).clamp(-1, 1)
    got = head.scores(z)
    assert got.shape == (2, 3, size, size)
    assert torch.allclose(got, want, atol=1e-6), float((got - want).abs().max())


def test_infer_scores_what_forward_scores():
    model = CATModel(tiny_cat_config(prototype="multiple", num_prototypes=2)).eval()
    f_vis, s = _inputs(model.config, batch=2)
    idx = model.profile_index(["wheeled", "legged", "atv"])
    with torch.no_grad():
        out = model(f_vis, s, idx)
        modulated, scores = model.infer(f_vis, s, idx)
    assert torch.equal(modulated, out.modulated)
    assert torch.allclose(scores, out.scores, atol=1e-6)


@pytest.mark.parametrize("channels_last", [False, True])
def test_frozen_spade_equals_the_trained_formula(channels_last):
    """Inference's one-conv SPADE (SPADE._frozen) gives normalized * (1 + gamma) + beta,
    with running statistics far from 0 and 1, in both memory layouts."""
    from catviz.cat.spade import SPADE

    g = torch.Generator().manual_seed(3)
    spade = SPADE(norm_nc=6, label_nc=4, hidden=5).eval()
    bn = spade.param_free_norm
    assert bn.running_mean is not None and bn.running_var is not None
    bn.running_mean.copy_(torch.randn(6, generator=g))
    bn.running_var.copy_(torch.rand(6, generator=g) * 3 + 0.1)
    x = torch.randn(2, 6, 9, 7, generator=g)
    cond = torch.rand(2, 4, 18, 14, generator=g)
    if channels_last:
        spade = spade.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        x = x.contiguous(memory_format=torch.channels_last)
    expected = spade(x, cond)  # grad enabled: the training formula
    with torch.inference_mode():
        frozen = spade(x, cond)
    assert not frozen.requires_grad
    torch.testing.assert_close(frozen, expected.detach(), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("side", [224, 60])
def test_condition_pyramid_equals_resizing_each_side(side):
    """The 2x2-mean pyramid gives each block's condition as resizing S to it does (also
    where a side does not divide S: 60 / 28 is not whole, so 14 and 28 resize S)."""
    from catviz.cat.model import _condition_pyramid
    from catviz.cat.spade import resize_condition

    s = torch.softmax(torch.randn(1, 10, side, side, generator=torch.Generator().manual_seed(1)), 1)
    sides = [14, 28, 56, 112]
    for frozen in (False, True):
        for got, n in zip(_condition_pyramid(s, sides, frozen), sides, strict=True):
            torch.testing.assert_close(got, resize_condition(s, (n, n)), atol=1e-6, rtol=1e-6)
