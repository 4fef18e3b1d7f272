"""Training data: frozen features cached on disk, label masks in the model frame.

The encoder and the segmenter are frozen, so their outputs are computed ONCE per frame
and cached in ``<cache>/<encoder key>/<recording key>.safetensors`` (never a pickle):

- ``f_vis`` (N, h, w, 2d) float32: concat(F_rgb, F_depth), exactly ``encoder.encode``;
- ``semantic`` (N, C, s, s) float32: softmax over the prompts at the segmenter's native
  output resolution (56 x 56 for the lite and head segmenters; at most the model's 224). The
  antialiased resize to 224 happens when a batch is built, as ``probs_from_logits`` does
  at inference, so training sees exactly what inference computes;
- ``stamp_ns`` and ``frame_index`` (N,) int64: which frames these are.

The encoder key hashes the encoder and segmenter configs and the weights trained here
(lite encoder, lite or head segmenter) or the frozen weights' sha256, so a retrained
segmenter never reads stale features; the recording key is the folder name
plus a digest of its file names and sizes.

Label masks are not cached (projecting the trajectory takes ~1 s per 120 frames): the
trajectory ribbon and its safety-buffered widening come from :class:`catviz.pipeline.
Pipeline`, the dense mask from the labels folder (``classic`` backend) or, when a
frame has no label, from the route grown over the segmenter's segments (or the buffered
trajectory; :data:`DENSE_FALLBACKS`, counted and reported). All
masks are resized (nearest) from the camera image to the model's square frame, the same
squash the encoder applies.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from catviz.config import ReplayConfig
from catviz.core import atomic
from catviz.core.errors import CatvizError
from catviz.core.topics import GT_SEMANTIC_TOPIC, GT_TRAVERSABLE_PREFIX
from catviz.geometry.elevation import pixel_geometry
from catviz.io.frame import Frame
from catviz.io.holdout import FrameFilter
from catviz.io.recordings import robot_of
from catviz.io.sync import FrameSource
from catviz.labels.seeds import make_seeds
from catviz.perception.encoders import (
    AnyEncoder,
    EfficientNetEncoder,
    _to_chw_float,
    imagenet_normalize,
    prepare_rgbd_pair,
    resize_square,
    square_rgbd,
)
from catviz.perception.segmenter import AnySegmenter, HeadSegmenter
from catviz.pipeline import Pipeline, footprint_for
from catviz.profiles import RobotProfile
from catviz.scoring.positives import load_route, paired_run, project_route, to_square
from catviz.train.densify import densify
from catviz.train.settings import NEGATIVE_SOURCES

CACHE_VERSION = 1
GT_SEMANTIC = GT_SEMANTIC_TOPIC
GT_TRAVERSABLE = GT_TRAVERSABLE_PREFIX
#: What stands in for the dense label of a frame without one: "segments" (the route grown
#: over the frozen segmenter's class segments, :mod:`catviz.train.densify`, the offline
#: stand-in for the paper's SAM 2 masks) or "buffered-trajectory" (the safety-buffered
#: ribbon only, the earlier behaviour).
DENSE_FALLBACKS = ("segments", "buffered-trajectory")


# ----------------------------------------------------------------------------- discovery


def recording_key(path: Path) -> str:
    """Folder/file name + a digest of its files' names and sizes (stable across copies)."""
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f"{f.relative_to(path.parent)}:{f.stat().st_size};".encode())
    return f"{path.stem}-{h.hexdigest()[:10]}"


def encoder_key(encoder: AnyEncoder, segmenter: AnySegmenter) -> str:
    """Digest of the encoder and segmenter configs and weights (16 hex chars)."""
    h = hashlib.sha256(f"v{CACHE_VERSION}".encode())
    for module in (encoder, segmenter):
        h.update(json.dumps(asdict(module.config), sort_keys=True).encode())
        h.update(str(getattr(module, "weights_sha256", "")).encode())
        if getattr(module.config, "kind", "") in ("lite", "head"):
            for k, v in sorted(module.state_dict().items()):
                h.update(k.encode())
                h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- io helpers


def atomic_save_safetensors(
    tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str] | None = None
) -> None:
    """Write a safetensors file so that a reader never sees a half-written one."""
    atomic.atomic_save_safetensors(path, tensors, metadata)


# ----------------------------------------------------------------------------- data


@dataclass
class PairedMasks:
    """Another robot's executed route through the same scene, seen in these frames.

    traj / buffered (N, S, S) bool: that robot's footprint ribbon and safety-buffered
    mask, projected from the point of its route nearest to this camera over its horizon
    (:func:`catviz.scoring.positives.project_route`); seen (N,) bool: frames where the route
    passes near and shows at least one pixel (the others carry no label for it).
    dense: the route grown over the segmenter's segments (``dense_fallback="segments"``).
    """

    run: str
    traj: torch.Tensor
    buffered: torch.Tensor
    seen: torch.Tensor
    dense: torch.Tensor | None = None  # (N, S, S) grown over segments; None: traj


@dataclass
class RecordingData:
    """Everything the trainer needs from one recording, N frames, model frame S x S.

    f_vis (N, h, w, 2d) float32; semantic (N, C, s, s) float32 softmax (native size);
    traj / buffered / dense (N, S, S) bool; gt_traversable: profile -> (N, S, S) bool
    (catworld only); gt_semantic (N, S, S) uint8 class ids or None. dense_source says
    where the dense masks came from ("labels" or the fallback, per frame count).
    paired: profile -> the other robot's route in these frames (catworld paired runs), so
    that both robots have labels on the same images.
    """

    name: str
    path: Path
    robot: str
    frame_index: np.ndarray
    stamp_ns: np.ndarray
    f_vis: torch.Tensor
    semantic: torch.Tensor
    traj: torch.Tensor
    buffered: torch.Tensor
    dense: torch.Tensor
    gt_traversable: dict[str, torch.Tensor] = field(default_factory=dict)
    gt_semantic: torch.Tensor | None = None
    dense_source: dict[str, int] = field(default_factory=dict)
    paired: dict[str, PairedMasks] = field(default_factory=dict)
    # The robot's route labels every profile, each vector demoting what it cannot cross
    # (a real recording: ground a car drove is ground a wheeled or legged robot may cross;
    # there is no paired run of the other robots through the same street).
    shared_labels: bool = False
    # (N, S, S) bool: where negatives come from (the labeler's sure background); None:
    # everything outside the positives. See :data:`NEGATIVE_SOURCES`.
    background: torch.Tensor | None = None
    # profile -> (N, S, S) bool: pixels whose step or slope, from the frame's depth, is
    # known to exceed that profile's limits (:func:`rough_masks`); empty: not computed.
    too_rough: dict[str, torch.Tensor] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame_index)


#: (recording name, frames) -> dense masks (N, H, W) bool in the camera image, or None
#: per frame where no label exists. See :func:`labels_reader`.
DenseReader = Callable[[str, Sequence[Frame]], list[np.ndarray | None]]


def labels_reader(labels_root: Path | None) -> DenseReader | None:
    """A reader of dense positive masks from ``labels_root/<recording>/``, or None.

    Uses :mod:`catviz.labels` (the ``classic``/``grounded-sam2`` backends' PNG + index
    storage) when it is installed; frames are matched by stamp.
    """
    if labels_root is None:
        return None
    root = Path(labels_root)
    if not root.is_dir():
        raise CatvizError(
            f"labels folder not found: {root} (run `catviz label` first, or "
            "leave out --labels to train on trajectory masks only)"
        )
    from catviz.labels.storage import read_dense_masks

    def read(name: str, frames: Sequence[Frame]) -> list[np.ndarray | None]:
        folder = root / name
        if not folder.is_dir():
            return [None] * len(frames)
        return read_dense_masks(
            folder, [f.stamp_ns for f in frames], [(f.height, f.width) for f in frames]
        )

    return read


@torch.no_grad()
def compute_features(
    frames: Sequence[Frame], encoder: AnyEncoder, segmenter: AnySegmenter, batch: int = 8
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frozen features of frames: (N, h, w, 2d) F_vis and (N, C, s, s) softmax S.

    Batches the encoder (RGB and depth of each frame, as ``encode`` does) and the
    segmenter's logits; eval mode, so BatchNorm uses running statistics and batching
    does not change the values.
    """
    encoder.eval()
    segmenter.eval()
    p = next(encoder.parameters())
    feats, sems = [], []
    for i in range(0, len(frames), batch):
        chunk = frames[i : i + batch]
        if isinstance(segmenter, HeadSegmenter):
            if not isinstance(encoder, EfficientNetEncoder):
                raise CatvizError(
                    "the feature-head segmenter reads the EfficientNet encoder's "
                    "maps; use it with encoder kind 'efficientnet'"
                )
            f_vis, head_probs = _head_features(chunk, encoder, segmenter)
            feats.append(f_vis)
            sems.extend(head_probs)
            continue
        pairs = []
        for f in chunk:
            pairs.append(prepare_rgbd_pair(f.rgb, _depth_or_nan(f), encoder.config))
        pixels = torch.cat(pairs).to(p.device, p.dtype)  # (2B, 3, S, S): rgb, depth, ...
        out = encoder(pixels)  # (2B, h, w, d)
        feats.append(torch.cat([out[0::2], out[1::2]], dim=-1).float().cpu())
        for f in chunk:
            s = segmenter.config.image_size
            px = imagenet_normalize(resize_square(_to_chw_float(f.rgb), s)[None])
            logits = segmenter.logits(px.to(p.device, p.dtype)).float()  # (C, s', s')
            probs = torch.softmax(logits, dim=0)
            out_size = segmenter.config.out_size
            if probs.shape[-1] > out_size:  # CLIPSeg: store at the model size, not 352
                probs = resize_square(probs[None], out_size)[0]
            sems.append(probs.cpu())
    return torch.cat(feats), torch.stack(sems)


def _depth_or_nan(f: Frame) -> np.ndarray:
    """The frame's depth in metres, or all-invalid (NaN) when it has none."""
    return f.depth if f.depth is not None else np.full((f.height, f.width), np.nan, np.float32)


def _head_features(
    chunk: Sequence[Frame], encoder: EfficientNetEncoder, segmenter: HeadSegmenter
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """One backbone pass for encoder and feature-head segmenter, as CATRunner does."""
    squares = [square_rgbd(f.rgb, _depth_or_nan(f), encoder.config) for f in chunk]
    taps = encoder.taps(
        torch.stack([r for r, _ in squares]),
        torch.stack([d for _, d in squares]),
    )
    probs = torch.softmax(segmenter.logits_taps(taps).float(), dim=1).cpu()
    return taps.f_vis.float().cpu(), list(probs)


def semantic_to_model(semantic: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, s, s) cached softmax -> (B, C, size, size), the inference resize."""
    return resize_square(semantic, size)


def _read_cache(
    cache_file: Path, stamps: np.ndarray, log: Callable[[str], None]
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """(f_vis, semantic) of a feature-cache entry made for these frames, or (None, None)
    when it is for other frames or unreadable (a truncated write, a damaged disk): then
    the features are computed again and the entry replaced, with a note."""
    try:
        cached = load_file(str(cache_file))
        f_vis, semantic = cached["f_vis"], cached["semantic"]
        same = np.array_equal(cached["stamp_ns"].numpy(), stamps)
        if same and (
            len(f_vis) != len(stamps)
            or len(semantic) != len(stamps)
            or not (torch.isfinite(f_vis).all() and torch.isfinite(semantic).all())
        ):
            raise ValueError("shapes or values do not match its frames")
    except (SafetensorError, OSError, KeyError, ValueError, RuntimeError) as exc:
        log(
            f"note: feature cache entry {cache_file} is unreadable ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); recomputing it"
        )
        return None, None
    return (f_vis, semantic) if same else (None, None)


def load_recording(
    path: Path,
    *,
    profiles: dict[str, RobotProfile],
    encoder: AnyEncoder,
    segmenter: AnySegmenter,
    cache_dir: Path | None,
    out_size: int,
    dense_reader: DenseReader | None = None,
    every: int = 1,
    with_paired: bool = True,
    dense_fallback: str = "segments",
    log: Callable[[str], None] = lambda s: None,
    config: ReplayConfig | None = None,
    robot: str | None = None,
    keep: FrameFilter | None = None,
    shared_labels: bool = False,
    negatives: str = "outside",
    geometry: bool = False,
) -> RecordingData:
    """Read one recording into :class:`RecordingData`, using/creating the feature cache.

    with_paired: also project the paired run's route (see :class:`PairedMasks`).
    dense_fallback: the dense mask of frames without a label (:data:`DENSE_FALLBACKS`).
    config: the recording options (topics, intrinsics, ...), default ReplayConfig().
    robot: the profile that recorded it (default: catworld metadata or the name suffix).
    keep: only the frames it accepts (e.g. the training part of a route hold-out); its
    ``tag`` names the selection in the feature cache. shared_labels: the robot's route
    labels every profile (see :attr:`RecordingData.shared_labels`). negatives: where the
    negative pixels come from (:data:`NEGATIVE_SOURCES`).
    """
    if negatives not in NEGATIVE_SOURCES:
        raise CatvizError(f"negatives {negatives!r}: choose one of {', '.join(NEGATIVE_SOURCES)}")
    config = config or ReplayConfig()
    if robot is None:
        probe = FrameSource(path, config, next(iter(profiles.values())).mount)
        robot = robot_of(probe, path, profiles)
    elif robot not in profiles:
        raise CatvizError(f"{path}: robot {robot!r} is not a profile; known: {', '.join(profiles)}")
    source = FrameSource(path, config, profiles[robot].mount, every=every)
    pipe = Pipeline(config, profiles[robot])
    frames: list[Frame] = []
    traj, buffered, background, gt_sem = [], [], [], []
    gt_trav: dict[str, list[np.ndarray]] = {}
    rough: dict[str, list[np.ndarray]] = {}
    for frame in source:
        if keep is not None and not keep(frame):
            continue
        result = pipe.process(frame)
        tr = result.trajectory
        empty = np.zeros((frame.height, frame.width), bool)
        traj.append(to_square(tr.ribbon if tr is not None else empty, out_size))
        buffered.append(to_square(tr.buffered if tr is not None else empty, out_size))
        if negatives == "sure-background":
            background.append(to_square(make_seeds(result).background, out_size))
        gt = frame.ground_truth
        if GT_SEMANTIC in gt:
            gt_sem.append(
                cv2.resize(gt[GT_SEMANTIC], (out_size, out_size), interpolation=cv2.INTER_NEAREST)
            )
        for topic, img in gt.items():
            if topic.startswith(GT_TRAVERSABLE):
                gt_trav.setdefault(topic[len(GT_TRAVERSABLE) :], []).append(
                    to_square(img > 127, out_size)
                )
        if geometry:
            for name, mask in rough_masks(frame, profiles, out_size).items():
                rough.setdefault(name, []).append(mask)
        frames.append(frame)
    if not frames:
        raise CatvizError(f"{path}: no frames with images")
    n = len(frames)
    stamps = np.array([f.stamp_ns for f in frames], np.int64)
    index = np.array([f.index for f in frames], np.int64)

    f_vis = semantic = None
    cache_file = None
    if cache_dir is not None:
        cache_file = (
            Path(cache_dir)
            / encoder_key(encoder, segmenter)
            / f"{recording_key(path)}-every{every}{keep.tag if keep else ''}.safetensors"
        )
        if cache_file.is_file():
            f_vis, semantic = _read_cache(cache_file, stamps, log)
            if f_vis is not None:
                log(f"{path.name}: {n} frames of features from the cache")
    if f_vis is None or semantic is None:
        f_vis, semantic = compute_features(frames, encoder, segmenter)
        log(f"{path.name}: computed features of {n} frames")
        if cache_file is not None:
            atomic_save_safetensors(
                {
                    "f_vis": f_vis,
                    "semantic": semantic,
                    "stamp_ns": torch.from_numpy(stamps),
                    "frame_index": torch.from_numpy(index),
                },
                cache_file,
                metadata={"recording": path.name, "cache_version": str(CACHE_VERSION)},
            )

    def stack(masks: list[np.ndarray]) -> torch.Tensor:
        return torch.from_numpy(np.stack(masks))

    # No label for a frame: its route grown over the segmenter's segments, or the
    # buffered trajectory, stands in (see DENSE_FALLBACKS).
    if dense_fallback not in DENSE_FALLBACKS:
        raise CatvizError(
            f"dense fallback {dense_fallback!r}: choose one of {', '.join(DENSE_FALLBACKS)}"
        )
    dense_masks: list[np.ndarray | None] = (
        dense_reader(path.stem, frames) if dense_reader else [None] * n
    )
    fallback = densify(stack(traj), semantic) if dense_fallback == "segments" else stack(buffered)
    dense, source_count = [], {"labels": 0, dense_fallback: 0}
    for i, m in enumerate(dense_masks):
        if m is None:
            dense.append(fallback[i].numpy())
            source_count[dense_fallback] += 1
        else:
            dense.append(to_square(m, out_size))
            source_count["labels"] += 1

    paired = {}
    if with_paired:
        pm = paired_masks(path, robot, frames, profiles, config, out_size)
        if pm is not None:
            if dense_fallback == "segments":
                pm[1].dense = densify(pm[1].traj, semantic)
            paired[pm[0]] = pm[1]
            log(
                f"{path.name}: {pm[1].run}'s route seen in {int(pm[1].seen.sum())} of {n} "
                f"frames (labels for {pm[0]} on the same images)"
            )

    return RecordingData(
        name=path.stem,
        path=path,
        robot=robot,
        frame_index=index,
        stamp_ns=stamps,
        f_vis=f_vis,
        semantic=semantic,
        traj=stack(traj),
        buffered=stack(buffered),
        dense=stack(dense),
        gt_traversable={k: stack(v) for k, v in gt_trav.items() if len(v) == n},
        gt_semantic=stack(gt_sem) if len(gt_sem) == n else None,
        dense_source=source_count,
        paired=paired,
        shared_labels=shared_labels,
        background=stack(background) if negatives == "sure-background" else None,
        too_rough={k: stack(v) for k, v in rough.items()},
    )


def rough_masks(
    frame: Frame, profiles: dict[str, RobotProfile], out_size: int
) -> dict[str, np.ndarray]:
    """profile -> (S, S) bool: pixels of ``frame`` whose step or slope (from its depth,
    :mod:`catviz.geometry.elevation`) exceeds the profile's ``max_step_m`` /
    ``max_slope_deg``; all False without depth or poses (no evidence is no step)."""
    if frame.depth is None or frame.T_world_base is None or frame.T_base_cam is None:
        empty = np.zeros((out_size, out_size), bool)
        return {name: empty for name in profiles}
    geo = pixel_geometry(
        frame.camera,
        frame.depth,
        frame.T_world_base @ frame.T_base_cam,
        sorted({p.footprint_width_m for p in profiles.values()}),
    )
    return {
        name: to_square(geo.exceeds(p.max_step_m, p.max_slope_deg, p.footprint_width_m), out_size)
        for name, p in profiles.items()
    }


def paired_masks(
    path: Path,
    robot: str,
    frames: Sequence[Frame],
    profiles: dict[str, RobotProfile],
    config: ReplayConfig,
    out_size: int,
) -> tuple[str, PairedMasks] | None:
    """(other robot, its route's masks in ``frames``) when ``path`` has a paired run."""
    other_path = paired_run(path, robot)
    if other_path is None:
        return None
    other = "legged" if robot == "wheeled" else "wheeled"
    if other not in profiles:
        return None
    route = load_route(other_path, config)
    footprint = footprint_for(profiles[other], config)
    traj, buffered, seen = [], [], []
    for frame in frames:
        proj = project_route(frame, route, footprint, profiles[other].horizon_m)
        empty = np.zeros((out_size, out_size), bool)
        t = to_square(proj.ribbon, out_size) if proj is not None else empty
        b = to_square(proj.buffered, out_size) if proj is not None else empty
        traj.append(t)
        buffered.append(b)
        seen.append(bool(t.any()))
    return other, PairedMasks(
        other_path.name,
        torch.from_numpy(np.stack(traj)),
        torch.from_numpy(np.stack(buffered)),
        torch.tensor(seen),
    )


# ----------------------------------------------------------------------------- splitting


@dataclass
class FrameRef:
    """One frame of the training set: recording number and position in it; uid is the
    frame's stable id used to seed its pixel sampling."""

    recording: int
    position: int
    uid: int


def split_frames(
    recordings: Sequence[RecordingData], val_fraction: float
) -> tuple[list[FrameRef], list[FrameRef]]:
    """Train/validation split: the FIRST ``val_fraction`` of each recording is validation.

    A contiguous block, not a random subset: neighbouring frames at 10 Hz are nearly the
    same image, so a random split would validate on the training frames' twins. The
    first block rather than the last because a recording's last seconds have a shrinking
    (finally empty) future trajectory: the end has no positives to validate against.
    Training frames with neither a trajectory nor a dense mask are left out: they have no
    positives, so they could only move BatchNorm statistics.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise CatvizError(f"val_fraction {val_fraction} must be in [0, 1)")
    train, val = [], []
    uid = 0
    for i, rec in enumerate(recordings):
        n_val = math.ceil(len(rec) * val_fraction)
        has_positives = (rec.traj.flatten(1).any(1) | rec.dense.flatten(1).any(1)).tolist()
        for j in range(len(rec)):
            if j < n_val:
                val.append(FrameRef(i, j, uid))
            elif has_positives[j]:
                train.append(FrameRef(i, j, uid))
            uid += 1
    return train, val


def validation_frames(
    recordings: Sequence[RecordingData], first_recording: int, first_uid: int
) -> list[FrameRef]:
    """Every frame of separate validation recordings (e.g. catworld's val seeds), which
    sit in the recording list from ``first_recording`` on, with uids from ``first_uid``."""
    refs, uid = [], first_uid
    for i, rec in enumerate(recordings):
        for j in range(len(rec)):
            refs.append(FrameRef(first_recording + i, j, uid))
            uid += 1
    return refs
