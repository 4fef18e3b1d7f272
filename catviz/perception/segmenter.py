"""Terrain segmenters: RGB -> S in [0,1]^{H x W x C}, softmax over the C prompts.

Two implementations share one interface (:class:`Segmenter`):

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
from torch import nn

from catviz.errors import CatvizError
from catviz.perception.encoders import _to_chw_float, imagenet_normalize, resize_square
from catviz.perception.hub import load_frozen
from catviz.terrain import TERRAIN_PROMPTS


@dataclass
class SegmenterConfig:
    """Which segmenter to build.

    ``kind``: ``"clipseg"`` (``source`` = hub id or local folder) or ``"lite"``.
    ``prompts``: the C text prompts, in the order of the traversability vectors.
    ``image_size``: square input in pixels (CLIPSeg was trained at 352).
    ``out_size``: side of the returned S, the model's square resolution (224).
    ``lite_widths``: hidden widths of the lite CNN.
    """

    kind: Literal["clipseg", "lite"] = "lite"
    source: str | None = None
    prompts: tuple[str, ...] = TERRAIN_PROMPTS
    image_size: int = 352
    out_size: int = 224
    lite_widths: tuple[int, ...] = field(default=(16, 32, 48))

    def __post_init__(self) -> None:
        self.prompts = tuple(str(p) for p in self.prompts)
        self.lite_widths = tuple(int(w) for w in self.lite_widths)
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

    def __init__(self, config: SegmenterConfig, dtype: torch.dtype = torch.float32,
                 input_ids: torch.Tensor | None = None,
                 attention_mask: torch.Tensor | None = None) -> None:
        super().__init__()
        from transformers import CLIPSegForImageSegmentation

        self.config = config
        self.model = load_frozen(CLIPSegForImageSegmentation, config.source, dtype,
                                 "CLIPSeg segmenter", "--segmenter")
        self.num_classes = len(config.prompts)
        self.extract_layers = [int(i) for i in self.model.config.extract_layers]
        if input_ids is None:
            input_ids, attention_mask = self._tokenize(config.source, config.prompts)
        if input_ids.shape[0] != self.num_classes:
            raise CatvizError(f"{input_ids.shape[0]} tokenised prompts for "
                              f"{self.num_classes} prompts")
        with torch.no_grad():
            emb = self.model.get_conditional_embeddings(
                batch_size=self.num_classes, input_ids=input_ids, attention_mask=attention_mask)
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
            nn.Conv2d(3, w1, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(w1),
            nn.ReLU(inplace=True),
            nn.Conv2d(w1, w2, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(w2),
            nn.ReLU(inplace=True),
            # Dilated 3x3: a wider context at stride 4 without another downsampling.
            nn.Conv2d(w2, w3, 3, padding=2, dilation=2, bias=False), nn.BatchNorm2d(w3),
            nn.ReLU(inplace=True),
            nn.Conv2d(w3, self.num_classes, 1),
        )

    def logits(self, pixels: torch.Tensor) -> torch.Tensor:
        """pixels (1, 3, S, S) -> logits (C, S/4, S/4)."""
        return self.net(pixels)[0]


def build_segmenter(config: SegmenterConfig, dtype: torch.dtype = torch.float32,
                    input_ids: torch.Tensor | None = None,
                    attention_mask: torch.Tensor | None = None
                    ) -> CLIPSegSegmenter | LiteSegmenter:
    """The segmenter named by ``config``, in eval mode with frozen weights."""
    if config.kind == "clipseg":
        seg: CLIPSegSegmenter | LiteSegmenter = CLIPSegSegmenter(
            config, dtype=dtype, input_ids=input_ids, attention_mask=attention_mask)
    elif config.kind == "lite":
        seg = LiteSegmenter(config).to(dtype)
    else:
        raise CatvizError(f"unknown segmenter kind {config.kind!r}; use 'clipseg' or 'lite'")
    return seg.eval().requires_grad_(False)


def probs_from_logits(logits: torch.Tensor, out_size: int) -> torch.Tensor:
    """(C, s, s) logits -> (out_size, out_size, C) float32 softmax over the C prompts."""
    probs = torch.softmax(logits.float(), dim=0)
    return resize_square(probs[None], out_size)[0].permute(1, 2, 0)


