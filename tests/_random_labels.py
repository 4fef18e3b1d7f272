"""Tiny random GroundingDINO and SAM 2 video folders, for tests (no downloads here).

Built from configs and written with ``save_pretrained``, so they load through the same
``from_pretrained`` code a hub id uses. A few MB, milliseconds a frame. The architectural
constraints found on transformers 5.27: SAM 2's memory attention expects 64-channel
mask memories and a hidden size above it; a Hiera global-attention block must not be the
first (query-pooling) block of a stage; GroundingDINO needs ``d_model`` divisible by 32
and at least two decoder layers.
"""

from __future__ import annotations

from pathlib import Path

import torch

TINY_SAM_SIZE = 128
DETECTOR_VOCAB = (
    "[PAD]",
    "[UNK]",
    "[CLS]",
    "[SEP]",
    "[MASK]",
    ".",
    "ground",
    "road",
    "path",
    "trail",
    "gravel",
    "grass",
    "dirt",
)


def save_tiny_grounding_dino(folder: str | Path, seed: int = 0) -> Path:
    """A random GroundingDINO (Swin + BERT, 2 decoder layers) plus a BERT tokenizer."""
    from transformers import (
        BertConfig,
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        SwinConfig,
    )

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    backbone = SwinConfig(
        image_size=64,
        embed_dim=8,
        depths=[1, 1, 1, 1],
        num_heads=[1, 1, 1, 1],
        window_size=2,
        out_features=["stage2", "stage3", "stage4"],
    )
    text = BertConfig(
        vocab_size=len(DETECTOR_VOCAB),
        hidden_size=32,
        num_hidden_layers=1,
        num_attention_heads=2,
        intermediate_size=32,
        max_position_embeddings=32,
    )
    cfg = GroundingDinoConfig(
        backbone_config=backbone,
        text_config=text,
        d_model=32,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_queries=10,
        max_text_len=16,
        num_feature_levels=3,
        encoder_n_points=2,
        decoder_n_points=2,
        use_timm_backbone=False,
    )
    torch.manual_seed(seed)
    GroundingDinoForObjectDetection(cfg).save_pretrained(folder)
    vocab = folder / "vocab.txt"
    vocab.write_text("\n".join(DETECTOR_VOCAB) + "\n")
    BertTokenizer(str(vocab)).save_pretrained(folder)
    return folder


def save_tiny_sam2_video(folder: str | Path, seed: int = 0) -> Path:
    """A random SAM 2 video model at ``TINY_SAM_SIZE`` px (Hiera 4 stages, 1 memory layer)."""
    from transformers import Sam2VideoConfig, Sam2VideoModel
    from transformers.models.sam2.configuration_sam2 import Sam2HieraDetConfig, Sam2VisionConfig

    s = TINY_SAM_SIZE
    backbone = Sam2HieraDetConfig(
        hidden_size=12,
        num_attention_heads=1,
        image_size=[s, s],
        blocks_per_stage=[1, 1, 2, 1],
        embed_dim_per_stage=[12, 24, 48, 96],
        num_attention_heads_per_stage=[1, 1, 1, 1],
        window_size_per_stage=[4, 4, 4, 4],
        global_attention_blocks=[3],
        window_positional_embedding_background_size=[2, 2],
    )
    vision = Sam2VisionConfig(
        backbone_config=backbone,
        backbone_channel_list=[96, 48, 24, 12],
        backbone_feature_sizes=[[s // 4] * 2, [s // 8] * 2, [s // 16] * 2],
        fpn_hidden_size=128,
    )
    cfg = Sam2VideoConfig(
        vision_config=vision,
        prompt_encoder_config=dict(
            hidden_size=128, image_size=s, patch_size=16, mask_input_channels=4
        ),
        mask_decoder_config=dict(
            hidden_size=128,
            mlp_dim=64,
            num_hidden_layers=1,
            num_attention_heads=2,
            iou_head_hidden_dim=32,
        ),
        image_size=s,
        memory_attention_hidden_size=128,
        memory_attention_num_layers=1,
        memory_attention_num_attention_heads=1,
        memory_attention_feed_forward_hidden_size=64,
        memory_attention_rope_feat_sizes=[s // 16, s // 16],
        memory_encoder_hidden_size=128,
        memory_encoder_output_channels=64,
        mask_downsampler_embed_dim=128,
        memory_fuser_embed_dim=128,
        memory_fuser_intermediate_dim=64,
    )
    torch.manual_seed(seed)
    folder = Path(folder)
    Sam2VideoModel(cfg).save_pretrained(folder)
    return folder
