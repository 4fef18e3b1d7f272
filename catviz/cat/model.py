"""The trainable CAT network (paper eqs. 3-6) and its ablation variants.

    F_fused = Linear(F_vis)                       (h, w, 2d) -> (h, w, d')
    Ŝ_r     = S ⊙ v_r                             per-channel scaling, broadcast over pixels
    u       = L2norm(decoder(F_fused, Ŝ_r))       4 SPADE residual blocks, 14 -> 224, D ch
    T_r     = z_rᵀ u ∈ [-1, 1]                    z_r a unit-norm EMA prototype

The encoder and segmenter outputs are computed once per frame; the Linear projection is
profile-independent, so it also runs once per frame. Only the decoder runs per profile,
and all requested profiles go through it as ONE batch.

Shapes: B frames, R requested profiles, C classes, D feature channels. Public inputs are
channels-last like the perception outputs; the decoder works in NCHW internally.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from catviz.cat.spade import SPADEResnetBlock, resize_condition
from catviz.core.errors import CatvizError
from catviz.core.terrain import NUM_TERRAIN_CLASSES
from catviz.profiles import RobotProfile

CONDITIONINGS = ("spade", "uniform", "concat", "global")
PROTOTYPES = ("per-robot", "shared", "multiple")


@dataclass
class CATConfig:
    """Everything that fixes the CAT network's shapes and behaviour (Table I defaults).

    enc_dim: d, per-modality encoder width (F_vis has 2d channels).
    fused_dim: d', width after the Linear projection.
    feat_dim: D, decoder output channels.
    num_classes: C, terrain prompts.
    grid: side of the encoder grid (14); the output side is ``grid * 16`` (224).
    decoder_channels: output channels of the four residual blocks (input is d').
    spade_hidden: hidden width of each SPADE's shared conv (NVlabs: 128).
    conditioning: "spade" (paper), "uniform" (v_r = 1), "concat" (Ŝ_r concatenated
        to every block's input, plain BatchNorm), "global" (pooled Ŝ_r -> per-channel
        gamma, beta).
    prototype: "per-robot" (paper), "shared" (one z for all), "multiple" (k per robot,
        score = max similarity).
    num_prototypes: k for "multiple".
    ema_momentum: z <- normalise(m z + (1 - m) mean(positives)), Table I: 0.99.
    profile_names / profile_vectors: the profiles this model knows, each with its
        traversability vector v_r (C values in [0, 1], in prompt order).
    """

    enc_dim: int = 768
    fused_dim: int = 384
    feat_dim: int = 64
    num_classes: int = NUM_TERRAIN_CLASSES
    grid: int = 14
    decoder_channels: tuple[int, int, int, int] = (256, 160, 96, 64)
    spade_hidden: int = 128
    conditioning: Literal["spade", "uniform", "concat", "global"] = "spade"
    prototype: Literal["per-robot", "shared", "multiple"] = "per-robot"
    num_prototypes: int = 3
    ema_momentum: float = 0.99
    profile_names: tuple[str, ...] = field(default=())
    profile_vectors: tuple[tuple[float, ...], ...] = field(default=())

    def __post_init__(self) -> None:
        # JSON round trips give lists; keep tuples so configs compare equal.
        self.decoder_channels = tuple(int(c) for c in self.decoder_channels)  # type: ignore[assignment]
        self.profile_names = tuple(str(n) for n in self.profile_names)
        self.profile_vectors = tuple(tuple(float(v) for v in vec) for vec in self.profile_vectors)
        if self.conditioning not in CONDITIONINGS:
            raise CatvizError(f"conditioning {self.conditioning!r} not in {CONDITIONINGS}")
        if self.prototype not in PROTOTYPES:
            raise CatvizError(f"prototype {self.prototype!r} not in {PROTOTYPES}")
        if len(self.decoder_channels) != 4:
            raise CatvizError("decoder_channels must list four blocks (14 -> 224 is 4 x 2)")
        if len(self.profile_names) != len(self.profile_vectors):
            raise CatvizError("profile_names and profile_vectors differ in length")
        if len(set(self.profile_names)) != len(self.profile_names):
            raise CatvizError(f"duplicate profile names in {self.profile_names}")
        for name, vec in zip(self.profile_names, self.profile_vectors, strict=True):
            if len(vec) != self.num_classes:
                raise CatvizError(
                    f"profile {name!r}: {len(vec)} values for {self.num_classes} terrain classes"
                )

    @property
    def out_size(self) -> int:
        """Side of the output maps in pixels (grid x 2^4)."""
        return self.grid * 16

    def to_dict(self) -> dict:
        """JSON-ready dict (tuples become lists)."""
        return asdict(self)

    def with_profiles(
        self, profiles: Mapping[str, RobotProfile] | Sequence[RobotProfile]
    ) -> CATConfig:
        """A copy that knows these profiles (vectors from ``RobotProfile.traversability``)."""
        items = list(profiles.values()) if isinstance(profiles, Mapping) else list(profiles)
        d = asdict(self)
        d["profile_names"] = tuple(p.name for p in items)
        d["profile_vectors"] = tuple(tuple(float(v) for v in p.traversability) for p in items)
        return CATConfig(**d)


@dataclass
class CATOutput:
    """Decoder outputs for B frames x R profiles (NCHW inside each profile).

    modulated: Ŝ_r (B, R, C, H_s, W_s), the robot-scaled semantic map.
    features: u (B, R, D, 224, 224), unit norm over D (training's sparse decode: the
        :class:`HeadFeatures` instead).
    scores: T_r (B, R, 224, 224) in [-1, 1] (None from the sparse decode).
    """

    modulated: torch.Tensor
    features: Any
    scores: Any


def unit(x: torch.Tensor, dim: int) -> torch.Tensor:
    """x / max(|x|, 1e-12) along ``dim``, as ``F.normalize``, from a sum of squares:
    on the CPU ``F.normalize``'s norm over the channels of a (B, D, 224, 224) map takes
    3x as long (17 vs 5 ms, a sixth of an inference); the two agree to 1.2e-7."""
    return x * torch.rsqrt((x * x).sum(dim, keepdim=True).clamp_min(1e-24))


@dataclass
class HeadFeatures:
    """The decoder's feature head before its final x2 bilinear resize and unit norm.

    low: (B, R, D, size/2, size/2). Training reads u only at a few thousand sampled
    pixels, so it interpolates and normalises just those (:meth:`at`), exactly as
    :meth:`full` would give them, instead of building (B, R, D, 224, 224) and its
    gradient: about half the time of a CPU training step.
    """

    low: torch.Tensor
    size: int

    def full(self) -> torch.Tensor:
        """u (B, R, D, size, size), unit norm over D."""
        b, r = self.low.shape[:2]
        u = F.interpolate(
            self.low.flatten(0, 1),
            size=(self.size, self.size),
            mode="bilinear",
            align_corners=False,
        )
        return unit(u, dim=1).reshape(b, r, *u.shape[1:])

    def scores(self, z: torch.Tensor) -> torch.Tensor:
        """T (B, R, size, size) = max_k z_{r,k}ᵀ u, clamped to [-1, 1], without building u.

        z: (R, K, D) unit prototypes. Equal to :meth:`CATModel.score` of :meth:`full` (to
        float rounding, ~1e-6) for about a tenth of its time: u = up(low) / |up(low)|,
        where up is the bilinear x2 resize, a fixed convex combination of <= 4 source
        cells per output pixel. So zᵀ up(low) = up(zᵀ low), a K-channel map resized
        instead of D channels, and |up(low)|² is a quadratic form in those cells: the
        inner products of each cell with its right, lower and two diagonal neighbours,
        computed once at the source resolution (:func:`_neighbour_dots`) and combined
        with the resize weights (:func:`_resized_sq_norm`). That replaces five passes
        over (B, R, D, 224, 224) floats, a third of an inference on the CPU.
        """
        b, r, _, h, w = self.low.shape
        low = self.low.flatten(0, 1).float()  # (B*R, D, h, w); bf16 weights: sums in fp32
        # numerator: each profile's prototypes against its own low-res features
        zz = z.to(low.dtype)[None].expand(b, -1, -1, -1).flatten(0, 1)  # (B*R, K, D)
        dots = torch.einsum("nkd,ndhw->nkhw", zz, low)
        num = F.interpolate(dots, size=(self.size, self.size), mode="bilinear", align_corners=False)
        sq = _resized_sq_norm(_neighbour_dots(low), h, w, self.size)  # (B*R, S, S)
        t = num * torch.rsqrt(sq.clamp_min(1e-24))[:, None]
        return t.amax(dim=1).clamp(-1.0, 1.0).reshape(b, r, self.size, self.size)

    def at(self, b: torch.Tensor, r: torch.Tensor, pix: torch.Tensor) -> torch.Tensor:
        """Unit features (n, D) of frame b, profile r at flat pixels ``pix`` of the full
        map (row * size + col): the same bilinear weights as ``F.interpolate(...,
        align_corners=False)`` (source = (dst + 0.5) * h / size - 0.5, clamped to the
        edge), gathered in one indexing call so the backward fills one gradient."""
        h, d = self.low.shape[-1], self.low.shape[2]
        if len(pix) == 0:
            return self.low.new_zeros(0, d)
        dev = self.low.device
        b, r, pix = b.to(dev), r.to(dev), pix.to(dev)
        y0, y1, wy = bilinear_source(pix // self.size, h, self.size)
        x0, x1, wx = bilinear_source(pix % self.size, h, self.size)
        n = len(pix)
        corners = self.low[
            b.repeat(4), r.repeat(4), :, torch.cat([y0, y0, y1, y1]), torch.cat([x0, x1, x0, x1])
        ].reshape(4, n, d)
        w = torch.stack([(1 - wy) * (1 - wx), (1 - wy) * wx, wy * (1 - wx), wy * wx])
        u = (corners * w[..., None].to(corners.dtype)).sum(dim=0)
        return F.normalize(u, dim=1)


def _channels_last(module: nn.Module) -> bool:
    """Whether ``module``'s first conv weight is channels-last (CATRunner makes it so)."""
    w = next(m.weight for m in module.modules() if isinstance(m, nn.Conv2d))
    return w.is_contiguous(memory_format=torch.channels_last) and not w.is_contiguous()


def _condition_pyramid(
    semantic: torch.Tensor, sides: list[int], frozen: bool
) -> list[torch.Tensor]:
    """S (B, C, H, W) resized to each side of ``sides`` (rising, each twice the last) as
    :func:`resize_condition` resizes it. Frozen (inference), where 2 x side divides H and
    W, the side comes from the next one by a 2x2 mean: the same area average (of equal
    blocks, so the mean of their 2x2 means, to float rounding) from a quarter of the
    pixels instead of all of S."""
    out: dict[int, torch.Tensor] = {}
    for side in reversed(sides):
        finer = out.get(2 * side)
        whole = semantic.shape[-2] % (2 * side) == 0 and semantic.shape[-1] % (2 * side) == 0
        if frozen and finer is not None and whole:
            out[side] = F.avg_pool2d(finer, 2)
        else:
            out[side] = resize_condition(semantic, (side, side))
    return [out[side] for side in sides]


def bilinear_source(
    dst: torch.Tensor, in_size: int, out_size: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where output indices ``dst`` of a bilinear resize ``in_size`` -> ``out_size`` read,
    as ``F.interpolate(..., align_corners=False)`` does: the two source indices (i0, i1)
    and the weight of i1 (source = (dst + 0.5) * in / out - 0.5, clamped to the edge)."""
    src = ((dst.float() + 0.5) * (in_size / out_size) - 0.5).clamp_min(0.0)
    i0 = src.floor().long().clamp_max(in_size - 1)
    return i0, (i0 + 1).clamp_max(in_size - 1), src - i0


def _neighbour_dots(low: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """low (N, D, h, w) -> five (N, h, w) maps of inner products over D of each cell
    (r, c) with: itself, (r, c+1), (r+1, c), (r+1, c+1), and of (r, c+1) with (r+1, c).

    A neighbour past the last column or row is the cell itself (the resize clamps to the
    edge there), so :func:`_resized_sq_norm` needs no special case at the borders."""

    def dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return (a * b).sum(dim=1)

    same = dot(low, low)
    right = torch.cat([dot(low[..., :-1], low[..., 1:]), same[..., -1:]], dim=-1)
    down = dot(low[:, :, :-1], low[:, :, 1:])
    diag = dot(low[:, :, :-1, :-1], low[:, :, 1:, 1:])  # (r, c) . (r+1, c+1)
    anti = dot(low[:, :, :-1, 1:], low[:, :, 1:, :-1])  # (r, c+1) . (r+1, c)
    diag = torch.cat([diag, down[..., -1:]], dim=-1)
    anti = torch.cat([anti, down[..., -1:]], dim=-1)
    # the last row's "lower" neighbour is itself: its own row's products
    down = torch.cat([down, same[:, -1:]], dim=1)
    diag = torch.cat([diag, right[:, -1:]], dim=1)
    anti = torch.cat([anti, right[:, -1:]], dim=1)
    return same, right, down, diag, anti


def _resized_sq_norm(dots: tuple[torch.Tensor, ...], h: int, w: int, size: int) -> torch.Tensor:
    """|up(low)|² (N, size, size) from :func:`_neighbour_dots` of ``low`` (N, D, h, w),
    where up is the bilinear resize to (size, size): with weights a0 + a1 = 1 between
    rows y0, y1 and b0 + b1 = 1 between columns x0, x1, the resized vector is
    Σ a_i b_j low[y_i, x_j] and its squared norm the weighted sum of the 16 pairwise
    products of those four cells, first across columns (per source row), then rows."""
    same, right, down, diag, anti = dots
    dev = same.device
    y0, y1, a1 = bilinear_source(torch.arange(size, device=dev), h, size)
    x0, x1, b1 = bilinear_source(torch.arange(size, device=dev), w, size)
    a0, b0 = 1 - a1, 1 - b1

    def cols(t: torch.Tensor, i: torch.Tensor) -> torch.Tensor:  # t[..., i], faster
        return t.index_select(-1, i)

    # per source row, columns resized: |.|² of a row's interpolated vector, and its
    # product with the next row's (x1 = x0 at the last column: right/diag/anti say so)
    row_sq = b0**2 * cols(same, x0) + b1**2 * cols(same, x1) + 2 * b0 * b1 * cols(right, x0)
    row_cross = b0**2 * cols(down, x0) + b1**2 * cols(down, x1)
    row_cross += b0 * b1 * (cols(diag, x0) + cols(anti, x0))
    a0, a1 = a0[:, None], a1[:, None]
    return (
        a0**2 * row_sq.index_select(1, y0)
        + a1**2 * row_sq.index_select(1, y1)
        + 2 * a0 * a1 * row_cross.index_select(1, y0)
    )


class CATModel(nn.Module):
    """Linear fusion + capability-conditioned SPADE decoder + prototypes."""

    # Buffers (registered in __init__), declared for the type checker.
    traversability: torch.Tensor  # (R, C) profile vectors
    prototypes: torch.Tensor  # (slots, K, D) unit-norm prototypes

    def __init__(self, config: CATConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        self.fuse = nn.Linear(2 * c.enc_dim, c.fused_dim)
        norm = {"spade": "spade", "uniform": "spade", "global": "global", "concat": "plain"}[
            c.conditioning
        ]
        extra_in = c.num_classes if c.conditioning == "concat" else 0
        blocks = []
        fin = c.fused_dim
        for fout in c.decoder_channels:
            blocks.append(
                SPADEResnetBlock(fin + extra_in, fout, c.num_classes, c.spade_hidden, norm=norm)
            )
            fin = fout
        self.blocks = nn.ModuleList(blocks)
        # Output head at 112x112, then a bilinear x2 to 224: a 1x1 conv and the
        # bilinear resize commute, so this is the same map as projecting at 224, for a
        # quarter of the cost.
        self.head = nn.Conv2d(fin, c.feat_dim, 1)

        vectors = torch.tensor(c.profile_vectors, dtype=torch.float32).reshape(
            len(c.profile_names), c.num_classes
        )
        self.register_buffer("traversability", vectors)
        n_slots = 1 if c.prototype == "shared" else len(c.profile_names)
        k = c.num_prototypes if c.prototype == "multiple" else 1
        # Unit-norm random start; training moves them by EMA (no gradient).
        z = torch.randn(max(n_slots, 1), k, c.feat_dim, generator=torch.Generator().manual_seed(0))
        self.register_buffer("prototypes", F.normalize(z, dim=-1))

    @property
    def reads_vectors(self) -> bool:
        """Whether the decoder sees the profile vector ("uniform" replaces it by 1s)."""
        return self.config.conditioning != "uniform"

    # -- profiles -------------------------------------------------------------------
    def profile_index(self, names: Sequence[str]) -> torch.Tensor:
        """Profile names -> (R,) long indices into the model's profiles."""
        known = self.config.profile_names
        missing = [n for n in names if n not in known]
        if missing:
            raise CatvizError(
                f"profiles {missing} are not in this checkpoint; it has "
                f"{', '.join(known) or 'none'}"
            )
        return torch.tensor(
            [known.index(n) for n in names], dtype=torch.long, device=self.traversability.device
        )

    def set_vectors(self, profiles: Mapping[str, RobotProfile]) -> list[str]:
        """Replace the traversability vector of every profile this model knows that is in
        ``profiles`` (e.g. one derived by ``catviz profiles derive``); the prototypes stay.
        Returns the names replaced."""
        names = [n for n in self.config.profile_names if n in profiles]
        vectors = list(self.config.profile_vectors)
        for name in names:
            v = np.asarray(profiles[name].traversability, np.float32)
            i = self.config.profile_names.index(name)
            self.traversability[i] = torch.from_numpy(v).to(self.traversability)
            vectors[i] = tuple(float(x) for x in v)
        self.config.profile_vectors = tuple(vectors)
        return names

    def _slots(self, profile_idx: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(profile_idx) if self.config.prototype == "shared" else profile_idx

    # -- forward --------------------------------------------------------------------
    def fuse_features(self, f_vis: torch.Tensor) -> torch.Tensor:
        """F_vis (B, h, w, 2d) -> F_fused (B, d', h, w). Once per frame."""
        return self.fuse(f_vis).permute(0, 3, 1, 2)

    def modulate(
        self, semantic: torch.Tensor, profile_idx: torch.Tensor, vectors: torch.Tensor | None = None
    ) -> torch.Tensor:
        """S (B, C, H, W) x v_r -> Ŝ (B, R, C, H, W). "uniform" uses v_r = 1.

        vectors: (R, C) to use instead of the profiles' own v_r (training's perturbed
        vectors; the prototypes still follow ``profile_idx``).
        """
        if self.config.conditioning == "uniform":
            v = torch.ones(
                len(profile_idx),
                self.config.num_classes,
                device=semantic.device,
                dtype=semantic.dtype,
            )
        elif vectors is not None:
            v = vectors.to(semantic.device, semantic.dtype)
        else:
            v = self.traversability[profile_idx].to(semantic.dtype)
        return semantic[:, None] * v[None, :, :, None, None]

    def decode(
        self,
        fused: torch.Tensor,
        semantic: torch.Tensor,
        profile_idx: torch.Tensor,
        vectors: torch.Tensor | None = None,
        sparse: bool = False,
    ) -> CATOutput:
        """F_fused (B, d', h, w) + S (B, C, H, W) -> outputs for R profiles, one batch.

        The semantic map is resized to each block's resolution ONCE and modulated per
        profile there (resize and per-channel scaling commute). vectors: see
        :meth:`modulate`. sparse: return the :class:`HeadFeatures` (to be read at
        sampled pixels) and no scores: training's path.
        """
        b, r = fused.shape[0], len(profile_idx)
        modulated = self.modulate(semantic, profile_idx, vectors)  # (B, R, C, H, W)
        x = fused[:, None].expand(b, r, *fused.shape[1:]).reshape(b * r, *fused.shape[1:])
        res = fused.shape[-1]
        frozen = not (self.training or torch.is_grad_enabled())
        conds = _condition_pyramid(semantic, [res * 2**i for i in range(len(self.blocks))], frozen)
        layout = torch.channels_last if _channels_last(self.blocks[0]) else torch.contiguous_format
        for block, resized in zip(self.blocks, conds, strict=True):
            cond = self.modulate(resized, profile_idx, vectors)
            # in the convs' layout: else every SPADE's first conv converts it again
            cond = cond.reshape(b * r, *cond.shape[2:]).contiguous(memory_format=layout)
            if self.config.conditioning == "concat":
                x = torch.cat([x, cond], dim=1)
            x = block(x, cond)
            if block is not self.blocks[-1]:
                x = F.interpolate(x, scale_factor=2, mode="nearest")
                res *= 2
        low = self.head(F.leaky_relu(x, 0.2))
        if torch.is_autocast_enabled(low.device.type):
            low = low.float()  # training under autocast: unit features (and the loss) in fp32
        head = HeadFeatures(low.reshape(b, r, *low.shape[1:]), self.config.out_size)
        if sparse:
            return CATOutput(modulated=modulated, features=head, scores=None)
        u = head.full()
        return CATOutput(modulated=modulated, features=u, scores=self.score(u, profile_idx))

    def forward(
        self,
        f_vis: torch.Tensor,
        semantic: torch.Tensor,
        profile_idx: torch.Tensor,
        vectors: torch.Tensor | None = None,
        sparse: bool = False,
    ) -> CATOutput:
        """F_vis (B, h, w, 2d), S (B, H, W, C) channels-last, profile_idx (R,) -> CATOutput.

        vectors: (R, C) in place of the profiles' own (see :meth:`modulate`); sparse:
        see :meth:`decode`."""
        return self.decode(
            self.fuse_features(f_vis), semantic.permute(0, 3, 1, 2), profile_idx, vectors, sparse
        )

    def infer(
        self, f_vis: torch.Tensor, semantic: torch.Tensor, profile_idx: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Inference: F_vis (B, h, w, 2d), S (B, H, W, C) -> (Ŝ (B, R, C, H, W), T (B, R,
        224, 224)), the scores of :meth:`forward` (to ~1e-6) without the (B, R, D, 224,
        224) features u, which inference never reads (:meth:`HeadFeatures.scores`)."""
        # a module call, so forward hooks see the pass (catviz.eval.capability's capture)
        out = self(f_vis, semantic, profile_idx, sparse=True)
        z = self.prototypes[self._slots(profile_idx)]  # (R, K, D)
        return out.modulated, out.features.scores(z)

    def score(self, u: torch.Tensor, profile_idx: torch.Tensor) -> torch.Tensor:
        """u (B, R, D, H, W) unit norm -> T (B, R, H, W) = max_k z_{r,k}ᵀ u ∈ [-1, 1]."""
        z = self.prototypes[self._slots(profile_idx)].to(u.dtype)  # (R, K, D)
        sim = torch.einsum("rkd,brdhw->brkhw", z, u)
        # Clamp only the rounding of two unit vectors (bf16 can overshoot 1 slightly).
        return sim.amax(dim=2).clamp(-1.0, 1.0)

    # -- prototypes -----------------------------------------------------------------
    @torch.no_grad()
    def update_prototype(self, profile: int | str, positives: torch.Tensor) -> None:
        """EMA update of profile r's prototype(s) from positive features (N, D).

        per-robot/shared: z <- normalise(m z + (1 - m) normalise(mean(u))).
        multiple: each positive goes to its most similar of the k prototypes, and each
        prototype moves towards the mean of its own positives (an online k-means).
        """
        if isinstance(profile, str):
            profile = int(self.profile_index([profile])[0])
        if positives.numel() == 0:
            return
        slot = 0 if self.config.prototype == "shared" else profile
        m = self.config.ema_momentum
        pos = F.normalize(positives.float(), dim=-1)
        z = self.prototypes[slot]  # (K, D)
        assign = (pos @ z.T).argmax(dim=1)
        for k in range(z.shape[0]):
            sel = pos[assign == k]
            if len(sel):
                target = F.normalize(sel.mean(dim=0), dim=0)
                z[k] = F.normalize(m * z[k] + (1 - m) * target, dim=0)


def count_trainable_parameters(model: nn.Module) -> int:
    """Number of parameters with ``requires_grad`` (buffers and frozen parts excluded)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


PAPER_TRAINABLE_PARAMETERS = 8.74e6


def paper_config(profiles: Mapping[str, RobotProfile] | None = None) -> CATConfig:
    """Table I dims (d=768, d'=384, D=64, C=10) with the given (or no) profiles."""
    cfg = CATConfig()
    return cfg.with_profiles(profiles) if profiles else cfg


def as_numpy(t: torch.Tensor) -> np.ndarray:
    """Detached float32 numpy copy (bf16 has no numpy dtype)."""
    return t.detach().float().cpu().numpy()
