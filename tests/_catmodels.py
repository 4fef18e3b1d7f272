"""Tiny random DINOv3 / CLIPSeg models for the model tests, saved with save_pretrained.

They are loaded back through the same ``from_pretrained`` path that hub ids use. Sizes
are chosen so a whole model saves in well under 1 MB and runs in milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import torch

from catviz.cat.model import CATConfig
from catviz.profiles import load_profiles

TINY_CLIPSEG_SIZE = 64  # CLIPSeg input side in the tests (patch 16 -> 4x4 tokens)


def save_tiny_dinov3(folder: Path, num_register_tokens: int = 4, hidden: int = 32) -> Path:
    """A 2-layer DINOv3 ViT with patch 16 and ``num_register_tokens`` registers."""
    from transformers import DINOv3ViTConfig, DINOv3ViTModel

    cfg = DINOv3ViTConfig(hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=2,
                          num_attention_heads=2, num_register_tokens=num_register_tokens,
                          patch_size=16, image_size=224)
    torch.manual_seed(0)
    DINOv3ViTModel(cfg).save_pretrained(folder)
    return folder


def save_tiny_clipseg(folder: Path) -> Path:
    """A CLIPSeg with 4 vision layers (extract layers 1, 2), projection dim 16."""
    from transformers import CLIPSegConfig, CLIPSegForImageSegmentation

    cfg = CLIPSegConfig(
        text_config=dict(vocab_size=99, hidden_size=32, intermediate_size=37,
                         num_hidden_layers=2, num_attention_heads=2,
                         max_position_embeddings=16, bos_token_id=0, eos_token_id=1,
                         pad_token_id=1),
        vision_config=dict(hidden_size=32, intermediate_size=37, num_hidden_layers=4,
                           num_attention_heads=2, image_size=TINY_CLIPSEG_SIZE,
                           patch_size=16),
        projection_dim=16, extract_layers=(1, 2), reduce_dim=16,
        decoder_num_attention_heads=2, decoder_intermediate_size=32)
    torch.manual_seed(0)
    CLIPSegForImageSegmentation(cfg).save_pretrained(folder)
    return folder


def prompt_ids(num_prompts: int = 10, length: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    """Pre-tokenised prompts (C, L): distinct random ids, then the EOS id 1.

    transformers ships no CLIP vocabulary offline, so the tests pass ids directly.
    """
    g = torch.Generator().manual_seed(1)
    ids = torch.randint(2, 99, (num_prompts, length), generator=g)
    ids[:, -1] = 1
    return ids, torch.ones_like(ids)


def tiny_cat_config(enc_dim: int = 16, grid: int = 2, **kw) -> CATConfig:
    """A CAT config with all four profiles and tiny widths; output side = 16 * grid."""
    cfg = CATConfig(enc_dim=enc_dim, fused_dim=16, feat_dim=8, grid=grid,
                    decoder_channels=(16, 8, 8, 8), spade_hidden=8, **kw)
    return cfg.with_profiles(load_profiles())
