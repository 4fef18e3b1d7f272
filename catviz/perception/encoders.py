"""Frozen visual encoders f: RGB and depth -> patch feature grids (paper eq. 2).

Two implementations share one interface (:class:`Encoder`):

- :class:`DINOv3Encoder` wraps ``transformers.DINOv3ViTModel`` loaded with
  ``from_pretrained(hub id or local folder)``. Tokens are ``[CLS, registers, patches]``;
  the first ``1 + config.num_register_tokens`` are dropped.
- :class:`LiteEncoder`, a small strided CNN with the same output grid. It is the offline
  default (no weights need downloading); its weights live in the CAT checkpoint.

Both take the RGB image and the depth image (as a 3-channel image) as ONE batch of 2,
so the backbone runs once per frame, and return ``F_vis = concat(F, F_depth)``.

Preprocessing is done by hand because torchvision (and with it the HF image processors)
does not import beside torch 2.13 here: antialiased resize to the square model input,
scale to [0, 1], ImageNet mean/std.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from catviz.errors import CatvizError
from catviz.perception.hub import load_frozen

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class EncoderConfig:
    """Which encoder to build and how to preprocess for it.

    ``kind``: ``"dinov3"`` (``source`` = hub id or local folder) or ``"lite"``.
    ``image_size``: square model input in pixels; must be a multiple of the patch size
    (16 for both kinds), 224 -> a 14x14 grid.
    ``depth_min_m``/``depth_max_m``: metres mapped to 0 and 1; values outside are
    clipped, NaN/inf/<=0 (invalid) become 0.
    ``lite_dim``/``lite_widths``: output feature dim d and hidden widths of the lite CNN.
    """

    kind: Literal["dinov3", "lite"] = "lite"
    source: str | None = None
    image_size: int = 224
    depth_min_m: float = 0.0
    depth_max_m: float = 10.0
    lite_dim: int = 128
    lite_widths: tuple[int, ...] = field(default=(24, 48, 96))

    def __post_init__(self) -> None:
        self.lite_widths = tuple(int(w) for w in self.lite_widths)
        if self.image_size % 16:
            raise CatvizError(f"encoder image_size {self.image_size} is not a multiple of 16")
        if not self.depth_max_m > self.depth_min_m:
            raise CatvizError(
                f"depth range [{self.depth_min_m}, {self.depth_max_m}] m is empty; "
                "set depth_max_m > depth_min_m"
            )


@runtime_checkable
class Encoder(Protocol):
    """Frozen per-frame feature extractor.

    ``forward(pixels)``: pixels (B, 3, S, S) float, ImageNet-normalised ->
    (B, h, w, d) patch features. ``encode(rgb, depth)``: one frame -> F_vis (h, w, 2d).
    """

    config: EncoderConfig
    dim: int  # d, per modality
    grid: tuple[int, int]  # (h, w)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor: ...

    def encode(self, rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor
               ) -> torch.Tensor: ...


def _to_chw_float(rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    t = torch.as_tensor(np.ascontiguousarray(rgb)) if isinstance(rgb, np.ndarray) else rgb
    if t.ndim != 3 or t.shape[-1] != 3:
        raise CatvizError(f"RGB image must be (H, W, 3), got shape {tuple(t.shape)}")
    return t.permute(2, 0, 1).float() / 255.0


def normalize_depth(depth: np.ndarray | torch.Tensor, depth_min_m: float, depth_max_m: float
                    ) -> torch.Tensor:
    """(H, W) metres -> (H, W) float32 in [0, 1]; invalid (NaN, inf, <= 0) -> 0.

    0 is the image's black, so the backbone sees holes as "no signal" rather than as
    "very near" or "very far".
    """
    d = torch.as_tensor(np.asarray(depth, dtype=np.float32)) if isinstance(depth, np.ndarray) \
        else depth.float()
    if d.ndim != 2:
        raise CatvizError(f"depth image must be (H, W) metres, got shape {tuple(d.shape)}")
    valid = torch.isfinite(d) & (d > 0)
    scaled = ((d - depth_min_m) / (depth_max_m - depth_min_m)).clamp(0.0, 1.0)
    return torch.where(valid, scaled, torch.zeros_like(scaled))


def resize_square(img: torch.Tensor, size: int) -> torch.Tensor:
    """(..., C, H, W) -> (..., C, size, size), bilinear with antialias.

    The whole image is squashed to the square (no crop, no pad): every camera pixel has
    a model pixel and maps back by the inverse resize.
    """
    squeeze = img.ndim == 3
    x = img.unsqueeze(0) if squeeze else img
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True,
                          align_corners=False)
    return x[0] if squeeze else x


def imagenet_normalize(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> ImageNet mean/std normalised."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def prepare_rgbd_pair(rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor,
                      config: EncoderConfig) -> torch.Tensor:
    """One RGB-D frame -> the (2, 3, S, S) float32 batch ``[rgb, depth x3]``.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres, NaN invalid. RGB and depth may
    differ in size (each is resized to S). Depth is normalised and replicated to three
    channels, then gets the same ImageNet normalisation as RGB so that the frozen
    backbone sees it as a grey image in its usual input range.
    """
    rgb_t = resize_square(_to_chw_float(rgb), config.image_size)
    d = normalize_depth(depth, config.depth_min_m, config.depth_max_m)
    d_t = resize_square(d.unsqueeze(0), config.image_size).expand(3, -1, -1)
    return imagenet_normalize(torch.stack([rgb_t, d_t]))


class _EncodeMixin:
    """Shared ``encode``: one batch of 2 through ``forward``, channels concatenated."""

    config: EncoderConfig

    def encode(self, rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor
               ) -> torch.Tensor:
        """rgb (H, W, 3) uint8 + depth (H, W) m -> F_vis (h, w, 2d) = concat(F, F_depth)."""
        p = next(self.parameters())  # type: ignore[attr-defined]
        pixels = prepare_rgbd_pair(rgb, depth, self.config).to(device=p.device, dtype=p.dtype)
        feats = self.forward(pixels)  # type: ignore[attr-defined]  # (2, h, w, d)
        return torch.cat([feats[0], feats[1]], dim=-1)


class DINOv3Encoder(_EncodeMixin, nn.Module):
    """Frozen DINOv3 ViT through transformers; output the patch-token grid (B, h, w, d)."""

    def __init__(self, config: EncoderConfig, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        from transformers import DINOv3ViTModel

        self.config = config
        self.backbone = load_frozen(DINOv3ViTModel, config.source, dtype, "DINOv3 encoder",
                                    "--encoder")
        hf = self.backbone.config
        self.patch_size = int(hf.patch_size)
        if config.image_size % self.patch_size:
            raise CatvizError(
                f"encoder image_size {config.image_size} is not a multiple of the "
                f"DINOv3 patch size {self.patch_size}"
            )
        # Read from the config: the hub ViT-S/B have 4 registers, a default config has 0.
        self.num_prefix_tokens = 1 + int(hf.num_register_tokens)
        self.dim = int(hf.hidden_size)
        g = config.image_size // self.patch_size
        self.grid = (g, g)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (B, 3, S, S) normalised -> patch features (B, S/16, S/16, d)."""
        b, _, hgt, wid = pixels.shape
        tokens = self.backbone(pixel_values=pixels).last_hidden_state
        patches = tokens[:, self.num_prefix_tokens:]
        h, w = hgt // self.patch_size, wid // self.patch_size
        if patches.shape[1] != h * w:
            raise RuntimeError(f"DINOv3 gave {patches.shape[1]} patch tokens, expected {h * w}")
        return patches.reshape(b, h, w, self.dim)


class LiteEncoder(_EncodeMixin, nn.Module):
    """Small CNN with total stride 16: (B, 3, S, S) -> (B, S/16, S/16, lite_dim).

    Four stride-2 conv-BN-ReLU stages. Its weights are stored in the CAT checkpoint
    (random init until trained); it stays frozen at inference like DINOv3.
    """

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        widths = (*config.lite_widths, config.lite_dim)
        if len(widths) != 4:
            raise CatvizError("lite encoder needs three hidden widths (four stride-2 stages)")
        layers: list[nn.Module] = []
        fin = 3
        for i, fout in enumerate(widths):
            layers += [nn.Conv2d(fin, fout, 3, stride=2, padding=1, bias=False),
                       nn.BatchNorm2d(fout)]
            if i < len(widths) - 1:
                # No ReLU on the last stage: features stay signed, like ViT tokens.
                layers.append(nn.ReLU(inplace=True))
            fin = fout
        self.net = nn.Sequential(*layers)
        self.dim = config.lite_dim
        g = config.image_size // 16
        self.grid = (g, g)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (B, 3, S, S) -> (B, S/16, S/16, d)."""
        return self.net(pixels).permute(0, 2, 3, 1)


def build_encoder(config: EncoderConfig, dtype: torch.dtype = torch.float32
                  ) -> DINOv3Encoder | LiteEncoder:
    """The encoder named by ``config``, in eval mode with frozen weights."""
    if config.kind == "dinov3":
        enc: DINOv3Encoder | LiteEncoder = DINOv3Encoder(config, dtype=dtype)
    elif config.kind == "lite":
        enc = LiteEncoder(config).to(dtype)
    else:
        raise CatvizError(f"unknown encoder kind {config.kind!r}; use 'dinov3' or 'lite'")
    return enc.eval().requires_grad_(False)
