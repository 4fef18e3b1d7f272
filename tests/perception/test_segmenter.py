"""Segmenters: tiny random CLIPSeg loaded via from_pretrained, and the lite CNN."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from catviz.core.errors import CatvizError
from catviz.core.terrain import NUM_TERRAIN_CLASSES, TERRAIN_PROMPTS
from catviz.perception.segmenter import Segmenter, SegmenterConfig, build_segmenter
from tests._random_perception import (
    TINY_CLIPSEG_SIZE,
    random_prompt_ids,
    save_random_clipseg,
)


@pytest.fixture(scope="module")
def clipseg_dir(tmp_path_factory):
    return save_random_clipseg(tmp_path_factory.mktemp("clipseg"))


@pytest.fixture(scope="module")
def clipseg(clipseg_dir):
    ids, mask = random_prompt_ids(NUM_TERRAIN_CLASSES)
    cfg = SegmenterConfig(
        kind="clipseg", source=str(clipseg_dir), image_size=TINY_CLIPSEG_SIZE, out_size=32
    )
    return build_segmenter(cfg, input_ids=ids, attention_mask=mask)


def test_default_prompts_are_the_terrain_classes():
    assert SegmenterConfig().prompts == TERRAIN_PROMPTS


def test_shared_vision_equals_documented_per_prompt_path(clipseg):
    """Image encoded once + expanded == the image repeated once per prompt."""
    ids, mask = random_prompt_ids(NUM_TERRAIN_CLASSES)
    pixels = torch.randn(1, 3, TINY_CLIPSEG_SIZE, TINY_CLIPSEG_SIZE)
    with torch.no_grad():
        shared = clipseg.logits(pixels)
        documented = clipseg.model(
            input_ids=ids,
            attention_mask=mask,
            pixel_values=pixels.expand(NUM_TERRAIN_CLASSES, -1, -1, -1),
        ).logits
    assert shared.shape == documented.shape == (10, TINY_CLIPSEG_SIZE, TINY_CLIPSEG_SIZE)
    torch.testing.assert_close(shared, documented, atol=1e-5, rtol=1e-5)


def test_vision_tower_runs_once_and_text_never_per_frame(clipseg):
    vision_batches: list[int] = []
    text_calls: list[int] = []
    h1 = clipseg.model.clip.vision_model.embeddings.register_forward_hook(
        lambda m, a, out: vision_batches.append(out.shape[0])
    )
    h2 = clipseg.model.clip.text_model.register_forward_hook(lambda m, a, out: text_calls.append(1))
    try:
        rgb = np.random.default_rng(0).integers(0, 256, (40, 56, 3), dtype=np.uint8)
        with torch.no_grad():
            for _ in range(2):
                clipseg.segment(rgb)
    finally:
        h1.remove()
        h2.remove()
    assert vision_batches == [1, 1]  # one image pass per frame, not one per prompt
    assert text_calls == []  # prompt embeddings were computed when the segmenter was built
    assert clipseg.prompt_embeddings.shape == (10, 16)


def test_softmax_over_prompts_sums_to_one_on_a_non_square_image(clipseg):
    assert isinstance(clipseg, Segmenter)
    rgb = np.random.default_rng(1).integers(0, 256, (48, 80, 3), dtype=np.uint8)
    with torch.no_grad():
        s = clipseg.segment(rgb)
    assert s.shape == (32, 32, 10)  # square model frame, out_size
    assert float(s.min()) >= 0.0 and float(s.max()) <= 1.0
    torch.testing.assert_close(s.sum(-1), torch.ones(32, 32), atol=1e-5, rtol=0)


def test_lite_segmenter():
    seg = build_segmenter(SegmenterConfig(kind="lite", image_size=64, out_size=48))
    assert isinstance(seg, Segmenter)
    rgb = np.random.default_rng(2).integers(0, 256, (30, 50, 3), dtype=np.uint8)
    with torch.no_grad():
        s = seg.segment(rgb)
    assert s.shape == (48, 48, 10)
    torch.testing.assert_close(s.sum(-1), torch.ones(48, 48), atol=1e-5, rtol=0)


def test_missing_tokenizer_is_a_user_error(clipseg_dir):
    cfg = SegmenterConfig(kind="clipseg", source=str(clipseg_dir), image_size=64)
    with pytest.raises(CatvizError, match="tokenizer"):
        build_segmenter(cfg)


def test_wrong_number_of_tokenised_prompts(clipseg_dir):
    ids, mask = random_prompt_ids(3)
    cfg = SegmenterConfig(kind="clipseg", source=str(clipseg_dir), image_size=64)
    with pytest.raises(CatvizError, match="tokenised prompts"):
        build_segmenter(cfg, input_ids=ids, attention_mask=mask)
