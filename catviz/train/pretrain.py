"""Pretraining of the lite encoder and lite segmenter on catworld ground-truth semantics.

The paper's encoder (DINOv3) and segmenter (CLIPSeg) are pretrained foundation models.
Their offline stand-ins (:class:`~catviz.perception.encoders.LiteEncoder`,
:class:`~catviz.perception.segmenter.LiteSegmenter`) start random, so before the CAT
decoder is trained they learn from the ``/gt/semantic`` images of the TRAINING runs
(never the held-out split), and are frozen afterwards like the foundation models:

- **segmenter**: S from RGB. Per-pixel cross-entropy between its logits (bilinearly
  upsampled from 56 x 56 to 224 x 224) and the ground-truth class of each pixel. ``sky``
  and ``person`` are ignored: they are not terrain prompts, so, as with CLIPSeg, the
  softmax over the 10 prompts has no right answer there.
- **encoder**: a supervised patch objective. Two linear probes (one for the RGB
  features, one for the depth features; discarded afterwards) predict each 16 x 16
  patch's histogram of the 12 ground-truth classes (sky and person included) from the
  14 x 14 grid; the loss is the soft-label cross-entropy. Both modalities pass through
  the ONE shared encoder, in mixed batches as at inference, so the features become
  linearly semantic (for RGB) and geometric (for depth) at patch level.

Augmentation (both): horizontal flips and a colour gain in [0.45, 1.9] (catworld's
exposure events span that range). AdamW with cosine decay; fixed seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.terrain import (
    GROUND_SURFACE_IDS,
    GT_CLASSES,
    NUM_TERRAIN_CLASSES,
    OBSTACLE_STRUCTURE_IDS,
)
from catviz.geometry.ground import GroundRule, ground_masks
from catviz.io.frame import Frame
from catviz.io.sync import FrameSource
from catviz.perception.encoders import (
    EncoderConfig,
    LiteEncoder,
    _to_chw_float,
    imagenet_normalize,
    normalize_depth,
    resize_square,
)
from catviz.perception.segmenter import LiteSegmenter, SegmenterConfig
from catviz.profiles import RobotProfile
from catviz.scoring.metrics import nanmean
from catviz.scoring.overlap import SemanticScores
from catviz.train.dataset import GT_SEMANTIC
from catviz.train.loop import cosine_factor

if TYPE_CHECKING:
    from catviz.perception.encoders import EfficientNetEncoder
    from catviz.perception.segmenter import HeadSegmenter

NUM_GT = len(GT_CLASSES)  # 12: the terrain classes + sky + person
IGNORE = 255
#: Target codes of real-frame pixels that name a SET of classes, not one: what the depth
#: geometry says (:mod:`catviz.geometry.ground`; a real recording has no class labels).
#: Above every GT id, below IGNORE.
GROUND_SET = 250
OBSTACLE_SET = 251
SET_LABELS: dict[int, tuple[int, ...]] = {
    GROUND_SET: GROUND_SURFACE_IDS,
    OBSTACLE_SET: OBSTACLE_STRUCTURE_IDS,
}


@dataclass
class PretrainConfig:
    """Hyperparameters of the lite pretraining (chosen on the training runs only)."""

    epochs: int = 12
    batch_size: int = 16
    lr: float = 2e-3
    weight_decay: float = 1e-4
    gain_range: tuple[float, float] = (0.45, 1.9)
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SemanticFrames:
    """Frames for pretraining, at the model input size S.

    rgb (N, 3, S, S) uint8 (resized as the encoder resizes), depth (N, 1, S, S) float16
    in [0, 1] (normalised as the encoder does), semantic (N, S, S) uint8 GT class ids.
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    semantic: torch.Tensor
    names: list[str]

    def __len__(self) -> int:
        return len(self.semantic)


def load_semantic_frames(
    paths: Sequence[Path],
    profiles: dict[str, RobotProfile],
    enc_cfg: EncoderConfig,
    every: int = 1,
    keep: Callable[[str, int, int], bool] = lambda name, i, n: True,
    config: ReplayConfig | None = None,
) -> SemanticFrames:
    """RGB, depth and ``/gt/semantic`` of the frames ``keep(recording, i, n)`` selects
    (``config``: the recording options, default ReplayConfig())."""
    size = enc_cfg.image_size
    rgbs, depths, sems, names = [], [], [], []
    any_profile = next(iter(profiles.values()))
    for path in paths:
        frames = [
            f
            for f in FrameSource(path, config or ReplayConfig(), any_profile.mount, every=every)
            if GT_SEMANTIC in f.ground_truth
        ]
        for i, f in enumerate(frames):
            if not keep(path.stem, i, len(frames)):
                continue
            rgb = resize_square(_to_chw_float(f.rgb), size)
            rgbs.append((rgb * 255).round().clamp(0, 255).to(torch.uint8))
            depth = (
                f.depth if f.depth is not None else np.full((f.height, f.width), np.nan, np.float32)
            )
            d = normalize_depth(
                depth, enc_cfg.depth_min_m, enc_cfg.depth_max_m, enc_cfg.depth_scale
            )
            depths.append(resize_square(d[None], size).to(torch.float16))
            sems.append(
                torch.from_numpy(
                    cv2.resize(
                        f.ground_truth[GT_SEMANTIC], (size, size), interpolation=cv2.INTER_NEAREST
                    )
                )
            )
            names.append(path.stem)
    if not sems:
        raise ValueError("no frames with /gt/semantic: pretraining needs catworld recordings")
    return SemanticFrames(torch.stack(rgbs), torch.stack(depths), torch.stack(sems), names)


def load_geometry_frames(
    paths: Sequence[Path],
    robot: RobotProfile,
    enc_cfg: EncoderConfig,
    every: int = 1,
    keep: Callable[[Frame], bool] | None = None,
    config: ReplayConfig | None = None,
    rule: GroundRule | None = None,
) -> SemanticFrames:
    """Real frames for the segmenter: RGB, depth and depth-derived set labels.

    Each pixel's target is :data:`GROUND_SET` (on the road plane: one of the ground
    surfaces), :data:`OBSTACLE_SET` (standing up from it: one of the structures) or
    IGNORE, from the frame's metric depth and camera pose in the base
    (:func:`catviz.geometry.ground.ground_masks`). ``robot``: whose camera mount stands in
    when TF has none; ``keep``: which frames (e.g. the training part of a route hold-out).
    """
    size = enc_cfg.image_size
    rgbs, depths, sems, names = [], [], [], []
    for path in paths:
        for f in FrameSource(path, config or ReplayConfig(), robot.mount, every=every):
            if f.depth is None or f.T_base_cam is None or (keep is not None and not keep(f)):
                continue
            masks = ground_masks(f.camera, f.depth, f.T_base_cam, rule)
            target = np.full(masks.ground.shape, IGNORE, np.uint8)
            target[masks.ground] = GROUND_SET
            target[masks.obstacle] = OBSTACLE_SET
            rgb = resize_square(_to_chw_float(f.rgb), size)
            rgbs.append((rgb * 255).round().clamp(0, 255).to(torch.uint8))
            d = normalize_depth(
                f.depth, enc_cfg.depth_min_m, enc_cfg.depth_max_m, enc_cfg.depth_scale
            )
            depths.append(resize_square(d[None], size).to(torch.float16))
            sems.append(
                torch.from_numpy(cv2.resize(target, (size, size), interpolation=cv2.INTER_NEAREST))
            )
            names.append(path.stem)
    if not sems:
        raise CatvizError(
            f"{', '.join(str(p) for p in paths)}: no frames with depth and a camera pose "
            "to derive ground and obstacle labels from"
        )
    return SemanticFrames(torch.stack(rgbs), torch.stack(depths), torch.stack(sems), names)


def concat_frames(*parts: SemanticFrames) -> SemanticFrames:
    """One :class:`SemanticFrames` of several (e.g. catworld GT and real set labels)."""
    return SemanticFrames(
        torch.cat([p.rgb for p in parts]),
        torch.cat([p.depth for p in parts]),
        torch.cat([p.semantic for p in parts]),
        [n for p in parts for n in p.names],
    )


def set_label_loss(logits: torch.Tensor, sem: torch.Tensor) -> torch.Tensor:
    """Mean over set-labelled pixels of -log Σ_{c in the set} p_c (0 when there are none).

    logits (B, C, S, S), sem (B, S, S) target codes: a pixel that depth calls ground is
    right as any ground surface, so the head is free to choose which one.
    """
    logp = F.log_softmax(logits.float(), dim=1)
    terms = []
    for code, classes in SET_LABELS.items():
        m = sem == code
        if m.any():
            terms.append(-torch.logsumexp(logp[:, list(classes)], dim=1)[m])
    return torch.cat(terms).mean() if terms else logits.sum() * 0.0


def head_loss(logits: torch.Tensor, sem: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Class-weighted cross-entropy on pixels with one class (catworld GT; sky and person
    ignored) plus :func:`set_label_loss` on pixels with a set (real frames)."""
    targets = segmenter_targets(sem)
    loss = set_label_loss(logits, sem)
    if bool((targets != IGNORE).any()):
        loss = loss + F.cross_entropy(logits, targets, weight=weights, ignore_index=IGNORE)
    return loss


def cosine_schedule(opt: torch.optim.Optimizer, total: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Cosine decay of the learning rate to 0 over ``total`` steps."""
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda s: cosine_factor(s, total))


def random_gains(n: int, gain_range: tuple[float, float], gen: torch.Generator) -> torch.Tensor:
    """(n,) log-uniform colour gains: as likely to darken by x0.5 as to brighten by x2."""
    lo, hi = gain_range
    return torch.exp(torch.empty(n).uniform_(math.log(lo), math.log(hi), generator=gen))


def _inputs(
    frames: SemanticFrames,
    idx: torch.Tensor,
    gains: torch.Tensor | None,
    flips: torch.Tensor | None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Normalised rgb (B, 3, S, S), depth-as-3ch (B, 3, S, S) and GT (B, S, S) long."""
    rgb = frames.rgb[idx].float() / 255.0
    if gains is not None:
        rgb = (rgb * gains[:, None, None, None]).clamp(0.0, 1.0)
    depth = frames.depth[idx].float().expand(-1, 3, -1, -1)
    sem = frames.semantic[idx].long()
    if flips is not None and flips.any():
        rgb[flips] = rgb[flips].flip(-1)
        depth = depth.clone()
        depth[flips] = depth[flips].flip(-1)
        sem[flips] = sem[flips].flip(-1)
    return imagenet_normalize(rgb), imagenet_normalize(depth), sem


def segmenter_targets(sem: torch.Tensor) -> torch.Tensor:
    """GT class ids (B, S, S) -> segmenter targets: terrain ids, sky/person -> IGNORE."""
    return torch.where(sem < NUM_TERRAIN_CLASSES, sem, torch.full_like(sem, IGNORE))


def patch_histograms(sem: torch.Tensor, patch: int = 16) -> torch.Tensor:
    """GT ids (B, S, S) -> (B, S/patch, S/patch, 12) share of each GT class per patch."""
    onehot = F.one_hot(sem.clamp(max=NUM_GT - 1), NUM_GT).permute(0, 3, 1, 2).float()
    return F.avg_pool2d(onehot, patch).permute(0, 2, 3, 1)


def segmenter_logits(seg: LiteSegmenter, pixels: torch.Tensor) -> torch.Tensor:
    """Batched lite segmenter logits (B, C, s, s) (``seg.logits`` takes one image)."""
    return seg.net(pixels)


def semantic_miou(seg: LiteSegmenter, frames: SemanticFrames, batch: int = 16) -> dict[str, float]:
    """Segmenter argmax vs GT on terrain pixels: pixel accuracy and mean IoU over the
    terrain classes present (eval mode, at the 224 model frame, as inference resizes)."""
    seg.eval()
    scores = SemanticScores(NUM_TERRAIN_CLASSES)
    with torch.no_grad():
        for i in range(0, len(frames), batch):
            idx = torch.arange(i, min(i + batch, len(frames)))
            rgb, _, sem = _inputs(frames, idx, None, None)
            probs = torch.softmax(segmenter_logits(seg, rgb), dim=1)
            pred = resize_square(probs, sem.shape[-1]).argmax(dim=1)
            scores.add(pred.numpy(), sem.numpy())
    return {"pixel_acc": scores.pixel_acc, "miou": scores.miou}


@dataclass
class PretrainResult:
    """The trained (frozen, eval) lite modules and their curves."""

    encoder: LiteEncoder
    segmenter: LiteSegmenter
    history: list[dict[str, float]]
    seconds: float


def pretrain_lite(
    frames: SemanticFrames,
    enc_cfg: EncoderConfig,
    seg_cfg: SegmenterConfig,
    cfg: PretrainConfig,
    val: SemanticFrames | None = None,
    log: Callable[[str], None] = print,
) -> PretrainResult:
    """Train a fresh lite encoder and lite segmenter jointly on ``frames``."""
    torch.manual_seed(cfg.seed)
    enc = LiteEncoder(enc_cfg)
    seg = LiteSegmenter(seg_cfg)
    probe_rgb = nn.Linear(enc.dim, NUM_GT)
    probe_depth = nn.Linear(enc.dim, NUM_GT)
    params = [
        *enc.parameters(),
        *seg.parameters(),
        *probe_rgb.parameters(),
        *probe_depth.parameters(),
    ]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(len(frames) // cfg.batch_size, 1)
    total = cfg.epochs * steps_per_epoch
    sched = cosine_schedule(opt, total)
    gen = torch.Generator().manual_seed(cfg.seed)
    history: list[dict[str, float]] = []
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        enc.train()
        seg.train()
        order = torch.randperm(len(frames), generator=gen)
        sums = {"seg_ce": 0.0, "probe_rgb": 0.0, "probe_depth": 0.0}
        for s in range(steps_per_epoch):
            idx = order[s * cfg.batch_size : (s + 1) * cfg.batch_size]
            gains = random_gains(len(idx), cfg.gain_range, gen)
            flips = torch.rand(len(idx), generator=gen) < 0.5
            rgb, depth, sem = _inputs(frames, idx, gains, flips)
            logits = F.interpolate(
                segmenter_logits(seg, rgb),
                size=sem.shape[-2:],
                mode="bilinear",
                align_corners=False,
            )
            seg_ce = F.cross_entropy(logits, segmenter_targets(sem), ignore_index=IGNORE)
            # one mixed batch through the shared encoder, as encode() does at inference
            feats = enc(torch.cat([rgb, depth]))  # (2B, h, w, d)
            hist = patch_histograms(sem)
            b = len(idx)
            l_rgb = -(hist * F.log_softmax(probe_rgb(feats[:b]), -1)).sum(-1).mean()
            l_depth = -(hist * F.log_softmax(probe_depth(feats[b:]), -1)).sum(-1).mean()
            loss = seg_ce + l_rgb + l_depth
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            sums["seg_ce"] += seg_ce.item()
            sums["probe_rgb"] += l_rgb.item()
            sums["probe_depth"] += l_depth.item()
        row = {
            "epoch": epoch,
            **{k: v / steps_per_epoch for k, v in sums.items()},
            "seconds": round(time.perf_counter() - t0, 1),
        }
        if val is not None and (epoch == cfg.epochs - 1 or epoch % 4 == 3):
            row.update({f"val_{k}": v for k, v in semantic_miou(seg, val).items()})
        history.append(row)
        log(
            f"pretrain epoch {epoch}: "
            + ", ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "epoch")
        )
    enc.eval().requires_grad_(False)
    seg.eval().requires_grad_(False)
    return PretrainResult(enc, seg, history, time.perf_counter() - t0)


# ----------------------------------------------------------------------------- feature head


@dataclass
class HeadFitConfig:
    """Fitting of the feature-head segmenter on frozen EfficientNet-Lite0 maps.

    ``views``: each training frame enters as its original and ``views - 1`` augmented
    copies (a random log-uniform colour gain in ``gain_range`` and a random horizontal
    flip), each run through the frozen backbone once and kept in memory (~1.3 MB a view
    in float16). ``balance``: class weights of the cross-entropy, median frequency over
    frequency (SegNet's median-frequency balancing) raised to this power (0 = plain
    cross-entropy), capped at ``max_weight``; rare legged-only classes (stairs, rocks,
    mud) would otherwise be swamped by paving and grass.
    """

    epochs: int = 40
    batch_size: int = 16
    lr: float = 3e-3
    weight_decay: float = 1e-4
    gain_range: tuple[float, float] = (0.45, 1.9)
    views: int = 3
    balance: float = 1.0
    max_weight: float = 10.0
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TapBank:
    """Frozen backbone taps of N views, float16 on the CPU, with their GT (N, S, S)."""

    f_vis: torch.Tensor
    s4: torch.Tensor
    s8: torch.Tensor
    depth: torch.Tensor
    semantic: torch.Tensor

    def __len__(self) -> int:
        return len(self.semantic)

    def batch(self, idx: torch.Tensor, dtype: torch.dtype = torch.float32):
        """Views ``idx`` as (EncoderTaps, GT ids (B, S, S) long)."""
        from catviz.perception.encoders import EncoderTaps

        taps = EncoderTaps(
            self.f_vis[idx].to(dtype),
            self.s4[idx].to(dtype),
            self.s8[idx].to(dtype),
            self.depth[idx].to(dtype),
        )
        return taps, self.semantic[idx].long()


@torch.no_grad()
def build_tap_bank(
    frames: SemanticFrames,
    encoder: EfficientNetEncoder,
    views: int,
    gain_range: tuple[float, float],
    seed: int,
    batch: int = 16,
) -> TapBank:
    """Run every view of ``frames`` through the frozen backbone once (see HeadFitConfig)."""
    gen = torch.Generator().manual_seed(seed)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in ("f_vis", "s4", "s8", "depth", "sem")}
    for view in range(views):
        for i in range(0, len(frames), batch):
            idx = torch.arange(i, min(i + batch, len(frames)))
            rgb = frames.rgb[idx].float() / 255.0
            depth = frames.depth[idx].float()
            sem = frames.semantic[idx]
            if view > 0:  # the first view is the frame as recorded
                gains = random_gains(len(idx), gain_range, gen)
                rgb = (rgb * gains[:, None, None, None]).clamp(0.0, 1.0)
                flips = torch.rand(len(idx), generator=gen) < 0.5
                rgb[flips], depth[flips] = rgb[flips].flip(-1), depth[flips].flip(-1)
                sem = sem.clone()
                sem[flips] = sem[flips].flip(-1)
            taps = encoder.taps(rgb, depth)
            for k in ("f_vis", "s4", "s8", "depth"):
                parts[k].append(getattr(taps, k).to(torch.float16).cpu())
            parts["sem"].append(sem)
    return TapBank(*(torch.cat(parts[k]) for k in ("f_vis", "s4", "s8", "depth", "sem")))


def class_weights(sem: torch.Tensor, balance: float, max_weight: float) -> torch.Tensor:
    """(C,) cross-entropy weights from GT ids: (median freq / freq) ** balance, capped;
    classes absent from ``sem`` get weight 0 (they have no pixels anyway)."""
    counts = torch.bincount(sem.flatten().long(), minlength=NUM_GT)[:NUM_TERRAIN_CLASSES]
    freq = counts.float() / counts.sum().clamp(min=1)
    present = counts > 0
    w = torch.zeros(NUM_TERRAIN_CLASSES)
    med = freq[present].median()
    w[present] = (med / freq[present]).pow(balance).clamp(max=max_weight)
    return w


def head_confusion(seg: HeadSegmenter, bank: TapBank, batch: int = 32) -> np.ndarray:
    """(C, C) confusion counts (rows = GT, cols = prediction) on terrain pixels at S."""
    seg.eval()
    conf = np.zeros((NUM_TERRAIN_CLASSES, NUM_TERRAIN_CLASSES), np.int64)
    with torch.no_grad():
        for i in range(0, len(bank), batch):
            taps, sem = bank.batch(torch.arange(i, min(i + batch, len(bank))))
            probs = torch.softmax(seg.logits_taps(taps), dim=1)
            pred = resize_square(probs, sem.shape[-1]).argmax(dim=1)
            valid = sem < NUM_TERRAIN_CLASSES
            pairs = sem[valid] * NUM_TERRAIN_CLASSES + pred[valid]
            conf += (
                torch.bincount(pairs, minlength=NUM_TERRAIN_CLASSES**2)
                .reshape(NUM_TERRAIN_CLASSES, NUM_TERRAIN_CLASSES)
                .numpy()
            )
    return conf


def confusion_summary(conf: np.ndarray) -> dict[str, Any]:
    """Pixel accuracy, mIoU over present classes, and per-class recall (NaN if absent)."""
    from catviz.core.terrain import TERRAIN_NAMES

    tp = np.diag(conf).astype(float)
    gt = conf.sum(1).astype(float)
    pr = conf.sum(0).astype(float)
    union = gt + pr - tp
    ious = [tp[c] / union[c] if gt[c] else math.nan for c in range(len(tp))]
    recall = {TERRAIN_NAMES[c]: (tp[c] / gt[c] if gt[c] else math.nan) for c in range(len(tp))}
    return {
        "pixel_acc": float(tp.sum() / max(gt.sum(), 1)),
        "miou": nanmean(ious),
        "recall": recall,
    }


@dataclass
class HeadFitResult:
    """The fitted (frozen, eval) head, its curves and validation summary."""

    segmenter: HeadSegmenter
    history: list[dict[str, float]]
    seconds: float
    val: dict[str, Any] | None


def fit_head_segmenter(
    frames: SemanticFrames,
    encoder: EfficientNetEncoder,
    seg_cfg: SegmenterConfig,
    cfg: HeadFitConfig,
    val: SemanticFrames | None = None,
    log: Callable[[str], None] = print,
) -> HeadFitResult:
    """Train a fresh :class:`~catviz.perception.segmenter.HeadSegmenter` on frozen taps.

    :func:`head_loss` between the head's logits (bilinearly upsampled from 56 to 224)
    and the targets: class-weighted cross-entropy on the GT terrain class (sky and
    person ignored), and the set-label loss on real frames' depth-derived ground and
    obstacle pixels. AdamW with cosine decay; fixed seed.
    """
    from catviz.perception.segmenter import HeadSegmenter

    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    bank = build_tap_bank(frames, encoder, cfg.views, cfg.gain_range, cfg.seed)
    val_bank = build_tap_bank(val, encoder, 1, cfg.gain_range, cfg.seed) if val else None
    log(
        f"head segmenter: {len(bank)} training views ({len(frames)} frames x {cfg.views}) "
        f"through the frozen backbone in {time.perf_counter() - t0:.0f} s"
    )
    weights = class_weights(segmenter_targets(bank.semantic), cfg.balance, cfg.max_weight)
    seg = HeadSegmenter(seg_cfg)
    opt = torch.optim.AdamW(seg.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(len(bank) // cfg.batch_size, 1)
    total = cfg.epochs * steps_per_epoch
    sched = cosine_schedule(opt, total)
    gen = torch.Generator().manual_seed(cfg.seed)
    history: list[dict[str, float]] = []
    for epoch in range(cfg.epochs):
        seg.train()
        order = torch.randperm(len(bank), generator=gen)
        loss_sum = 0.0
        for s in range(steps_per_epoch):
            taps, sem = bank.batch(order[s * cfg.batch_size : (s + 1) * cfg.batch_size])
            logits = F.interpolate(
                seg.logits_taps(taps), size=sem.shape[-2:], mode="bilinear", align_corners=False
            )
            loss = head_loss(logits, sem, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            loss_sum += loss.item()
        row: dict[str, float] = {
            "epoch": epoch,
            "seg_ce": loss_sum / steps_per_epoch,
            "seconds": round(time.perf_counter() - t0, 1),
        }
        if val_bank is not None and (epoch == cfg.epochs - 1 or epoch % 10 == 9):
            summary = confusion_summary(head_confusion(seg, val_bank))
            row.update({"val_pixel_acc": summary["pixel_acc"], "val_miou": summary["miou"]})
        history.append(row)
        log(
            f"head epoch {epoch}: "
            + ", ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "epoch")
        )
    seg.eval().requires_grad_(False)
    val_summary = confusion_summary(head_confusion(seg, val_bank)) if val_bank else None
    return HeadFitResult(seg, history, time.perf_counter() - t0, val_summary)
