"""One object the pipeline calls per frame: RGB-D + profile names -> S, Ŝ_r, T_r.

    runner = CATRunner.from_checkpoint("model/cat-lite")
    maps = runner(rgb, depth, ["wheeled", "legged"])
    maps.traversability["legged"]   # (224, 224) float32 in [-1, 1]

Per frame the encoder (RGB + depth as one batch of 2) and the segmenter run ONCE, the
Linear fusion runs once, and the decoder runs once on a batch of all requested profiles.
All outputs are at the model's square resolution (``out_size``, 224); the caller resizes
them back to the camera image (the inputs were squashed, not cropped or padded, so a
plain resize to (H, W) restores the aspect ratio).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from catviz.cat.checkpoint import from_pretrained, load_lite_weights
from catviz.cat.model import CATModel, as_numpy
from catviz.core.errors import CatvizError
from catviz.perception.encoders import (
    AnyEncoder,
    EfficientNetEncoder,
    EncoderConfig,
    LiteEncoder,
    build_encoder,
)
from catviz.perception.segmenter import (
    AnySegmenter,
    HeadSegmenter,
    LiteSegmenter,
    SegmenterConfig,
    build_segmenter,
)
from catviz.profiles import ProfileSet

DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}


@dataclass
class FrameMaps:
    """Model outputs for one frame, float32 numpy, at the model's square resolution.

    semantic: S (N, N, C), softmax over the C prompts (sums to 1 per pixel).
    modulated: per profile Ŝ_r = S ⊙ v_r, (N, N, C).
    suitability: per profile Σ_c Ŝ_r, (N, N) in [0, 1]: the robot-scaled suitability of
        each pixel (what the viewer shows as ``profiles/<p>/modulated``).
    traversability: per profile T_r = z_rᵀu, (N, N) in [-1, 1]; display (T + 1) / 2.
    timings_ms: wall time per stage: "encoder", "segmenter", "decoder", "total".
    """

    semantic: np.ndarray
    modulated: dict[str, np.ndarray] = field(default_factory=dict)
    suitability: dict[str, np.ndarray] = field(default_factory=dict)
    traversability: dict[str, np.ndarray] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)


class CATRunner:
    """Frozen encoder + segmenter + CAT model, in eval mode, on one device and dtype."""

    def __init__(
        self,
        model: CATModel,
        encoder: AnyEncoder,
        segmenter: AnySegmenter,
        *,
        class_names: Sequence[str] | None = None,
    ) -> None:
        if encoder.dim != model.config.enc_dim:
            raise CatvizError(
                f"encoder {encoder.config.source or encoder.config.kind!r} gives d="
                f"{encoder.dim} but the checkpoint expects d={model.config.enc_dim}; "
                "use the encoder the checkpoint was trained with"
            )
        if encoder.grid != (model.config.grid, model.config.grid):
            raise CatvizError(
                f"encoder grid {encoder.grid} != checkpoint grid "
                f"{model.config.grid}; set the encoder image_size to "
                f"{model.config.grid * 16}"
            )
        if isinstance(segmenter, HeadSegmenter) and not isinstance(encoder, EfficientNetEncoder):
            raise CatvizError(
                "the feature-head segmenter reads the EfficientNet encoder's "
                "maps; use it with encoder kind 'efficientnet'"
            )
        if segmenter.num_classes != model.config.num_classes:
            raise CatvizError(
                f"segmenter has {segmenter.num_classes} prompts, the "
                f"checkpoint C={model.config.num_classes}"
            )
        # The EfficientNet backbone runs ~1.25x faster on the CPU with NHWC weights
        # (oneDNN's native layout; benchmarks/model.py), and the decoder ~1.15x; the maps
        # agree to ~1e-6.
        self.model = model.eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.encoder = (
            # Module.to takes memory_format at runtime; torch's stubs omit it.
            encoder.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            if isinstance(encoder, EfficientNetEncoder)
            else encoder
        )
        self.segmenter = segmenter
        self.class_names = tuple(class_names or segmenter.config.prompts)

    @property
    def profiles(self) -> tuple[str, ...]:
        """Profile names this checkpoint can score."""
        return self.model.config.profile_names

    @property
    def out_size(self) -> int:
        """Side of the square output maps in pixels (224)."""
        return self.model.config.out_size

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        *,
        encoder: str | None = None,
        segmenter: str | None = None,
        dtype: str = "fp32",
        device: str = "cpu",
        depth_range_m: tuple[float, float] | None = None,
        clipseg_input_ids: torch.Tensor | None = None,
        clipseg_attention_mask: torch.Tensor | None = None,
        profiles: ProfileSet | None = None,
        note: Callable[[str], None] | None = None,
    ) -> CATRunner:
        """Load a checkpoint folder and build its frozen encoder and segmenter.

        encoder / segmenter: override the hub id or local folder stored in the checkpoint
        (``--encoder`` / ``--segmenter``); the kind must stay the same and the dims must
        match, else a CatvizError. dtype: "fp32" or "bf16" (every stage). depth_range_m:
        override the (min, max) metres mapped to [0, 1]. clipseg_input_ids/attention_mask:
        pre-tokenised prompts (C, L) for when no tokenizer files are at hand. profiles: the
        command's profiles; when the user named their file (``--profiles-file``) its
        vectors replace the checkpoint's for the profiles both have (e.g. a vector from
        ``catviz profiles derive``), and ``note`` hears which (once; None: silent).
        """
        if dtype not in DTYPES:
            raise CatvizError(f"dtype {dtype!r} not in {sorted(DTYPES)}")
        torch_dtype = DTYPES[dtype]
        ckpt = from_pretrained(path, map_location=device)
        enc_cfg: EncoderConfig = ckpt.encoder_config
        seg_cfg: SegmenterConfig = ckpt.segmenter_config
        if encoder is not None:
            if enc_cfg.kind != "dinov3":
                raise CatvizError(
                    f"{path}: trained with the {enc_cfg.kind} encoder; "
                    "--encoder needs a checkpoint trained with DINOv3"
                )
            enc_cfg = replace(enc_cfg, source=encoder)
        if segmenter is not None:
            if seg_cfg.kind != "clipseg":
                raise CatvizError(
                    f"{path}: trained with the {seg_cfg.kind} segmenter; "
                    "--segmenter needs a checkpoint trained with CLIPSeg"
                )
            seg_cfg = replace(seg_cfg, source=segmenter)
        if depth_range_m is not None:
            enc_cfg = replace(
                enc_cfg, depth_min_m=float(depth_range_m[0]), depth_max_m=float(depth_range_m[1])
            )
        seg_cfg = replace(seg_cfg, out_size=ckpt.model.config.out_size)
        enc = build_encoder(enc_cfg, dtype=torch_dtype)
        if isinstance(enc, LiteEncoder):
            load_lite_weights(enc, ckpt.encoder_state, ckpt.path, "lite encoder")
        seg = build_segmenter(
            seg_cfg,
            dtype=torch_dtype,
            input_ids=clipseg_input_ids,
            attention_mask=clipseg_attention_mask,
        )
        if isinstance(seg, LiteSegmenter | HeadSegmenter):
            load_lite_weights(seg, ckpt.segmenter_state, ckpt.path, f"{seg_cfg.kind} segmenter")
        model = ckpt.model.to(device=device, dtype=torch_dtype)
        runner = cls(model, enc.to(device), seg.to(device), class_names=ckpt.class_names)
        if profiles is not None and profiles.replaces_vectors:
            replaced = runner.model.set_vectors(profiles)
            if note is not None:
                note(
                    f"note: vectors of {', '.join(replaced) or 'no profile'} from "
                    f"{profiles.path} replace the checkpoint's"
                )
        return runner

    @torch.inference_mode()
    def __call__(self, rgb: np.ndarray, depth: np.ndarray, profiles: Sequence[str]) -> FrameMaps:
        """rgb (H, W, 3) uint8, depth (H, W) float32 metres (NaN invalid), profile names.

        Returns :class:`FrameMaps` at ``out_size`` x ``out_size``. The encoder and the
        segmenter run once whatever ``len(profiles)``; the decoder runs once on all (not
        at all for an empty list). Unknown names are a CatvizError listing the known ones.
        """
        if rgb.ndim != 3 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
            raise CatvizError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        idx = self.model.profile_index(list(profiles))
        t0 = time.perf_counter()
        if isinstance(self.segmenter, HeadSegmenter):
            # one backbone pass serves both: the head reads the encoder's maps
            # (__init__ refused a head segmenter without the EfficientNet encoder)
            assert isinstance(self.encoder, EfficientNetEncoder)
            taps = self.encoder.encode_taps(rgb, depth)
            f_vis = taps.f_vis[0]
            t1 = time.perf_counter()
            semantic = self.segmenter.segment_taps(taps)
        else:
            f_vis = self.encoder.encode(rgb, depth)  # (h, w, 2d)
            t1 = time.perf_counter()
            semantic = self.segmenter.segment(rgb)  # (N, N, C) float32
        t2 = time.perf_counter()
        maps = FrameMaps(semantic=as_numpy(semantic))
        if len(idx):  # no profiles: semantics only, the decoder is skipped
            dt = self.model.fuse.weight.dtype
            mod, t = self.model.infer(f_vis[None].to(dt), semantic[None].to(dt), idx)
            scores = as_numpy(t[0])  # (R, N, N)
            modulated = as_numpy(mod[0]).transpose(0, 2, 3, 1)  # (R, N, N, C)
            for i, name in enumerate(profiles):
                maps.modulated[name] = modulated[i]
                maps.suitability[name] = modulated[i].sum(axis=-1)
                maps.traversability[name] = scores[i]
        t3 = time.perf_counter()
        maps.timings_ms = {
            "encoder": (t1 - t0) * 1e3,
            "segmenter": (t2 - t1) * 1e3,
            "decoder": (t3 - t2) * 1e3,
            "total": (t3 - t0) * 1e3,
        }
        return maps


# ----------------------------------------------------------------- per-process caches
# A job of a fan-out (eval, export) runs here or in a Ray worker; either way the
# checkpoint and the profiles file are read once per process, not once per recording.

_RUNNERS: dict[tuple[str, str, str], CATRunner] = {}  # by checkpoint, dtype, profiles file
_PROFILE_SETS: dict[str, ProfileSet] = {}  # by --profiles-file


def process_profiles(profiles_file: Path | None) -> ProfileSet:
    """This process's profile set of ``--profiles-file`` (None: the default file), read
    once: the command's own in its process, a worker's first job's in a Ray worker."""
    key = str(profiles_file)
    if key not in _PROFILE_SETS:
        _PROFILE_SETS[key] = ProfileSet.load(profiles_file)
    return _PROFILE_SETS[key]


def process_runner(checkpoint: Path, dtype: str, profiles_file: Path | None) -> CATRunner:
    """This process's runner for the checkpoint (loaded once per process), with
    ``--profiles-file``'s vectors in place."""
    key = (str(checkpoint), dtype, str(profiles_file))
    if key not in _RUNNERS:
        _RUNNERS[key] = CATRunner.from_checkpoint(
            checkpoint, dtype=dtype, profiles=process_profiles(profiles_file)
        )
    return _RUNNERS[key]


def keep_runner(
    runner: CATRunner,
    checkpoint: Path,
    dtype: str,
    profiles_file: Path | None,
    profiles: ProfileSet,
) -> None:
    """Make ``runner`` and ``profiles`` (already loaded here, by the command) this
    process's for the checkpoint and ``--profiles-file``, so the jobs run in this process
    load neither again."""
    _RUNNERS[(str(checkpoint), dtype, str(profiles_file))] = runner
    _PROFILE_SETS[str(profiles_file)] = profiles
