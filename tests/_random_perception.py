"""Random-weight DINOv3 / CLIPSeg folders built from configs, for tests and benchmarks.

No weights can be downloaded here, so tests and ``benchmarks/model.py`` build models
from configs, ``save_pretrained`` them to a folder and load them back through the same
``from_pretrained`` path that a hub id uses. Random weights cost the same compute as
trained ones.

Sizes: ``"tiny"`` (a few hundred KB, milliseconds) or the real architectures:
DINOv3 ``"vits16"`` / ``"vitb16"`` (4 register tokens, as on the hub) and CLIPSeg
``"rd64-refined"`` (CLIP ViT-B/16 vision tower, 352 px, reduce_dim 64, complex
transposed convolution).
"""

from __future__ import annotations

from pathlib import Path

import torch

TINY_CLIPSEG_SIZE = 64  # CLIPSeg input side of the tiny model (patch 16 -> 4x4 tokens)

_DINOV3 = {
    "vits16": dict(
        hidden_size=384,
        intermediate_size=1536,
        num_hidden_layers=12,
        num_attention_heads=6,
        layerscale_value=1e-5,
    ),
    "vitb16": dict(
        hidden_size=768,
        intermediate_size=3072,
        num_hidden_layers=12,
        num_attention_heads=12,
        layerscale_value=1e-5,
    ),
}


def save_random_dinov3(
    folder: str | Path,
    size: str = "tiny",
    *,
    num_register_tokens: int = 4,
    hidden: int = 32,
    seed: int = 0,
) -> Path:
    """Write a random DINOv3 ViT (patch 16, 224 px) with ``save_pretrained``.

    size: "tiny" (2 layers, ``hidden`` wide), "vits16" or "vitb16".
    """
    from transformers import DINOv3ViTConfig, DINOv3ViTModel

    if size == "tiny":
        arch = dict(
            hidden_size=hidden,
            intermediate_size=2 * hidden,
            num_hidden_layers=2,
            num_attention_heads=2,
        )
    else:
        arch = _DINOV3[size]
    cfg = DINOv3ViTConfig(
        **arch, num_register_tokens=num_register_tokens, patch_size=16, image_size=224
    )
    torch.manual_seed(seed)
    folder = Path(folder)
    DINOv3ViTModel(cfg).save_pretrained(folder)
    return folder


def save_random_clipseg(folder: str | Path, size: str = "tiny", seed: int = 0) -> Path:
    """Write a random CLIPSeg with ``save_pretrained``.

    size: "tiny" (4 vision layers, extract 1 and 2, 64 px) or "rd64-refined" (the
    CIDAS/clipseg-rd64-refined architecture). Text ids: BOS 0, EOS 1 in "tiny".
    """
    from transformers import CLIPSegConfig, CLIPSegForImageSegmentation

    if size == "tiny":
        cfg = CLIPSegConfig(
            text_config=dict(
                vocab_size=99,
                hidden_size=32,
                intermediate_size=37,
                num_hidden_layers=2,
                num_attention_heads=2,
                max_position_embeddings=16,
                bos_token_id=0,
                eos_token_id=1,
                pad_token_id=1,
            ),
            vision_config=dict(
                hidden_size=32,
                intermediate_size=37,
                num_hidden_layers=4,
                num_attention_heads=2,
                image_size=TINY_CLIPSEG_SIZE,
                patch_size=16,
            ),
            projection_dim=16,
            extract_layers=(1, 2),
            reduce_dim=16,
            decoder_num_attention_heads=2,
            decoder_intermediate_size=32,
        )
    elif size == "rd64-refined":
        cfg = CLIPSegConfig(
            vision_config=dict(patch_size=16, image_size=352),
            extract_layers=(3, 6, 9),
            reduce_dim=64,
            use_complex_transposed_convolution=True,
        )
    else:
        raise ValueError(f"unknown CLIPSeg size {size!r}")
    torch.manual_seed(seed)
    folder = Path(folder)
    CLIPSegForImageSegmentation(cfg).save_pretrained(folder)
    return folder


def random_prompt_ids(
    num_prompts: int = 10, length: int = 6, vocab: int = 99
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pre-tokenised prompts (C, L) and their attention mask: random ids ending in EOS.

    transformers ships no CLIP vocabulary offline, so tests and benchmarks pass ids.
    The EOS id is 1 for "tiny" and ``vocab - 1`` (49407) for the real vocabulary.
    """
    g = torch.Generator().manual_seed(1)
    ids = torch.randint(2, min(vocab, 49406), (num_prompts, length), generator=g)
    ids[:, -1] = 1 if vocab < 1000 else vocab - 1
    return ids, torch.ones_like(ids)
