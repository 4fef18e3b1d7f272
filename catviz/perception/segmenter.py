"""Terrain segmenters: RGB -> S in [0,1]^{H x W x C}, softmax over the C prompts.

Three implementations (the first two share the interface :class:`Segmenter`):

- :class:`HeadSegmenter`, the offline default: a small trained head on the frozen
  EfficientNet-Lite0 maps of the frame (stride 4, 8 and the 16 x 16 grid of RGB and
  depth features) plus the normalised depth, so it sees texture, edges, ImageNet
  semantics and geometry. It reads :class:`~catviz.perception.encoders.EncoderTaps`
  (``segment_taps``), so the backbone runs once per frame for encoder and segmenter.

- :class:`CLIPSegSegmenter` wraps ``transformers.CLIPSegForImageSegmentation``.
  The documented usage repeats the image once per prompt through the CLIP vision
  tower. Here the image goes through the tower ONCE and the extracted hidden states are
  expanded to all prompts before the (cheap) CLIPSeg decoder: identical logits, about
  5.5x faster for 10 prompts. Only the vision layers up to ``max(extract_layers)`` run,
  since the pooled output of the last layers is not used for text-conditioned
  segmentation. The prompt embeddings are computed once, when the segmenter is built.
- :class:`LiteSegmenter`, a small CNN with the same output, whose weights live in the
  CAT checkpoint (random init until trained).

Square input: the frame is squashed (antialiased resize, no crop or pad) to the
segmenter's square input, exactly as the encoders do, so S is in the same square model
frame as the features and maps back to the camera image by the inverse resize.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_PROMPTS
from catviz.perception.encoders import (
    EncoderTaps,
    _to_chw_float,
    imagenet_normalize,
    resize_square,
)
from catviz.perception.hub import load_frozen


@dataclass
class SegmenterConfig:
    """Which segmenter to build.

    ``kind``: ``"head"`` (on the EfficientNet encoder's maps), ``"clipseg"`` (``source`` =
    hub id or local folder) or ``"lite"``.
    ``prompts``: the C text prompts, in the order of the traversability vectors.
    ``image_size``: square input in pixels (CLIPSeg was trained at 352).
    ``out_size``: side of the returned S, the model's square resolution (224).
    ``lite_widths``: hidden widths of the lite CNN.
    ``head_widths``: (grid, stride-8, stride-4) widths of the feature head;
    ``head_in``: its input channels (2d of the grid, s8 and s4 channels).
    """

    kind: Literal["head", "clipseg", "lite"] = "head"
    source: str | None = None
    prompts: tuple[str, ...] = TERRAIN_PROMPTS
    image_size: int = 352
    out_size: int = 224
    lite_widths: tuple[int, ...] = field(default=(16, 32, 48))
    head_widths: tuple[int, ...] = field(default=(96, 64, 48))
    head_in: tuple[int, ...] = field(default=(2784, 40, 24))

    def __post_init__(self) -> None:
        self.prompts = tuple(str(p) for p in self.prompts)
        self.lite_widths = tuple(int(w) for w in self.lite_widths)
        self.head_widths = tuple(int(w) for w in self.head_widths)
        self.head_in = tuple(int(w) for w in self.head_in)
        if len(self.prompts) < 2:
            raise CatvizError("the segmenter needs at least two prompts (softmax over prompts)")


@runtime_checkable
class Segmenter(Protocol):
    """Per-frame terrain semantics.

    ``logits(pixels)``: (1, 3, S, S) normalised -> (C, S', S') raw scores.
    ``segment(rgb)``: (H, W, 3) uint8 -> S (out_size, out_size, C), sums to 1 over C.
    """

    config: SegmenterConfig
    num_classes: int

    def logits(self, pixels: torch.Tensor) -> torch.Tensor: ...

    def segment(self, rgb: np.ndarray | torch.Tensor) -> torch.Tensor: ...


class _SegmentMixin:
    config: SegmenterConfig

    def logits(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (1, 3, S, S) -> logits (C, s, s); each segmenter defines it."""
        raise NotImplementedError

    def segment(self, rgb: np.ndarray | torch.Tensor) -> torch.Tensor:
        """rgb (H, W, 3) uint8 -> S (out_size, out_size, C) float, softmax over prompts.

        Softmax first, then the antialiased bilinear resize: its weights are
        non-negative and sum to one, so S still sums to 1 per pixel after resizing.
        """
        p = next(self.parameters())  # type: ignore[attr-defined]
        pixels = imagenet_normalize(resize_square(_to_chw_float(rgb), self.config.image_size)[None])
        logits = self.logits(pixels.to(device=p.device, dtype=p.dtype))  # (C, s, s)
        return probs_from_logits(logits, self.config.out_size)


class CLIPSegSegmenter(_SegmentMixin, nn.Module):
    """Frozen CLIPSeg: image encoded once, hidden states expanded to all C prompts.

    ``input_ids``/``attention_mask`` (C, L) may be given directly (tests: transformers
    ships no CLIP tokenizer vocabulary offline); otherwise the prompts are tokenised
    with ``CLIPSegProcessor.from_pretrained(source)``.
    """

    def __init__(
        self,
        config: SegmenterConfig,
        dtype: torch.dtype = torch.float32,
        input_ids: torch.Tensor | None = None,
        attention_mask: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        from transformers import CLIPSegForImageSegmentation

        self.config = config
        self.model = load_frozen(
            CLIPSegForImageSegmentation, config.source, dtype, "CLIPSeg segmenter", "--segmenter"
        )
        self.num_classes = len(config.prompts)
        self.extract_layers = [int(i) for i in self.model.config.extract_layers]
        if input_ids is None:
            assert config.source  # load_frozen refused a missing source
            input_ids, attention_mask = self._tokenize(config.source, config.prompts)
        if input_ids.shape[0] != self.num_classes:
            raise CatvizError(
                f"{input_ids.shape[0]} tokenised prompts for {self.num_classes} prompts"
            )
        with torch.no_grad():
            emb = self.model.get_conditional_embeddings(
                batch_size=self.num_classes, input_ids=input_ids, attention_mask=attention_mask
            )
        # Fixed prompts: their embeddings are a per-run constant, not recomputed per frame.
        self.register_buffer("prompt_embeddings", emb.to(dtype), persistent=False)

    @staticmethod
    def _tokenize(source: str, prompts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        from transformers import CLIPSegProcessor

        try:
            processor = CLIPSegProcessor.from_pretrained(source)
        except (OSError, ValueError, TypeError) as exc:
            raise CatvizError(
                f"cannot load the CLIPSeg tokenizer from {source!r}: "
                f"{str(exc).splitlines()[0]} (the folder needs the tokenizer files)"
            ) from None
        tok = processor.tokenizer(list(prompts), padding=True, return_tensors="pt")
        return tok["input_ids"], tok["attention_mask"]

    def vision_activations(self, pixels: torch.Tensor) -> list[torch.Tensor]:
        """pixels (1, 3, S, S) -> the hidden states of ``extract_layers``, each (1, T, d).

        The same computation as CLIPSeg's vision tower, stopped after the last layer the
        decoder reads.
        """
        vm = self.model.clip.vision_model
        h = vm.pre_layrnorm(vm.embeddings(pixels, interpolate_pos_encoding=True))
        wanted = set(self.extract_layers)
        acts: dict[int, torch.Tensor] = {}
        for i, layer in enumerate(vm.encoder.layers[: max(wanted) + 1]):
            h = layer(h, None)
            if i in wanted:
                acts[i] = h
        return [acts[i] for i in self.extract_layers]

    def logits(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (1, 3, S, S) -> logits (C, S, S), one image pass for all prompts."""
        if pixels.shape[0] != 1:
            raise ValueError("CLIPSegSegmenter.logits takes one image")
        acts = self.vision_activations(pixels)
        c = self.num_classes
        expanded = [a.expand(c, -1, -1) for a in acts]
        out = self.model.decoder(expanded, self.prompt_embeddings)
        return out.logits.reshape(c, *out.logits.shape[-2:])


class LiteSegmenter(_SegmentMixin, nn.Module):
    """Small CNN: (1, 3, S, S) -> (C, S/4, S/4) logits; stride 4 is enough for S at 224."""

    def __init__(self, config: SegmenterConfig) -> None:
        super().__init__()
        self.config = config
        self.num_classes = len(config.prompts)
        w1, w2, w3 = config.lite_widths
        self.net = nn.Sequential(
            nn.Conv2d(3, w1, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(w1),
            nn.ReLU(inplace=True),
            nn.Conv2d(w1, w2, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(w2),
            nn.ReLU(inplace=True),
            # Dilated 3x3: a wider context at stride 4 without another downsampling.
            nn.Conv2d(w2, w3, 3, padding=2, dilation=2, bias=False),
            nn.BatchNorm2d(w3),
            nn.ReLU(inplace=True),
            nn.Conv2d(w3, self.num_classes, 1),
        )

    def logits(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (1, 3, S, S) -> logits (C, S/4, S/4)."""
        return self.net(pixels)[0]


def _conv_bn_relu(fin: int, fout: int, k: int, dilation: int = 1) -> list[nn.Module]:
    return [
        nn.Conv2d(fin, fout, k, padding=dilation * (k // 2), dilation=dilation, bias=False),
        nn.BatchNorm2d(fout),
        nn.ReLU(inplace=True),
    ]


class HeadSegmenter(nn.Module):
    """Terrain head on frozen backbone maps: taps -> (B, C, S/4, S/4) logits.

    A top-down path, as in FPN: the grid features (RGB and depth, 14 x 14 at 224 px:
    each cell sees ~200 px of context, a whole step or boulder) are reduced and
    upsampled onto the stride-8 map, then onto the stride-4 map with the depth image
    and its vertical and horizontal gradients (a step is a depth discontinuity), and
    two 3 x 3 convs (one dilated) decide per stride-4 pixel.
    """

    def __init__(self, config: SegmenterConfig) -> None:
        super().__init__()
        self.config = config
        self.num_classes = len(config.prompts)
        w16, w8, w4 = config.head_widths
        c16, c8, c4 = config.head_in
        self.grid = nn.Sequential(*_conv_bn_relu(c16, w16, 1))
        self.mid = nn.Sequential(*_conv_bn_relu(w16 + c8, w8, 3))
        self.fine = nn.Sequential(
            *_conv_bn_relu(w8 + c4 + 3, w4, 3),
            *_conv_bn_relu(w4, w4, 3, dilation=2),
            nn.Conv2d(w4, self.num_classes, 1),
        )

    def logits_taps(self, taps: EncoderTaps) -> torch.Tensor:
        """Batched taps -> logits (B, C, S/4, S/4)."""
        x = self.grid(taps.f_vis.permute(0, 3, 1, 2))
        x = F.interpolate(x, size=taps.s8.shape[-2:], mode="bilinear", align_corners=False)
        x = self.mid(torch.cat([x, taps.s8], dim=1))
        x = F.interpolate(x, size=taps.s4.shape[-2:], mode="bilinear", align_corners=False)
        d = F.interpolate(taps.depth, size=taps.s4.shape[-2:], mode="area")
        dy = F.pad(d[..., 1:, :] - d[..., :-1, :], (0, 0, 0, 1))
        dx = F.pad(d[..., :, 1:] - d[..., :, :-1], (0, 1, 0, 0))
        # gradients scaled so a 0.2 m step at 10 m range gives ~1
        return self.fine(torch.cat([x, taps.s4, d, 50 * dy, 50 * dx], dim=1))

    def segment_taps(self, taps: EncoderTaps) -> torch.Tensor:
        """Taps of ONE frame -> S (out_size, out_size, C), softmax over the prompts."""
        return probs_from_logits(self.logits_taps(taps)[0], self.config.out_size)


AnySegmenter = HeadSegmenter | CLIPSegSegmenter | LiteSegmenter


def build_segmenter(
    config: SegmenterConfig,
    dtype: torch.dtype = torch.float32,
    input_ids: torch.Tensor | None = None,
    attention_mask: torch.Tensor | None = None,
) -> AnySegmenter:
    """The segmenter named by ``config``, in eval mode with frozen weights."""
    if config.kind == "head":
        seg: AnySegmenter = HeadSegmenter(config).to(dtype)
    elif config.kind == "clipseg":
        seg = CLIPSegSegmenter(
            config, dtype=dtype, input_ids=input_ids, attention_mask=attention_mask
        )
    elif config.kind == "lite":
        seg = LiteSegmenter(config).to(dtype)
    else:
        raise CatvizError(
            f"unknown segmenter kind {config.kind!r}; use 'head', 'clipseg' or 'lite'"
        )
    return seg.eval().requires_grad_(False)


def probs_from_logits(logits: torch.Tensor, out_size: int) -> torch.Tensor:
    """(C, s, s) logits -> (out_size, out_size, C) float32 softmax over the C prompts."""
    probs = torch.softmax(logits.float(), dim=0)
    return resize_square(probs[None], out_size)[0].permute(1, 2, 0)
