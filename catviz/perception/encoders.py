"""Frozen visual encoders f: RGB and depth -> patch feature grids (paper eq. 2).

Three implementations share one interface (:class:`Encoder`):

- :class:`EfficientNetEncoder`, the offline default: EfficientNet-Lite0 with its real
  ImageNet weights (installed from PyPI, see :mod:`catviz.perception.efficientnet`).
  Features: the stride-16 map (112 channels) concatenated with the stride-32 head
  (1280 channels) upsampled to the same 14 x 14 grid, d = 1392. It also hands its
  stride-4 and stride-8 maps to the feature-head segmenter (:meth:`encode_taps`), so
  the backbone runs once per frame for both.
- :class:`DINOv3Encoder` wraps ``transformers.DINOv3ViTModel`` loaded with
  ``from_pretrained(hub id or local folder)``. Tokens are ``[CLS, registers, patches]``;
  the first ``1 + config.num_register_tokens`` are dropped.
- :class:`LiteEncoder`, a small strided CNN with the same output grid, trained here from
  scratch on catworld; its weights live in the CAT checkpoint. Kept so that older
  checkpoints still load and as the "no real-world semantics" comparison.

Both take the RGB image and the depth image (as a 3-channel image) as ONE batch of 2,
so the backbone runs once per frame, and return ``F_vis = concat(F, F_depth)``.

Preprocessing is done by hand because torchvision (and with it the HF image processors)
does not import beside torch 2.13 here: antialiased resize to the square model input,
scale to [0, 1], then the normalisation the backbone was trained with (ImageNet
mean/std for DINOv3 and the lite CNN, (x - 127) / 128 for EfficientNet-Lite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from catviz.core.errors import CatvizError
from catviz.perception import efficientnet
from catviz.perception.hub import load_frozen

#: How depth metres become the [0, 1] grey image the frozen backbone sees.
DEPTH_SCALES = ("linear", "log")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class EncoderConfig:
    """Which encoder to build and how to preprocess for it.

    ``kind``: ``"efficientnet"`` (the installed EfficientNet-Lite0 ImageNet weights),
    ``"dinov3"`` (``source`` = hub id or local folder) or ``"lite"``.
    ``image_size``: square model input in pixels; must be a multiple of the patch size
    (16 for both kinds), 224 -> a 14x14 grid.
    ``depth_min_m``/``depth_max_m``: metres mapped to 0 and 1; values outside are
    clipped, NaN/inf/<=0 (invalid) become 0. ``depth_scale``: ``"linear"`` in metres, or
    ``"log"`` (log metres, needs ``depth_min_m`` > 0): one range then resolves a room
    at 1 m and a street at 50 m, where a linear 0-10 m range saturates outdoors.
    ``lite_dim``/``lite_widths``: output feature dim d and hidden widths of the lite CNN.
    ``weights_sha256``: (efficientnet) the sha256 of the weights file the features were
    made with; a checkpoint stores it and refuses to load against another file.
    """

    kind: Literal["efficientnet", "dinov3", "lite"] = "efficientnet"
    source: str | None = None
    image_size: int = 224
    depth_min_m: float = 0.0
    depth_max_m: float = 10.0
    depth_scale: Literal["linear", "log"] = "linear"
    lite_dim: int = 128
    lite_widths: tuple[int, ...] = field(default=(24, 48, 96))
    weights_sha256: str | None = None

    def __post_init__(self) -> None:
        self.lite_widths = tuple(int(w) for w in self.lite_widths)
        if self.image_size % 16:
            raise CatvizError(f"encoder image_size {self.image_size} is not a multiple of 16")
        if not self.depth_max_m > self.depth_min_m:
            raise CatvizError(
                f"depth range [{self.depth_min_m}, {self.depth_max_m}] m is empty; "
                "set depth_max_m > depth_min_m"
            )
        if self.depth_scale not in DEPTH_SCALES:
            raise CatvizError(
                f"depth_scale {self.depth_scale!r}: choose one of {', '.join(DEPTH_SCALES)}"
            )
        if self.depth_scale == "log" and not self.depth_min_m > 0:
            raise CatvizError(f"depth_scale 'log' needs depth_min_m > 0, got {self.depth_min_m}")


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

    def encode(
        self, rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor
    ) -> torch.Tensor: ...


def _to_chw_float(rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    t = torch.as_tensor(np.ascontiguousarray(rgb)) if isinstance(rgb, np.ndarray) else rgb
    if t.ndim != 3 or t.shape[-1] != 3:
        raise CatvizError(f"RGB image must be (H, W, 3), got shape {tuple(t.shape)}")
    return t.permute(2, 0, 1).float() / 255.0


def normalize_depth(
    depth: np.ndarray | torch.Tensor,
    depth_min_m: float,
    depth_max_m: float,
    scale: str = "linear",
) -> torch.Tensor:
    """(H, W) metres -> (H, W) float32 in [0, 1]; invalid (NaN, inf, <= 0) -> 0.

    ``scale`` "linear": (d - min) / (max - min); "log": the same in log metres.
    0 is the image's black, so the backbone sees holes as "no signal" rather than as
    "very near" or "very far".
    """
    d = (
        torch.as_tensor(np.asarray(depth, dtype=np.float32))
        if isinstance(depth, np.ndarray)
        else depth.float()
    )
    if d.ndim != 2:
        raise CatvizError(f"depth image must be (H, W) metres, got shape {tuple(d.shape)}")
    valid = torch.isfinite(d) & (d > 0)
    if scale == "log":
        lo, hi = math.log(depth_min_m), math.log(depth_max_m)
        scaled = ((torch.log(d.clamp_min(depth_min_m)) - lo) / (hi - lo)).clamp(0.0, 1.0)
    else:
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
        x = F.interpolate(
            x, size=(size, size), mode="bilinear", antialias=True, align_corners=False
        )
    return x[0] if squeeze else x


def imagenet_normalize(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> ImageNet mean/std normalised."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def input_normalize(x: torch.Tensor, kind: str) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> the input range the ``kind`` backbone was trained on."""
    return efficientnet.lite_normalize(x) if kind == "efficientnet" else imagenet_normalize(x)


def square_rgbd(
    rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor, config: EncoderConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """One RGB-D frame -> rgb (3, S, S) in [0, 1] and depth (1, S, S) in [0, 1]."""
    rgb_t = resize_square(_to_chw_float(rgb), config.image_size)
    d = normalize_depth(depth, config.depth_min_m, config.depth_max_m, config.depth_scale)
    return rgb_t, resize_square(d.unsqueeze(0), config.image_size)


def prepare_rgbd_pair(
    rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor, config: EncoderConfig
) -> torch.Tensor:
    """One RGB-D frame -> the (2, 3, S, S) float32 batch ``[rgb, depth x3]``.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres, NaN invalid. RGB and depth may
    differ in size (each is resized to S). Depth is normalised and replicated to three
    channels, then gets the same input normalisation as RGB so that the frozen
    backbone sees it as a grey image in its usual input range.
    """
    rgb_t, d_t = square_rgbd(rgb, depth, config)
    return input_normalize(torch.stack([rgb_t, d_t.expand(3, -1, -1)]), config.kind)


class _EncodeMixin:
    """Shared ``encode``: one batch of 2 through ``forward``, channels concatenated."""

    config: EncoderConfig

    def encode(
        self, rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor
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
        self.backbone = load_frozen(
            DINOv3ViTModel, config.source, dtype, "DINOv3 encoder", "--encoder"
        )
        hf = self.backbone.config
        ps = hf.patch_size  # an int for DINOv3; the config type also allows (h, w)
        self.patch_size = int(ps if isinstance(ps, int) else ps[0])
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
        patches = tokens[:, self.num_prefix_tokens :]
        h, w = hgt // self.patch_size, wid // self.patch_size
        if patches.shape[1] != h * w:
            raise RuntimeError(f"DINOv3 gave {patches.shape[1]} patch tokens, expected {h * w}")
        return patches.reshape(b, h, w, self.dim)


@dataclass
class EncoderTaps:
    """What the feature-head segmenter reads for B frames (model square frame, S = 224).

    f_vis (B, h, w, 2d): concat(F_rgb, F_depth), what ``encode`` returns; s4 (B, 24,
    S/4, S/4) and s8 (B, 40, S/8, S/8): the backbone's early RGB maps (edges, texture);
    depth (B, 1, S, S): normalised depth in [0, 1], 0 = invalid.
    """

    f_vis: torch.Tensor
    s4: torch.Tensor
    s8: torch.Tensor
    depth: torch.Tensor


class EfficientNetEncoder(_EncodeMixin, nn.Module):
    """Frozen EfficientNet-Lite0 (ImageNet): (B, 3, S, S) -> (B, S/16, S/16, 1392).

    The weights come only from the installed package; ``config.weights_sha256``, when
    set (a trained checkpoint sets it), must match that file.
    """

    def __init__(self, config: EncoderConfig, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        self.config = config
        path = efficientnet.weights_path()
        sha = efficientnet.file_sha256(path)
        if config.weights_sha256 is not None and config.weights_sha256 != sha:
            raise CatvizError(
                f"{path}: sha256 {sha[:12]}... differs from the {config.weights_sha256[:12]}... "
                f"the checkpoint was trained with; install {efficientnet.WEIGHTS_PACKAGE}"
                "==0.1.0 or retrain the checkpoint"
            )
        self.weights_sha256 = sha
        # Frozen: BatchNorm folded into the convolutions (faster, same features).
        self.backbone = efficientnet.fold_batchnorm(efficientnet.load_pretrained(path)).to(dtype)
        self.dim = efficientnet.LITE0_STAGES[4].out + efficientnet.HEAD_CHANNELS
        g = config.image_size // 16
        self.grid = (g, g)

    def pyramid(self, pixels: torch.Tensor) -> dict[str, torch.Tensor]:
        """pixels (B, 3, S, S) normalised -> the backbone maps plus ``grid`` (B, d, h, w)."""
        maps = self.backbone.features(pixels)
        head = F.interpolate(
            maps["head"], size=maps["s16"].shape[-2:], mode="bilinear", align_corners=False
        )
        maps["grid"] = torch.cat([maps["s16"], head], dim=1)
        return maps

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (B, 3, S, S) normalised -> (B, S/16, S/16, d)."""
        return self.pyramid(pixels)["grid"].permute(0, 2, 3, 1)

    def taps(self, rgb01: torch.Tensor, depth01: torch.Tensor) -> EncoderTaps:
        """rgb (B, 3, S, S) and depth (B, 1, S, S), both in [0, 1] -> :class:`EncoderTaps`.

        RGB and depth of each frame go through the backbone as one batch of 2B.
        """
        b = rgb01.shape[0]
        p = next(self.parameters())
        pixels = input_normalize(
            torch.cat([rgb01, depth01.expand(-1, 3, -1, -1)]), self.config.kind
        ).to(device=p.device, dtype=p.dtype)
        maps = self.pyramid(pixels)
        grid = maps["grid"].permute(0, 2, 3, 1)
        return EncoderTaps(
            f_vis=torch.cat([grid[:b], grid[b:]], dim=-1),
            s4=maps["s4"][:b],
            s8=maps["s8"][:b],
            depth=depth01.to(device=p.device, dtype=p.dtype),
        )

    def encode_taps(
        self, rgb: np.ndarray | torch.Tensor, depth: np.ndarray | torch.Tensor
    ) -> EncoderTaps:
        """One frame: rgb (H, W, 3) uint8 + depth (H, W) m -> taps with B = 1."""
        rgb_t, d_t = square_rgbd(rgb, depth, self.config)
        return self.taps(rgb_t[None], d_t[None])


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
            layers += [
                nn.Conv2d(fin, fout, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(fout),
            ]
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


AnyEncoder = EfficientNetEncoder | DINOv3Encoder | LiteEncoder


def build_encoder(config: EncoderConfig, dtype: torch.dtype = torch.float32) -> AnyEncoder:
    """The encoder named by ``config``, in eval mode with frozen weights."""
    if config.kind == "efficientnet":
        enc: AnyEncoder = EfficientNetEncoder(config, dtype=dtype)
    elif config.kind == "dinov3":
        enc = DINOv3Encoder(config, dtype=dtype)
    elif config.kind == "lite":
        enc = LiteEncoder(config).to(dtype)
    else:
        raise CatvizError(
            f"unknown encoder kind {config.kind!r}; use 'efficientnet', 'dinov3' or 'lite'"
        )
    return enc.eval().requires_grad_(False)
