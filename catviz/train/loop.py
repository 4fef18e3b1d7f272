"""The CAT decoder training loop (paper Sec. III-C, IV-A, Table I).

All profiles are trained jointly: every frame of a batch goes through the decoder once
for every profile the model knows (one batched pass, shared BatchNorm statistics). A
profile with recordings in the training set learns from its own frames; a profile with
none (``differential`` and ``atv`` on catworld) enters only through its traversability
vector: it takes the trajectory and dense masks of every frame, and its vector demotes
what it cannot cross (suitability < 0.4), so its positives are "the ground other robots
drove on that its vector allows". Without that its prototype would never move from its
random start.

Determinism: the frame order of epoch e is a permutation seeded by (seed, e) and the
pixel sample of a frame by (seed, e, frame, profile, term) (see
:mod:`catviz.train.losses`), so a fixed seed reproduces a run, and a run resumed from the
state saved after epoch e continues exactly as the uninterrupted one.

Multi-GPU / multi-process: launched by ``torchrun``, each rank takes every W-th frame of
the global batch; BatchNorm statistics are all-reduced (:class:`DistBatchNorm2d`, which
also works on the CPU with gloo, unlike ``torch.nn.SyncBatchNorm``), negatives are
all-gathered and the loss is normalised by the global counts, so a W-process run gives
the same updates as one process with the same global batch (tested with gloo, 2 ranks).

Outputs in ``out/``: ``curves.csv`` (one row per epoch: train and validation losses and
metrics), ``steps.csv`` (one row per step), both rewritten atomically; ``train_state/``
(weights, optimizer and history after the last finished epoch, for ``--resume``); and
the final checkpoint ``config.json`` + ``model.safetensors``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import nn

from catviz.cat.model import CATModel
from catviz.core.atomic import atomic_write_text
from catviz.core.errors import CatvizError
from catviz.scoring.metrics import auroc, mean_inside, nanmean, region_masks
from catviz.train.dataset import (
    FrameRef,
    PairedMasks,
    RecordingData,
    atomic_save_safetensors,
    semantic_to_model,
)
from catviz.train.losses import (
    TERMS,
    Collective,
    FrameMasks,
    LossConfig,
    Samples,
    cat_loss,
    ema_update,
    plan_frame,
    sample_seed,
    suitability,
)
from catviz.train.settings import TrainConfig

STATE_DIR = "train_state"
VAL_EPOCH = 1_000_000  # the sampling "epoch" of validation: the same pixels every epoch


# ----------------------------------------------------------------------------- batch norm


class DistBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are those of the GLOBAL batch.

    Sums and sums of squares are all-reduced with autograd
    (``torch.distributed.nn.functional.all_reduce``), so the backward pass matches too.
    Works with gloo on the CPU, which ``nn.SyncBatchNorm`` refuses. One process, or eval
    mode: the same formulas without communication (the one-process run uses this same
    module, so both runs do identical arithmetic). State dict keys equal BatchNorm2d's.
    ``process_group``: the group to reduce over (None: one process).
    """

    process_group: Any = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training:
            return super().forward(x)
        c = x.shape[1]
        n_local = x.numel() // c
        # Statistics in float32 even under bf16 autocast: E[x²] - E[x]² cancels badly
        # with 8 mantissa bits.
        out_dtype, x = x.dtype, x.float()
        stats = torch.cat(
            [x.sum(dim=(0, 2, 3)), (x * x).sum(dim=(0, 2, 3)), x.new_full((1,), float(n_local))]
        )
        if self.process_group is not None:
            from torch.distributed.nn.functional import all_reduce

            with warnings.catch_warnings():  # deprecated, but the autograd-aware one on gloo
                warnings.simplefilter("ignore", FutureWarning)
                stats = all_reduce(stats, group=self.process_group)
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c : 2 * c] / n - mean * mean).clamp_min(0.0)
        if self.track_running_stats:
            if (
                self.running_mean is None
                or self.running_var is None
                or self.num_batches_tracked is None
            ):  # BatchNorm2d allocates them when it tracks running statistics
                raise CatvizError("DistBatchNorm2d: track_running_stats without running buffers")
            with torch.no_grad():
                m = self.momentum if self.momentum is not None else 0.1
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                unbiased = var.detach() * (n.detach() / (n.detach() - 1).clamp_min(1))
                self.running_var.mul_(1 - m).add_(m * unbiased)
                self.num_batches_tracked.add_(1)
        y = (x - mean[None, :, None, None]) * torch.rsqrt(var + self.eps)[None, :, None, None]
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y.to(out_dtype)


def use_dist_batchnorm(module: nn.Module, group: Any = None) -> nn.Module:
    """Replace every BatchNorm2d in ``module`` by :class:`DistBatchNorm2d` (same state),
    reducing over ``group`` (None: one process)."""
    for name, child in module.named_children():
        if isinstance(child, DistBatchNorm2d):
            child.process_group = group
        elif type(child) is nn.BatchNorm2d:
            new = DistBatchNorm2d(
                child.num_features,
                child.eps,
                child.momentum,
                child.affine,
                child.track_running_stats,
            )
            new.load_state_dict(child.state_dict())
            new.process_group = group
            setattr(module, name, new)
        else:
            use_dist_batchnorm(child, group)
    return module


# ----------------------------------------------------------------------------- data


@dataclass
class TrainData:
    """The recordings and the train/validation frame lists."""

    recordings: list[RecordingData]
    train: list[FrameRef]
    val: list[FrameRef]

    @property
    def robots(self) -> set[str]:
        """Profiles that have recordings among the TRAINING frames."""
        return {self.recordings[f.recording].robot for f in self.train}

    @property
    def catworld_robots(self) -> set[str]:
        """Profiles that have catworld recordings (ground truth) among the TRAINING frames."""
        recs = [self.recordings[f.recording] for f in self.train]
        return {r.robot for r in recs if r.gt_traversable}


def profile_masks(
    rec: RecordingData, pos: int, profile: str, robots: set[str], paired: bool = True
) -> FrameMasks | None:
    """The masks profile ``profile`` learns from in this frame, or None.

    Its own recordings' frames: their masks. Another robot's frame: that robot's
    executed route through the same scene projected into it (``rec.paired``; the ribbon
    is both the trajectory and the dense mask), where it is seen and ``paired``;
    otherwise none. So on a paired scene both robots have labels on the same images and
    the only things that can tell their maps apart there are the profile vector (through
    SPADE) and the prototype. Every profile on a recording with ``shared_labels`` (a
    real run): that frame's masks. A profile without any recordings: every route seen in
    the frame (:func:`route_union_masks`), as the paired profiles see both; its vector
    demotes what it cannot cross (without the paired route it saw half the demoted
    ground there is: the wheeled robot's gravel on a wheeled frame, never the legged
    robot's stairs beside it).
    """
    if profile == rec.robot or rec.shared_labels:
        return FrameMasks(rec.traj[pos], rec.buffered[pos], rec.dense[pos], _background(rec, pos))
    if profile not in robots:
        return route_union_masks(rec, pos, paired)
    other = rec.paired.get(profile) if paired else None
    if other is not None and bool(other.seen[pos]):
        return _paired_frame_masks(other, pos)
    return None


def borrows_every_route(rec: RecordingData, profile: str, robots: set[str]) -> bool:
    """Whether :func:`profile_masks` labels ``profile`` with every route in ``rec``'s
    frames (a profile without recordings), not with a route it drove itself."""
    return profile != rec.robot and not rec.shared_labels and profile not in robots


def demote_rough(suit: torch.Tensor, rec: RecordingData, pos: int, profile: str) -> torch.Tensor:
    """suit (H, W) with the pixels too rough for ``profile`` (step or slope beyond its
    limits, :attr:`RecordingData.too_rough`) set to 0, so :func:`plan_frame` demotes them
    as it demotes classes the vector rules out; unchanged where none were computed."""
    rough = rec.too_rough.get(profile)
    return suit if rough is None else suit.masked_fill(rough[pos], 0.0)


def _background(rec: RecordingData, pos: int) -> torch.Tensor | None:
    return rec.background[pos] if rec.background is not None else None


def _paired_frame_masks(other: PairedMasks, pos: int) -> FrameMasks:
    dense = other.dense[pos] if other.dense is not None else other.traj[pos]
    return FrameMasks(other.traj[pos], other.buffered[pos], dense)


def route_union_masks(rec: RecordingData, pos: int, paired: bool = True) -> FrameMasks:
    """Every route seen in this frame at once: the recording robot's own and (``paired``)
    the paired runs'. The labels of a perturbed vector (see :func:`perturbed_vectors`):
    ground some robot crossed, which that vector's suitability then keeps or demotes."""
    traj, buffered, dense = rec.traj[pos], rec.buffered[pos], rec.dense[pos]
    for other in rec.paired.values() if paired else ():
        if bool(other.seen[pos]):
            m = _paired_frame_masks(other, pos)
            traj, buffered, dense = traj | m.traj, buffered | m.buffered, dense | m.dense
    return FrameMasks(traj, buffered, dense, _background(rec, pos))


def perturbed_vectors(
    vectors: torch.Tensor, probability: float, seed: int, epoch: int, step: int
) -> tuple[torch.Tensor, list[int]]:
    """This step's vectors (R, C): each profile's own, or with ``probability`` a random one.

    A random vector gives every class, independently and with even odds, a "cannot"
    value in [0, 0.3) or a "can" value in [0.6, 1.0): clear of the 0.4 demotion threshold
    and of catworld's 0.5 rule. Seeded by (seed, epoch, step), so every DDP rank draws
    the same. Returns (vectors, indices of the perturbed profiles).
    """
    if probability <= 0:
        return vectors, []
    g = torch.Generator().manual_seed(sample_seed(seed, epoch, step, 0, 5))
    r, c = vectors.shape
    chosen = (torch.rand(r, generator=g) < probability).nonzero().flatten().tolist()
    out = vectors.detach().cpu().clone()
    for i in chosen:
        can = torch.rand(c, generator=g) < 0.5
        low, high = 0.3 * torch.rand(c, generator=g), 0.6 + 0.4 * torch.rand(c, generator=g)
        out[i] = torch.where(can, high, low)
    return out.to(vectors.device), chosen


def build_batch(
    data: TrainData, refs: Sequence[FrameRef], out_size: int, device: torch.device | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """F_vis (B, h, w, 2d) and S (B, C, N, N) at the model's resolution N for ``refs``,
    on ``device`` (the cached features live on the CPU)."""
    f_vis = torch.stack([data.recordings[r.recording].f_vis[r.position] for r in refs])
    sem = torch.stack([data.recordings[r.recording].semantic[r.position] for r in refs])
    if device is not None:
        f_vis, sem = f_vis.to(device), sem.to(device)
    return f_vis, semantic_to_model(sem, out_size)


def model_device(model: nn.Module) -> torch.device:
    """Where the model's parameters are (the caller places the model)."""
    return next(model.parameters()).device


def plan_batch(
    data: TrainData,
    refs: Sequence[FrameRef],
    suit: torch.Tensor,
    profile_names: Sequence[str],
    cfg: LossConfig,
    seed: int,
    epoch: int,
    global_batch: int,
    paired: bool = True,
    perturbed: Sequence[int] = (),
    catworld_labels_real_robots: bool = False,
    geometric_demotion: bool = False,
) -> dict[tuple[int, str], Samples]:
    """Pixel samples of the local frames for every (profile, term); suit (B, R, N, N).

    paired: label the other robot's route in each frame too (see :func:`profile_masks`).
    perturbed: profiles decoded with a random vector this step; they learn from every
    route in the frame (:func:`route_union_masks`), demoted by that vector's ``suit``.
    catworld_labels_real_robots, geometric_demotion: see
    :class:`catviz.train.settings.TrainConfig`.
    """
    robots = data.robots
    # On a catworld frame, a profile that never drove catworld counts as one without
    # recordings (its vector demotes the frame's masks) instead of getting no label.
    sim_robots = data.catworld_robots if catworld_labels_real_robots else robots
    acc: dict[tuple[int, str], list[list[torch.Tensor]]] = {
        (r, t): [[], [], [], []] for r in range(len(profile_names)) for t in TERMS
    }
    demoted = dict.fromkeys(acc, 0)
    for b, ref in enumerate(refs):
        rec = data.recordings[ref.recording]
        for r, name in enumerate(profile_names):
            known = sim_robots if rec.gt_traversable else robots
            masks = (
                route_union_masks(rec, ref.position, paired)
                if r in perturbed
                else profile_masks(rec, ref.position, name, known, paired)
            )
            if masks is None:
                continue
            seeds = (
                sample_seed(seed, epoch, ref.uid, r, 0),
                sample_seed(seed, epoch, ref.uid, r, 1),
            )
            s = suit[b, r]
            if geometric_demotion and r not in perturbed and borrows_every_route(rec, name, known):
                s = demote_rough(s, rec, ref.position, name)
            drawn = plan_frame(masks, s, cfg, global_batch, seeds)
            for term, (pos, neg, n_dem) in drawn.items():
                lists = acc[(r, term)]
                lists[0].append(torch.full_like(pos, b))
                lists[1].append(pos)
                lists[2].append(torch.full_like(neg, b))
                lists[3].append(neg)
                demoted[(r, term)] += n_dem

    def cat(xs: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(xs) if xs else torch.empty(0, dtype=torch.long)

    return {
        k: Samples(cat(v[0]), cat(v[1]), cat(v[2]), cat(v[3]), demoted[k]) for k, v in acc.items()
    }


def epoch_order(n: int, seed: int, epoch: int) -> list[int]:
    """The seeded frame order of one epoch."""
    g = torch.Generator().manual_seed(sample_seed(seed, epoch, 0, 0, 7))
    return torch.randperm(n, generator=g).tolist()


# ----------------------------------------------------------------------------- io


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """All rows (union of keys as columns, in first-seen order), atomically."""
    cols: list[str] = []
    for row in rows:
        cols += [k for k in row if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    for row in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write_text(path, buf.getvalue())


def save_state(
    folder: Path,
    model: CATModel,
    opt: torch.optim.Optimizer,
    epoch: int,
    step: int,
    history: dict[str, list[dict[str, Any]]],
    config: TrainConfig,
) -> None:
    """Everything needed to resume after ``epoch``: weights, AdamW moments, curves."""
    tensors = {f"model.{k}": v.detach().cpu().clone() for k, v in model.state_dict().items()}
    sd = opt.state_dict()
    for pid, st in sd["state"].items():
        for k, v in st.items():
            tensors[f"opt.{pid}.{k}"] = torch.as_tensor(v).detach().cpu().clone().reshape(-1)
    atomic_save_safetensors(tensors, folder / "state.safetensors")
    meta = {
        "epoch": epoch,
        "step": step,
        "param_groups": sd["param_groups"],
        "history": history,
        "config": config.to_dict(),
    }
    atomic_write_text(folder / "state.json", json.dumps(meta))


def load_state(
    folder: Path, model: CATModel, opt: torch.optim.Optimizer
) -> tuple[int, int, dict[str, list[dict[str, Any]]]]:
    """Restore a :func:`save_state` folder; returns (finished epoch, step, history)."""
    meta_path, weights = folder / "state.json", folder / "state.safetensors"
    if not meta_path.is_file() or not weights.is_file():
        raise CatvizError(
            f"{folder}: no training state to resume from (state.json + "
            "state.safetensors); leave out --resume to start afresh"
        )
    # A state cut short (a disk that filled up, a copy that stopped) or from another run
    # is one line: every way it cannot be read or does not fit this model lands here.
    try:
        meta = json.loads(meta_path.read_bytes().decode("utf-8"))
        tensors = load_file(str(weights))
        state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
        model.load_state_dict(state, strict=True)
        opt_state: dict[int, dict[str, torch.Tensor]] = {}
        params = [p for g in opt.param_groups for p in g["params"]]
        for k, v in tensors.items():
            if k.startswith("opt."):
                _, pid, name = k.split(".", 2)
                shape = params[int(pid)].shape if name != "step" else ()
                opt_state.setdefault(int(pid), {})[name] = v.reshape(shape)
        opt.load_state_dict({"state": opt_state, "param_groups": meta["param_groups"]})
        epoch, step, history = int(meta["epoch"]), int(meta["step"]), meta["history"]
        if not isinstance(history, dict) or epoch < 0 or step < 0:
            raise ValueError("epoch, step or history out of shape")
    except (
        OSError,
        ValueError,  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        KeyError,
        IndexError,
        TypeError,
        RuntimeError,  # load_state_dict: missing, unexpected or mis-shaped tensors
        SafetensorError,
    ) as exc:
        raise CatvizError(
            f"{folder}: the training state cannot be resumed ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:120] if str(exc) else 'damaged'}); leave out --resume "
            "to start afresh, or give the folder of an intact run"
        ) from None
    bad = [k for k, t in tensors.items() if t.is_floating_point() and not t.isfinite().all()]
    if bad:
        raise CatvizError(
            f"{weights}: {len(bad)} tensor(s) hold NaN or infinite values ({', '.join(bad[:3])});"
            " that run had diverged: start afresh with a lower --lr"
        )
    return epoch, step, history


# ----------------------------------------------------------------------------- validation


@torch.no_grad()
def validate(
    model: CATModel,
    data: TrainData,
    refs: Sequence[FrameRef],
    cfg: TrainConfig,
    batch_size: int = 4,
) -> dict[str, float]:
    """Validation loss and per-profile metrics on ``refs`` (eval mode, one process).

    - ``val_loss``: the training objective with a fixed pixel sample;
    - ``<p>/mean_trav``, ``<p>/path_auroc``: (T+1)/2 inside the safety-buffered
      trajectory, and path-vs-rest AUROC, for each profile on its own frames;
    - ``<p>/gt_auroc``: AUROC of T_r against the ground-truth traversable mask of
      profile p (catworld), over all frames;
    - ``dT/legged_only``, ``dT/shared``: the capability gap (:func:`capability_gaps`).
    Per-frame values, averaged over frames.
    """
    if not refs:
        return {}
    model.eval()
    device = model_device(model)
    names = model.config.profile_names
    idx = torch.arange(len(names), device=device)
    out_size = model.config.out_size
    losses, weights = [], []
    per: dict[str, list[float]] = {}
    for i in range(0, len(refs), batch_size):
        chunk = refs[i : i + batch_size]
        f_vis, sem = build_batch(data, chunk, out_size, device)
        out = model(f_vis, sem.permute(0, 2, 3, 1), idx)
        suit = suitability(sem, model.traversability).cpu()  # sampling runs on the CPU
        samples = plan_batch(
            data,
            chunk,
            suit,
            names,
            cfg.loss,
            cfg.seed,
            VAL_EPOCH,
            len(chunk),
            cfg.paired_labels,
            catworld_labels_real_robots=cfg.catworld_labels_real_robots,
            geometric_demotion=cfg.geometric_demotion,
        )
        res = cat_loss(out.features, profile_prototypes(model), samples, cfg.loss, names)
        n_pos = sum(c for k, c in res.counts.items())
        if n_pos:  # a batch without positives has no loss to report
            losses.append(res.parts["total"])
            weights.append(n_pos)
        scores = ((out.scores + 1) / 2).float().cpu().numpy()  # (B, R, N, N)
        for b, ref in enumerate(chunk):
            rec = data.recordings[ref.recording]
            for r, name in enumerate(names):
                if name == rec.robot:
                    m = rec.buffered[ref.position].numpy()
                    per.setdefault(f"{name}/mean_trav", []).append(mean_inside(scores[b, r], m))
                    per.setdefault(f"{name}/path_auroc", []).append(auroc(scores[b, r], m))
                gt = rec.gt_traversable.get(name)
                if gt is not None:
                    per.setdefault(f"{name}/gt_auroc", []).append(
                        auroc(scores[b, r], gt[ref.position].numpy())
                    )
            for region, dt in capability_gaps(rec, ref.position, names, scores[b]).items():
                per.setdefault(f"dT/{region}", []).append(dt)
    metrics = {"val_loss": float(np.average(losses, weights=weights)) if losses else math.nan}
    metrics.update({k: nanmean(v) for k, v in sorted(per.items())})
    return metrics


def capability_gaps(
    rec: RecordingData, pos: int, names: Sequence[str], scores: np.ndarray
) -> dict[str, float]:
    """Mean (T_legged - T_wheeled) on the (T+1)/2 scale over this frame's ground-truth
    legged-only and shared regions (catworld; NaN where a region is empty); {} without
    both profiles' ground truth. scores (R, N, N). The training-time view of the
    capability table of :mod:`catviz.eval.capability`."""
    gt_l, gt_w = rec.gt_traversable.get("legged"), rec.gt_traversable.get("wheeled")
    if gt_l is None or gt_w is None or "legged" not in names or "wheeled" not in names:
        return {}
    diff = scores[names.index("legged")] - scores[names.index("wheeled")]
    regions = region_masks(gt_l[pos].numpy(), gt_w[pos].numpy())
    return {k: mean_inside(diff, regions[k]) for k in ("legged_only", "shared")}


# ----------------------------------------------------------------------------- training


@dataclass
class TrainResult:
    """What a run did: the trained model, the curves and the timing."""

    model: CATModel
    history: dict[str, list[dict[str, Any]]]
    steps: int
    seconds: float


LR_SCHEDULES = ("cosine", "constant")


def cosine_factor(step: int, total: int) -> float:
    """Cosine decay from 1 at step 0 to 0 at ``total`` (and after): the learning-rate
    factor of the decoder's and the segmenters' trainings."""
    return 0.5 * (1 + math.cos(math.pi * min(step, total) / max(total, 1)))


def learning_rate(cfg: TrainConfig, step: int, total: int) -> float:
    """The learning rate of step ``step`` (0-based) of ``total``."""
    return cfg.lr if cfg.lr_schedule == "constant" else cfg.lr * cosine_factor(step, total)


def _rank() -> int:
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def train(
    model: CATModel,
    data: TrainData,
    cfg: TrainConfig,
    out: Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Train ``model`` (decoder + fusion; prototypes by EMA) on ``data``.

    ``out``: where curves and the resumable state go (None: nowhere, tests). In a
    ``torchrun`` launch (process group initialised by the caller) each rank trains on its
    shard; only rank 0 writes files and validates.
    """
    device = model_device(model)
    col = Collective.current(device)
    rank = _rank()
    if cfg.batch_size % col.world_size:
        raise CatvizError(
            f"--batch-size {cfg.batch_size} must be a multiple of the {col.world_size} processes"
        )
    if cfg.lr_schedule not in LR_SCHEDULES:
        raise CatvizError(
            f"lr schedule {cfg.lr_schedule!r}: choose one of {', '.join(LR_SCHEDULES)}"
        )
    if len(data.train) < cfg.batch_size:
        raise CatvizError(
            f"{len(data.train)} training frames, fewer than one batch of "
            f"{cfg.batch_size}; lower --batch-size or add recordings"
        )
    torch.manual_seed(cfg.seed)
    # BN statistics on a group of their own too (see Collective.group)
    bn_group = dist.new_group() if col.world_size > 1 else None
    use_dist_batchnorm(model, bn_group)
    model.train()
    names = model.config.profile_names
    idx = torch.arange(len(names), device=device)
    out_size = model.config.out_size
    opt = torch.optim.AdamW(
        model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, eps=cfg.adam_eps
    )
    history: dict[str, list[dict[str, Any]]] = {"epochs": [], "steps": []}
    start_epoch, step = 0, 0
    state_dir = out / STATE_DIR if out is not None else None
    if resume:
        if state_dir is None:
            raise CatvizError("resume needs an output folder")
        start_epoch, step, history = load_state(state_dir, model, opt)
        start_epoch += 1
        if rank == 0:
            log(f"resumed after epoch {start_epoch} (step {step})")
    net: nn.Module = model
    if col.world_size > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        # Buffers (prototypes, BN statistics) get identical updates on every rank.
        with warnings.catch_warnings():  # its replacement would sync buffers at init
            warnings.simplefilter("ignore", FutureWarning)
            net = DDP(
                model,
                broadcast_buffers=False,
                device_ids=[device.index] if device.type == "cuda" else None,
            )
    steps_per_epoch = len(data.train) // cfg.batch_size  # drop_last: equal shards
    t0 = time.perf_counter()
    bar = _progress(progress and rank == 0)
    task = (
        bar.add_task("train", total=(cfg.epochs - start_epoch) * steps_per_epoch, loss=math.nan)
        if bar
        else None
    )
    try:
        for epoch in range(start_epoch, cfg.epochs):
            model.train()
            order = epoch_order(len(data.train), cfg.seed, epoch)
            sums: dict[str, float] = {}
            n_steps = 0
            for s in range(steps_per_epoch):
                if cfg.max_steps is not None and step >= cfg.max_steps:
                    break
                batch = [
                    data.train[i] for i in order[s * cfg.batch_size : (s + 1) * cfg.batch_size]
                ]
                local = batch[rank :: col.world_size]
                for group in opt.param_groups:
                    group["lr"] = learning_rate(cfg, step, cfg.epochs * steps_per_epoch)
                f_vis, sem = build_batch(data, local, out_size, device)
                res = train_step(
                    net, model, opt, data, local, f_vis, sem, idx, cfg, epoch, col, step
                )
                step += 1
                n_steps += 1
                for k, v in res.parts.items():
                    sums[k] = sums.get(k, 0.0) + v
                history["steps"].append({"step": step, "epoch": epoch, **res.parts})
                if bar is not None and task is not None:
                    bar.update(task, advance=1, loss=res.parts["total"])
            row: dict[str, Any] = {
                "epoch": epoch,
                "step": step,
                "seconds": round(time.perf_counter() - t0, 1),
            }
            row.update({f"train_{k}": v / max(n_steps, 1) for k, v in sums.items() if "/" not in k})
            last = epoch == cfg.epochs - 1 or (cfg.max_steps is not None and step >= cfg.max_steps)
            if rank == 0 and ((epoch + 1) % cfg.val_every == 0 or last):
                row.update(validate(model, data, data.val, cfg))
                model.train()
            history["epochs"].append(row)
            if rank == 0:
                log(
                    f"epoch {epoch}: "
                    + ", ".join(
                        f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                        for k, v in row.items()
                        if k != "epoch"
                    )
                )
                if out is not None and state_dir is not None:
                    write_csv(out / "curves.csv", history["epochs"])
                    write_csv(out / "steps.csv", history["steps"])
                    save_state(state_dir, model, opt, epoch, step, history, cfg)
            if col.world_size > 1:
                dist.barrier()
            if last:
                break
    finally:
        if bar is not None:
            bar.stop()
    model.eval()
    return TrainResult(model=model, history=history, steps=step, seconds=time.perf_counter() - t0)


def bf16_is_fast(device: torch.device) -> bool:
    """Whether bfloat16 autocast speeds training up on ``device``: a GPU with bf16, or a
    CPU with bf16 units (AMX tiles or AVX512-BF16). Other CPUs emulate bf16: on a 2-core
    AVX2 EPYC a concatenation-variant step took 8.6 s under bf16 against 0.96 s in float32."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    # torch names its CPU feature checks privately; a torch without one counts as "no".
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in checks)


def train_step(
    net: nn.Module,
    model: CATModel,
    opt: torch.optim.Optimizer,
    data: TrainData,
    refs: Sequence[FrameRef],
    f_vis: torch.Tensor,
    sem: torch.Tensor,
    idx: torch.Tensor,
    cfg: TrainConfig,
    epoch: int,
    col: Collective,
    step: int = 0,
):
    """One optimisation step on the local frames; returns the :class:`LossOutput`.

    Some profiles may be decoded with a perturbed vector (``cfg.perturb_vectors``).
    Loss with the current prototypes, AdamW step, then the prototype EMA with this
    step's positive features.
    """
    names = model.config.profile_names
    # A decoder blind to the vector ("uniform") would only see its labels scrambled.
    probability = cfg.perturb_vectors if model.reads_vectors else 0.0
    vectors, perturbed = perturbed_vectors(model.traversability, probability, cfg.seed, epoch, step)
    with torch.autocast(f_vis.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
        out = net(f_vis, sem.permute(0, 2, 3, 1), idx, vectors, sparse=True)
    suit = suitability(sem, vectors).cpu()  # sampling runs on the CPU
    samples = plan_batch(
        data,
        refs,
        suit,
        names,
        cfg.loss,
        cfg.seed,
        epoch,
        cfg.batch_size,
        cfg.paired_labels,
        perturbed,
        cfg.catworld_labels_real_robots,
        cfg.geometric_demotion,
    )
    res = cat_loss(out.features, profile_prototypes(model), samples, cfg.loss, names, col)
    opt.zero_grad(set_to_none=True)
    res.loss.backward()
    opt.step()
    ema_update(model, res.positives, col)
    check_finite(model, res.loss, cfg, epoch, step)
    return res


def check_finite(
    model: nn.Module, loss: torch.Tensor, cfg: TrainConfig, epoch: int, step: int
) -> None:
    """One line, and no checkpoint written from here on, once the loss or a weight is NaN
    or infinite: a diverged run (a learning rate too large) would otherwise go on and save
    NaN weights that every map computed from them inherits. The weights are the same on
    every rank (gradients are summed), so every rank stops at the same step."""
    tensors = [*model.named_parameters(), *model.named_buffers()]  # prototypes are buffers
    bad = [n for n, t in tensors if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad or not bool(torch.isfinite(loss.detach()).all()):
        what = f"weights {', '.join(bad[:3])}" if bad else f"the loss ({float(loss):g})"
        raise CatvizError(
            f"training diverged at epoch {epoch}, step {step}: {what} became NaN or "
            f"infinite; nothing of it was saved. Lower --lr (it is {cfg.lr:g})"
        )


def _progress(enabled: bool):
    """A rich progress bar (or None): steps, loss, elapsed and remaining time."""
    if not enabled:
        return None
    from catviz.core.console import progress_bar

    bar = progress_bar(fields="loss {task.fields[loss]:.4f}", remaining=True)
    bar.start()
    return bar


def profile_prototypes(model: CATModel) -> torch.Tensor:
    """(R, K, D) the prototypes each profile is scored against ("shared": the same slot
    for all; K = 1 unless "multiple")."""
    r = len(model.config.profile_names)
    slots = (
        torch.zeros(r, dtype=torch.long) if model.config.prototype == "shared" else torch.arange(r)
    )
    return model.prototypes[slots.to(model.prototypes.device)]
