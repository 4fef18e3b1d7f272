"""Named model presets and untrained checkpoints built from them.

- ``offline``: the frozen EfficientNet-Lite0 ImageNet encoder (d = 1392) + the feature-
  head segmenter + a narrower decoder; the offline default, fast on a CPU, and the only
  one with real pretrained weights installable here. The shipped ``model/cat-lite`` is
  trained on catworld by ``python experiments/reproduce.py`` (see its MODEL_CARD.md).
- ``lite``: the earlier lite CNN encoder (d = 128) + lite segmenter, both trained from
  scratch on catworld: no real-world semantics; kept as a comparison.
- ``paper``: DINOv3 + CLIPSeg with Table I dims (d' = 384, D = 64); d follows the
  encoder (768 for ViT-B/16 as in the paper, 384 for ViT-S/16).

Write an untrained lite checkpoint with ``python -m catviz.cat.presets DIR``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from catviz.cat.checkpoint import STORED_ENCODERS, STORED_SEGMENTERS, save_pretrained
from catviz.cat.model import CATConfig, CATModel
from catviz.perception.encoders import EncoderConfig, build_encoder
from catviz.perception.segmenter import SegmenterConfig, build_segmenter
from catviz.profiles import RobotProfile, load_profiles

DINOV3_VITB16 = "facebook/dinov3-vitb16-pretrain-lvd1689m"
DINOV3_VITS16 = "facebook/dinov3-vits16-pretrain-lvd1689m"
CLIPSEG_RD64 = "CIDAS/clipseg-rd64-refined"


@dataclass
class Preset:
    """The three configs that make one model."""

    cat: CATConfig
    encoder: EncoderConfig
    segmenter: SegmenterConfig


def lite_preset(profiles: dict[str, RobotProfile] | None = None) -> Preset:
    """Lite encoder/segmenter, decoder (128, 64, 32, 32), SPADE hidden 32, D = 32."""
    cat = CATConfig(
        enc_dim=128, fused_dim=128, feat_dim=32, decoder_channels=(128, 64, 32, 32), spade_hidden=32
    )
    return Preset(
        cat=cat.with_profiles(profiles or load_profiles()),
        encoder=EncoderConfig(kind="lite", lite_dim=128),
        segmenter=SegmenterConfig(kind="lite", image_size=224),
    )


def offline_preset(profiles: dict[str, RobotProfile] | None = None) -> Preset:
    """EfficientNet-Lite0 + feature-head segmenter, the lite decoder (d' = 128, D = 32)."""
    cat = CATConfig(
        enc_dim=1392,
        fused_dim=128,
        feat_dim=32,
        decoder_channels=(128, 64, 32, 32),
        spade_hidden=32,
    )
    return Preset(
        cat=cat.with_profiles(profiles or load_profiles()),
        encoder=EncoderConfig(kind="efficientnet"),
        segmenter=SegmenterConfig(kind="head", image_size=224),
    )


def paper_preset(
    profiles: dict[str, RobotProfile] | None = None,
    *,
    encoder_source: str = DINOV3_VITB16,
    segmenter_source: str = CLIPSEG_RD64,
    enc_dim: int = 768,
) -> Preset:
    """DINOv3 + CLIPSeg (352 px input) + the Table I decoder; enc_dim must be the
    encoder's hidden size (ViT-S/16: 384, ViT-B/16: 768)."""
    cat = CATConfig(enc_dim=enc_dim)
    return Preset(
        cat=cat.with_profiles(profiles or load_profiles()),
        encoder=EncoderConfig(kind="dinov3", source=encoder_source),
        segmenter=SegmenterConfig(kind="clipseg", source=segmenter_source),
    )


def save_untrained(path: str | Path, preset: Preset, seed: int = 0) -> Path:
    """A random-init checkpoint of ``preset`` (trained-here parts included), marked
    untrained."""
    torch.manual_seed(seed)
    model = CATModel(preset.cat)
    enc = build_encoder(preset.encoder) if preset.encoder.kind in STORED_ENCODERS else None
    seg = build_segmenter(preset.segmenter) if preset.segmenter.kind in STORED_SEGMENTERS else None
    return save_pretrained(
        path,
        model,
        preset.encoder,
        preset.segmenter,
        encoder=enc,
        segmenter=seg,
        provenance={
            "trained": False,
            "seed": seed,
            "note": "random init; weights come from the training issue",
        },
    )


if __name__ == "__main__":  # pragma: no cover - a maintenance command
    out = save_untrained(sys.argv[1] if len(sys.argv) > 1 else "model/cat-lite", offline_preset())
    print(f"wrote {out}")
