"""Training objective of CAT (paper Sec. III-C, Table I).

Per profile r and batch:

    L_r = (1 - ω) L_traj + ω L_mask                      ω = 0.05
    L   = mean over the profiles that have positives in the batch

``L_traj`` and ``L_mask`` are pixel-level InfoNCE losses against the robot's prototype
z_r (a unit vector, not trained by gradient): for each positive pixel feature u_i and the
set N of negative pixel features,

    ℓ_i = -log( exp(z·u_i / τ) / (exp(z·u_i / τ) + Σ_{n∈N} exp(z·u_n / τ)) )     τ = 0.07

``L_traj`` samples its positives from the trajectory mask (the projected footprint),
``L_mask`` from the dense label mask. Positives whose modulated suitability
Σ_c S_c v_{r,c} is below 0.4 are *demoted*: they join the negatives. Negatives are the
pixels outside every positive region (trajectory, its safety buffer, dense mask) plus the
demoted pixels.

Sampling is stratified by frame: each frame of a global batch of B frames gets
``ceil(count / B)`` samples of each kind (with replacement, so a frame with few eligible
pixels still contributes), drawn by a generator seeded from (seed, epoch, frame id,
profile, term). The sample therefore does not depend on how the batch is split over
processes, which is what makes a DDP run equal to a one-process run (see
:class:`Collective`).

Shapes: B frames, R profiles, C classes, D feature channels, H x W the model's square
output (224 x 224). Pixel indices are flat (row * W + col).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import torch
import torch.distributed as dist
import torch.nn.functional as F

from catviz.train.settings import TERMS, LossConfig

if TYPE_CHECKING:
    from catviz.cat.model import CATModel

# ----------------------------------------------------------------------------- core math


def info_nce(pos_sim: torch.Tensor, neg_sim: torch.Tensor, tau: float) -> torch.Tensor:
    """Per-positive InfoNCE against one prototype.

    pos_sim: (P,) cosine similarities z·u_i of the positives; neg_sim: (N,) of the
    negatives, shared by all positives. Returns (P,) losses
    ``logsumexp([s_i, s_n...] / τ) - s_i / τ`` (>= 0). With no negatives the loss is 0.
    """
    logits = torch.cat([pos_sim[:, None], neg_sim[None, :].expand(len(pos_sim), -1)], dim=1)
    return torch.logsumexp(logits / tau, dim=1) - pos_sim / tau


def suitability(semantic: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
    """Modulated suitability Σ_c S_c v_{r,c}: S (B, C, H, W), v (R, C) -> (B, R, H, W) in [0, 1]."""
    return torch.einsum("bchw,rc->brhw", semantic, vectors.to(semantic.dtype))


def demote(
    positive: torch.Tensor, suit: torch.Tensor, threshold: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Split a positive mask by the robot's suitability.

    positive (..., H, W) bool, suit (..., H, W) float. Returns (kept, demoted): kept =
    positive & suit >= threshold; demoted = positive & suit < threshold (these become
    negatives: the segmentation says ground, the robot's vector says it cannot go there).
    """
    low = suit < threshold
    return positive & ~low, positive & low


# ----------------------------------------------------------------------------- sampling


@dataclass
class FrameMasks:
    """The label masks of one frame for one profile, at the model resolution (H, W) bool.

    traj: the trajectory (footprint ribbon) pixels; buffered: the ribbon widened by the
    safety buffer (never used as negatives); dense: the dense positive label mask.
    background: where negatives may come from (the labeler's sure background on a real
    run: above the horizon, or standing up from the path); None: every pixel outside the
    positives, as in the paper.
    """

    traj: torch.Tensor
    buffered: torch.Tensor
    dense: torch.Tensor
    background: torch.Tensor | None = None


@dataclass
class Samples:
    """Sampled pixels of one (profile, term) over the local frames.

    pos_b / neg_b: (P,) / (N,) indices of the frame within the local batch;
    pos_pix / neg_pix: flat pixel indices. demoted: how many positive-mask pixels were
    demoted in these frames (a diagnostic).
    """

    pos_b: torch.Tensor
    pos_pix: torch.Tensor
    neg_b: torch.Tensor
    neg_pix: torch.Tensor
    demoted: int = 0


def sample_seed(seed: int, epoch: int, frame_uid: int, profile: int, term: int) -> int:
    """A stable 63-bit seed for one (run seed, epoch, frame, profile, term)."""
    h = 1469598103934665603
    for v in (seed, epoch, frame_uid, profile, term):
        h = ((h ^ (int(v) & 0xFFFFFFFF)) * 1099511628211) % (1 << 63)
    return h


def _draw(mask: torch.Tensor, k: int, gen: torch.Generator) -> torch.Tensor:
    """k flat indices drawn uniformly with replacement from the True pixels of ``mask``."""
    eligible = mask.flatten().nonzero().flatten()
    if len(eligible) == 0 or k == 0:
        return torch.empty(0, dtype=torch.long)
    return eligible[torch.randint(len(eligible), (k,), generator=gen)]


def plan_frame(
    masks: FrameMasks,
    suit: torch.Tensor,
    cfg: LossConfig,
    global_batch: int,
    gen_seeds: tuple[int, int],
) -> dict[str, tuple[torch.Tensor, torch.Tensor, int]]:
    """Sample one frame for one profile: term -> (positive pix, negative pix, #demoted).

    suit: (H, W) suitability of this profile. Negatives = ~(traj | buffered | dense)
    (within ``masks.background`` when given) plus the demoted pixels of the term's
    positive mask; ``cfg.demoted_negatives`` of them are drawn from the demoted pixels
    alone when there are any.
    """
    out: dict[str, tuple[torch.Tensor, torch.Tensor, int]] = {}
    outside = ~(masks.traj | masks.buffered | masks.dense)
    if masks.background is not None:
        outside &= masks.background
    for t, (term, seed) in enumerate(zip(TERMS, gen_seeds, strict=True)):
        del t
        positive = masks.traj if term == "traj" else masks.dense
        kept, demoted = demote(positive, suit, cfg.demote_below)
        n_pos, n_neg = cfg.counts(term)
        gen = torch.Generator().manual_seed(seed)
        pos = _draw(kept, math.ceil(n_pos / global_batch), gen)
        k_neg = math.ceil(n_neg / global_batch)
        k_hard = round(cfg.demoted_negatives * k_neg) if demoted.any() else 0
        neg = torch.cat(
            [_draw(demoted, k_hard, gen), _draw(outside | demoted, k_neg - k_hard, gen)]
        )
        out[term] = (pos, neg, int(demoted.sum()))
    return out


def gather_features(
    features: Any, r: torch.Tensor, b: torch.Tensor, pix: torch.Tensor
) -> torch.Tensor:
    """(n, D) unit features of (frame b, profile r, flat pixel) triples, in ONE indexing
    call (its backward fills one gradient tensor, not one per profile and term).

    features: u (B, R, D, H, W), or the model's :class:`catviz.cat.model.HeadFeatures`
    (training's sparse decode), which interpolates just these pixels.
    """
    if not isinstance(features, torch.Tensor):
        return features.at(b, r, pix)
    w = features.shape[-1]
    dev = features.device
    b, r, pix = b.to(dev), r.to(dev), pix.to(dev)
    return features[b, r, :, pix // w, pix % w]


# ----------------------------------------------------------------------------- collectives


@dataclass
class Collective:
    """The few collectives the loss needs; a no-op in one process.

    In DDP every rank holds a shard of the global batch. Negative similarities are
    all-gathered *with* autograd (every positive sees the global negative set), counts of
    positives are all-reduced (the mean is over the global batch), and the local loss is
    scaled by the world size because DDP averages gradients over ranks. Together these
    make the DDP gradient equal to the one-process gradient of the same global batch.

    ``group``: a process group of its own. DDP all-reduces gradient buckets on the default
    group asynchronously *during* backward, while the backward of these collectives runs
    too; on one shared group the two streams of collectives could pair up differently on
    different ranks.
    """

    world_size: int = 1
    group: Any = None
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @classmethod
    def current(cls, device: torch.device | None = None) -> Collective:
        """A collective over all ranks of the initialised process group (every rank must
        call this, in the same order), or the one-process one. ``device``: where the
        communicated tensors must live (a CUDA device for NCCL, the CPU for gloo)."""
        device = device or torch.device("cpu")
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            return cls(world_size=dist.get_world_size(), group=dist.new_group(), device=device)
        return cls(device=device)

    def gather_cat(self, t: torch.Tensor) -> torch.Tensor:
        """Concatenate ``t`` (N_k, ...) from all ranks in rank order, differentiably.

        Ranks may hold different N_k: tensors are padded to the largest and trimmed.
        """
        if self.world_size == 1:
            return t
        from torch.distributed.nn.functional import all_gather

        n = torch.tensor([t.shape[0]], dtype=torch.long, device=self.device)
        sizes = [torch.zeros_like(n) for _ in range(self.world_size)]
        dist.all_gather(sizes, n, group=self.group)
        most = int(max(s.item() for s in sizes))
        pad = torch.cat([t, t.new_zeros(most - t.shape[0], *t.shape[1:])]) if most > len(t) else t
        pad = pad.to(self.device)
        with warnings.catch_warnings():  # deprecated, but the autograd-aware one on gloo
            warnings.simplefilter("ignore", FutureWarning)
            parts = all_gather(pad, group=self.group)
        return torch.cat([p[: int(s.item())] for p, s in zip(parts, sizes, strict=True)])

    def sum(self, t: torch.Tensor) -> torch.Tensor:
        """All-reduce sum without gradient (counts, diagnostics)."""
        if self.world_size == 1:
            return t
        out = t.to(self.device, copy=True)
        dist.all_reduce(out, group=self.group)
        return out.to(t.device)


# ----------------------------------------------------------------------------- the loss


@dataclass
class LossOutput:
    """loss: the local loss to backpropagate (scaled for DDP, see :class:`Collective`).

    parts: global values for logging, e.g. "traj", "mask", "total" and "traj/<profile>".
    positives: per profile index, the (P, D) detached positive features of this shard
    (both terms), for the prototype EMA.
    counts: per "<term>/<profile>", the global number of positives.
    """

    loss: torch.Tensor
    parts: dict[str, float] = field(default_factory=dict)
    positives: dict[int, torch.Tensor] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def cat_loss(
    features: Any,
    prototypes: torch.Tensor,
    samples: dict[tuple[int, str], Samples],
    cfg: LossConfig,
    profile_names: tuple[str, ...],
    collective: Collective | None = None,
) -> LossOutput:
    """The combined loss over the profiles of one batch.

    features: u (B_local, R, D, H, W), unit norm over D, or the sparse decode's
    :class:`catviz.cat.model.HeadFeatures` (read at the sampled pixels only).
    prototypes: z (R, D) or (R, K, D) unit norm, in the same profile order as
    ``features`` (detached: prototypes move by EMA only); with K prototypes a pixel's
    similarity is the max over them, as the model scores it.
    samples: (profile index, term) -> :class:`Samples` over the local frames.
    """
    col = collective or Collective()
    # Global positive counts first: they decide which terms/profiles are active.
    keys = sorted(samples)
    local_counts = torch.tensor([len(samples[k].pos_b) for k in keys], dtype=torch.float64)
    global_counts = col.sum(local_counts)
    counts = {k: int(c) for k, c in zip(keys, global_counts.tolist(), strict=True)}
    active_profiles = sorted({r for (r, _), c in counts.items() if c > 0})
    gathered = _gather_all(features, samples, keys)
    z = prototypes.detach().to(gathered.dtype)
    if z.ndim == 2:
        z = z[:, None]  # (R, 1, D)
    terms: dict[tuple[int, str], tuple[torch.Tensor, torch.Tensor, int]] = {}
    total = gathered.new_zeros(())
    out = LossOutput(loss=total)
    positives: dict[int, list[torch.Tensor]] = {}  # per profile, concatenated at the end
    part_sums = {t: torch.zeros((), dtype=torch.float64) for t in TERMS}
    start = 0
    for r, term in keys:
        s = samples[(r, term)]
        n_pos, n_neg = len(s.pos_pix), len(s.neg_pix)
        pos = gathered[start : start + n_pos]  # (P_local, D)
        neg = gathered[start + n_pos : start + n_pos + n_neg]  # (N_local, D)
        start += n_pos + n_neg
        n_global = counts[(r, term)]
        out.counts[f"{term}/{profile_names[r]}"] = n_global
        if n_global == 0:
            continue
        pos_sim = (pos @ z[r].T).amax(dim=1)
        neg_sim = col.gather_cat((neg @ z[r].T).amax(dim=1))  # global negatives, with grad
        losses = info_nce(pos_sim, neg_sim, cfg.tau)
        local_sum = losses.sum()
        # mean over the global positives; x world_size undoes DDP's gradient averaging
        term_loss = local_sum * (col.world_size / n_global)
        weight = cfg.weight(term) / len(active_profiles)
        total = total + weight * term_loss
        if len(pos):
            positives.setdefault(r, []).append(pos.detach())
        terms[(r, term)] = (local_sum.detach(), torch.tensor(n_global), s.demoted)
    # Logging values, global: sum of the per-positive losses over ranks / global count.
    for (r, term), (local_sum, n_total, _) in terms.items():
        value = float(col.sum(local_sum.double().reshape(1))[0] / n_total)
        out.parts[f"{term}/{profile_names[r]}"] = value
        part_sums[term] = part_sums[term] + value / len(active_profiles)
    for t in TERMS:
        out.parts[t] = float(part_sums[t])
    out.parts["total"] = sum(cfg.weight(t) * out.parts[t] for t in TERMS)
    out.positives = {r: torch.cat(v) for r, v in positives.items()}
    out.loss = total
    return out


def _gather_all(
    features: Any, samples: dict[tuple[int, str], Samples], keys: list[tuple[int, str]]
) -> torch.Tensor:
    """The positives then negatives of every key in ``keys`` order, stacked (n, D)."""
    bs, rs, pixs = [], [], []
    for r, term in keys:
        s = samples[(r, term)]
        for b, pix in ((s.pos_b, s.pos_pix), (s.neg_b, s.neg_pix)):
            bs.append(b)
            pixs.append(pix)
            rs.append(torch.full_like(b, r))
    if not bs:
        bs = rs = pixs = [torch.empty(0, dtype=torch.long)]
    return gather_features(features, torch.cat(rs), torch.cat(bs), torch.cat(pixs))


# ----------------------------------------------------------------------------- prototypes


@torch.no_grad()
def ema_update(
    model: CATModel, positives: dict[int, torch.Tensor], collective: Collective | None = None
) -> None:
    """Move each profile's prototype towards its positives (EMA, Table I: m = 0.99).

    ``model`` is a :class:`catviz.cat.model.CATModel`; its ``update_prototype`` applies
    z <- normalise(m z + (1 - m) normalise(mean(u))). Under DDP the positives of all
    ranks are gathered first so every rank applies the same update.
    """
    col = collective or Collective()
    names = model.config.profile_names
    for r in range(len(names)):
        local = positives.get(r)
        if local is None:
            local = torch.empty(0, model.config.feat_dim, device=model.prototypes.device)
        pos = col.gather_cat(local.float())
        if len(pos):
            model.update_prototype(r, F.normalize(pos, dim=-1))
