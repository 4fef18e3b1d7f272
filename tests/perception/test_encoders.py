"""Encoders: tiny random DINOv3 loaded via from_pretrained, and the lite CNN."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from catviz.core.errors import CatvizError
from catviz.perception.encoders import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    Encoder,
    EncoderConfig,
    build_encoder,
    normalize_depth,
    prepare_rgbd_pair,
)
from tests._random_perception import save_random_dinov3


@pytest.fixture(scope="module")
def dino_dir(tmp_path_factory):
    return save_random_dinov3(tmp_path_factory.mktemp("dinov3"), num_register_tokens=4)


def _frame(h: int = 60, w: int = 80) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
    depth[:5] = np.nan
    return rgb, depth


def test_dinov3_shapes_and_register_tokens(dino_dir):
    enc = build_encoder(EncoderConfig(kind="dinov3", source=str(dino_dir)))
    assert isinstance(enc, Encoder)
    assert enc.num_prefix_tokens == 1 + 4  # CLS + registers, read from the config
    assert enc.grid == (14, 14) and enc.dim == 32
    pixels = torch.randn(2, 3, 224, 224)
    with torch.no_grad():
        tokens = enc.backbone(pixel_values=pixels).last_hidden_state
        feats = enc(pixels)
    assert tokens.shape == (2, 1 + 4 + 196, 32)
    assert feats.shape == (2, 14, 14, 32)
    # Row-major patch order, registers dropped: patch (i, j) is token 5 + 14 i + j.
    assert torch.equal(feats[:, 3, 7], tokens[:, 5 + 14 * 3 + 7])
    assert torch.equal(feats[:, 13, 13], tokens[:, -1])


def test_dinov3_without_registers(tmp_path):
    enc = build_encoder(
        EncoderConfig(
            kind="dinov3",
            source=str(save_random_dinov3(tmp_path, num_register_tokens=0, hidden=16)),
        )
    )
    assert enc.num_prefix_tokens == 1
    with torch.no_grad():
        assert enc(torch.randn(1, 3, 224, 224)).shape == (1, 14, 14, 16)


def test_encode_runs_rgb_and_depth_as_one_batch(dino_dir):
    enc = build_encoder(EncoderConfig(kind="dinov3", source=str(dino_dir)))
    calls: list[int] = []
    enc.backbone.register_forward_hook(
        lambda m, a, kw, out: calls.append(kw["pixel_values"].shape[0]), with_kwargs=True
    )
    rgb, depth = _frame()
    with torch.no_grad():
        f_vis = enc.encode(rgb, depth)
    assert calls == [2]  # one backbone pass, batch of 2
    assert f_vis.shape == (14, 14, 64)
    pair = prepare_rgbd_pair(rgb, depth, enc.config)
    with torch.no_grad():
        f_rgb, f_depth = enc(pair[:1])[0], enc(pair[1:])[0]
    torch.testing.assert_close(f_vis[..., :32], f_rgb, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(f_vis[..., 32:], f_depth, atol=1e-5, rtol=1e-5)


def test_depth_normalisation_range_and_invalid():
    d = torch.tensor([[np.nan, 0.0, -1.0, np.inf], [1.0, 3.0, 5.0, 20.0]])
    n = normalize_depth(d, 1.0, 5.0)
    assert n[0].tolist() == [0.0, 0.0, 0.0, 0.0]  # invalid -> 0
    assert n[1].tolist() == [0.0, 0.5, 1.0, 1.0]  # linear over the range, clipped


def test_prepare_pair_replicates_depth_and_normalises():
    rgb, depth = _frame()
    cfg = EncoderConfig(kind="lite", depth_min_m=0.0, depth_max_m=10.0, image_size=32)
    pair = prepare_rgbd_pair(rgb, depth, cfg)
    assert pair.shape == (2, 3, 32, 32) and pair.dtype == torch.float32
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    raw_depth = pair[1] * std + mean  # undo ImageNet normalisation
    torch.testing.assert_close(raw_depth[0], raw_depth[1])
    torch.testing.assert_close(raw_depth[0], raw_depth[2])
    assert float(raw_depth.min()) >= -1e-6 and float(raw_depth.max()) <= 1 + 1e-6
    assert float(raw_depth[0, 0].abs().max()) < 1e-5  # NaN rows at the top -> 0


def test_lite_encoder_any_dim_and_grid():
    enc = build_encoder(EncoderConfig(kind="lite", lite_dim=24, image_size=64))
    assert isinstance(enc, Encoder)
    rgb, depth = _frame()
    with torch.no_grad():
        f_vis = enc.encode(rgb, depth)
    assert enc.grid == (4, 4) and f_vis.shape == (4, 4, 48)
    assert not any(p.requires_grad for p in enc.parameters())  # frozen at inference


def test_bad_configs_are_user_errors():
    with pytest.raises(CatvizError, match="multiple of 16"):
        EncoderConfig(image_size=100)
    with pytest.raises(CatvizError, match="depth range"):
        EncoderConfig(depth_min_m=5.0, depth_max_m=1.0)
    with pytest.raises(CatvizError, match="hub id"):
        build_encoder(EncoderConfig(kind="dinov3"))


def test_unreachable_hub_id_is_a_quick_user_error():
    t0 = time.perf_counter()
    with pytest.raises(CatvizError, match="cannot load DINOv3"):
        build_encoder(EncoderConfig(kind="dinov3", source="facebook/no-such-dinov3"))
    assert time.perf_counter() - t0 < 20  # HF_HUB_OFFLINE=1: no network retries
