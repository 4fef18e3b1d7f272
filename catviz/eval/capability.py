"""Where does the legged map differ from the wheeled one? Ground-truth regions, ΔT.

On catworld every frame carries each profile's exact traversable mask
(``/gt/traversable/<profile>``). Squashed to the model's square frame (N x N, 224,
nearest; :func:`catviz.scoring.positives.to_square`) the legged and wheeled masks split the
frame into four regions (:func:`region_masks`):

- ``legged_only``: legged-traversable and not wheeled-traversable (stairs, rocks, mud);
- ``wheeled_only``: wheeled-traversable and not legged-traversable (rare);
- ``shared``: traversable for both;
- ``neither``: traversable for none (walls, trunks, sky).

A capability-aware model raises the legged map over the wheeled one on legged-only
pixels and not elsewhere. Per frame and region this module takes the mean of

    ΔT = (T_legged + 1) / 2 − (T_wheeled + 1) / 2        (display scale, in [-1, 1])

for the checkpoint (``cat``) and two decompositions of it (:func:`decompose_output`),
each with one factor of the difference held fixed at the anchor profile's (wheeled):

- ``vector_only``: both maps scored with the anchor's prototype z_w, decoded with their
  own vectors: ΔT = (z_wᵀ u(v_l) − z_wᵀ u(v_w)) / 2, what the vectors alone change;
- ``prototype_only``: both maps decoded with the anchor's vector v_w, scored with their
  own prototypes: ΔT = (z_lᵀ u(v_w) − z_wᵀ u(v_w)) / 2, what the prototypes alone change.

The two do not add up to the full ΔT in general (the decoder is non-linear in v and
the score takes a max over k prototypes). Baselines sit beside them: ``uniform_capability``
(the checkpoint with every vector set to 1, so only prototypes differ) and
``constant_map``, one per-pixel prior for every profile (ΔT = 0 by construction; it is
the yardstick of the planned-path AUROC in :mod:`catviz.eval.paired_paths`). Its values
are the mean safety-buffered trajectory mask over the TRAINING recordings' frames
(:func:`trajectory_prior`), or an (N, N) array handed in (:func:`load_constant_map`).

The summary number is the ratio ΔT(legged-only) / ΔT(shared) of the frame-averaged
means (NaN when the shared ΔT is 0): about 1 means the legged map is just higher
everywhere; capability awareness makes it large. Also recorded: each region's share of
the frame and the mean 1 − cos(u(v_l), u(v_w)) in it, how far the vectors move the
decoder features.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from catviz.cat.inference import CATRunner
from catviz.cat.model import CATModel, CATOutput, HeadFeatures, as_numpy
from catviz.config import ReplayConfig
from catviz.core.atomic import atomic_write_bytes
from catviz.core.errors import CatvizError
from catviz.core.topics import GT_TRAVERSABLE_PREFIX as GT_TRAVERSABLE
from catviz.io.recordings import find_recordings, robot_of
from catviz.io.sync import FrameSource
from catviz.pipeline import Pipeline
from catviz.profiles import RobotProfile
from catviz.scoring.metrics import region_masks, region_means
from catviz.scoring.positives import to_square

WHEELED, LEGGED = "wheeled", "legged"
ANCHOR = WHEELED  # the profile whose prototype / vector is held fixed
REGIONS: dict[str, str] = {
    "legged_only": "legged-only",
    "wheeled_only": "wheeled-only",
    "shared": "shared",
    "neither": "neither",
}
CAPABILITY_METHODS: dict[str, str] = {
    "cat": "CAT",
    "vector_only": "CAT, prototype fixed (z_wheeled): vector only",
    "prototype_only": "CAT, vector fixed (v_wheeled): prototype only",
    "semantic_prior": "Semantic prior only (Σ_c Ŝ_r)",
    "uniform_capability": "Uniform capability (v_r = 1)",
    "constant_map": "Constant map (mean training trajectory mask)",
    "ground_truth": "Ground-truth masks as maps (oracle)",
}
GT_THRESHOLD = 127  # /gt/traversable images are 0 / 255 mono8
PRIOR_EVERY = 3  # the constant map averages every N-th training frame
RATIO_MIN_DENOMINATOR = 1e-9  # |ΔT(shared)| below this: the ratio is undefined


# ----------------------------------------------------------------------------- regions


def ground_truth_pair(
    ground_truth: Mapping[str, np.ndarray], size: int
) -> dict[str, np.ndarray] | None:
    """A frame's wheeled and legged traversable masks, (size, size) bool in the square
    model frame; None unless the frame has both (catworld frames do)."""
    masks = {}
    for p in (WHEELED, LEGGED):
        img = ground_truth.get(GT_TRAVERSABLE + p)
        if img is None:
            return None
        masks[p] = to_square(np.asarray(img) > GT_THRESHOLD, size)
    return masks


def capability_metrics(
    maps: Mapping[str, Mapping[str, np.ndarray]], regions: Mapping[str, np.ndarray]
) -> dict[str, float]:
    """One frame's ``cap/<method>/<region>`` = mean ΔT per region, and
    ``cap/share/<region>`` = the region's share of the frame.

    maps: method -> profile -> (N, N) score on the display scale (T + 1) / 2; every
    method needs the legged and the wheeled map.
    """
    out: dict[str, float] = {}
    for method, per_profile in maps.items():
        delta = np.asarray(per_profile[LEGGED], np.float64) - np.asarray(
            per_profile[WHEELED], np.float64
        )
        out.update(region_means(delta, regions, f"cap/{method}"))
    total = max(sum(int(m.sum()) for m in regions.values()), 1)
    out.update({f"cap/share/{name}": float(m.sum()) / total for name, m in regions.items()})
    return out


def capability_ratio(means: Mapping[str, float], method: str) -> float:
    """ΔT(legged-only) / ΔT(shared) of one method's frame-averaged means (NaN when
    either is undefined or the shared ΔT is 0)."""
    lo = means.get(f"cap/{method}/legged_only", math.nan)
    sh = means.get(f"cap/{method}/shared", math.nan)
    if math.isnan(lo) or math.isnan(sh) or abs(sh) < RATIO_MIN_DENOMINATOR:
        return math.nan
    return lo / sh


# ----------------------------------------------------------------------------- decomposition


@dataclass
class Decomposition:
    """One frame's legged and wheeled maps, with and without each factor held fixed.

    maps: "cat" / "vector_only" / "prototype_only" -> profile -> (N, N) float32 on the
    display scale (T + 1) / 2. u_cos_distance: (N, N) float32, 1 − u(v_l)ᵀ u(v_w) per
    pixel (0 = the vectors do not move the features). anchor: the held-fixed profile.
    """

    maps: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    u_cos_distance: np.ndarray | None = None
    anchor: str = ANCHOR


def decompose_output(
    model: CATModel, profile_idx: torch.Tensor, output: CATOutput, anchor: str = ANCHOR
) -> Decomposition:
    """The decomposition from one decoder pass that scored (at least) legged and wheeled.

    profile_idx (R,) and output (:class:`CATOutput`, batch 1) of ``model`` for those
    profiles. With u_r = u(v_r) the decoder features and z_r the prototype(s): cat =
    z_rᵀ u_r; vector_only = z_aᵀ u_r; prototype_only = z_rᵀ u_a (a = anchor), each
    through :meth:`CATModel.score` (max over k prototypes, clamped to [-1, 1]). No
    decoder pass here: the vector is only an input of the decoder, so holding it fixed
    means re-using the anchor's u, and holding the prototype fixed re-scoring with z_a.
    The runner's pass (:meth:`CATModel.infer`) brings the features before their resize
    (:class:`HeadFeatures`): u is built from them here, and cat = z_rᵀ u (equal to the
    runner's T to ~1e-6).
    """
    if anchor not in (LEGGED, WHEELED):
        raise CatvizError(f"anchor {anchor!r} must be {LEGGED!r} or {WHEELED!r}")
    names = [LEGGED, WHEELED]
    want = model.profile_index(names).tolist()
    have = [int(i) for i in profile_idx.tolist()]
    if any(i not in have for i in want):
        raise CatvizError("the decoder pass did not score both legged and wheeled")
    with torch.inference_mode():
        features = output.features
        full = features.full() if isinstance(features, HeadFeatures) else features
        pos = torch.tensor([have.index(i) for i in want], device=full.device)
        idx = profile_idx.to(pos.device)[pos]
        a = names.index(anchor)
        u = full[:, pos]  # (1, 2, D, N, N), unit norm over D
        scores = {
            "cat": model.score(u, idx) if output.scores is None else output.scores[:, pos],
            "vector_only": model.score(u, idx[[a, a]]),
            "prototype_only": model.score(u[:, [a, a]], idx),
        }
        dist = 1.0 - (u[0, 0] * u[0, 1]).sum(dim=0)
    dec = Decomposition(anchor=anchor, u_cos_distance=as_numpy(dist))
    for variant, t in scores.items():
        t_np = as_numpy(t[0])
        dec.maps[variant] = {n: (t_np[i] + 1.0) / 2.0 for i, n in enumerate(names)}
    return dec


def _frames_in(output: CATOutput) -> int:
    """The batch size of a decoder pass (full features u, or the runner's HeadFeatures)."""
    features = output.features
    return int(features.low.shape[0] if isinstance(features, HeadFeatures) else features.shape[0])


class DecoderCapture:
    """Catches the CAT model's inputs and output while a runner scores one frame.

    A forward hook on ``model`` (removed on exit), so the frame goes through the
    runner's own preprocessing, encoder and segmenter, and the decomposition costs no
    second encoder or decoder pass::

        with DecoderCapture(runner.model) as cap:
            maps = runner(rgb, depth, ["legged", "wheeled"])
        dec = cap.decomposition()
    """

    def __init__(self, model: CATModel) -> None:
        self.model = model
        self.calls: list[tuple[torch.Tensor, CATOutput]] = []
        self._handle: torch.utils.hooks.RemovableHandle | None = None

    def __enter__(self) -> DecoderCapture:
        self.calls.clear()
        self._handle = self.model.register_forward_hook(self._hook, with_kwargs=True)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None

    def _hook(self, module: torch.nn.Module, args: tuple, kwargs: dict, output: CATOutput) -> None:
        idx = args[2] if len(args) > 2 else kwargs["profile_idx"]
        self.calls.append((idx.detach(), output))

    def decomposition(self, anchor: str = ANCHOR) -> Decomposition:
        """:func:`decompose_output` of the one decoder pass seen (CatvizError unless
        exactly one pass of batch 1 was seen)."""
        if len(self.calls) != 1 or _frames_in(self.calls[0][1]) != 1:
            raise CatvizError(
                f"expected one CAT decoder pass of one frame, saw "
                f"{len(self.calls)}; the runner no longer calls the model "
                "once per frame"
            )
        idx, out = self.calls[0]
        return decompose_output(self.model, idx, out, anchor)


def decompose(
    runner: CATRunner, rgb: np.ndarray, depth: np.ndarray, anchor: str = ANCHOR
) -> Decomposition:
    """The decomposition of one frame: rgb (H, W, 3) uint8, depth (H, W) float32 metres
    (NaN invalid), through ``runner`` itself (its ``cat`` maps are the runner's)."""
    with DecoderCapture(runner.model) as cap:
        runner(rgb, depth, [LEGGED, WHEELED])
    return cap.decomposition(anchor)


def capability_frame_metrics(
    dec: Decomposition,
    baselines: Mapping[str, Mapping[str, np.ndarray]],
    truth: Mapping[str, np.ndarray],
) -> dict[str, float]:
    """All capability values of one frame: ΔT per region of the decomposition and of
    ``baselines`` (method -> profile -> display-scale map), region shares and the mean
    feature distance ``cap/u_cos_dist/<region>``. truth: :func:`ground_truth_pair`."""
    regions = region_masks(truth[LEGGED], truth[WHEELED])
    out = capability_metrics({**dec.maps, **baselines}, regions)
    if dec.u_cos_distance is not None:
        out.update(region_means(dec.u_cos_distance, regions, "cap/u_cos_dist"))
    return out


# ----------------------------------------------------------------------------- constant map


@dataclass(frozen=True)
class ConstantMap:
    """A per-pixel prior used as every profile's map: values (N, N) float64 in [0, 1]
    in the square model frame; source says where it came from, in words."""

    values: np.ndarray
    source: str


def trajectory_prior(
    recordings: Sequence[Path],
    profiles: Mapping[str, RobotProfile],
    size: int,
    *,
    every: int = PRIOR_EVERY,
    config: ReplayConfig | None = None,
    on_frame: Callable[[], None] | None = None,
) -> ConstantMap:
    """The mean safety-buffered trajectory mask (the training positives) over every
    ``every``-th frame of ``recordings``, each with its own robot's footprint, squashed to
    (size, size). Frames without a visible trajectory count as empty masks."""
    config = config or ReplayConfig()
    total = np.zeros((size, size), np.float64)
    n = 0
    for path in recordings:
        probe = FrameSource(path, config, next(iter(profiles.values())).mount)
        robot = robot_of(probe, path, dict(profiles))
        source = FrameSource(path, config, profiles[robot].mount, every=every, index=probe.index)
        pipe = Pipeline(config, profiles[robot])
        for frame in source:
            traj = pipe.process(frame).trajectory
            if traj is not None:
                total += to_square(traj.buffered, size)
            n += 1
            if on_frame is not None:
                on_frame()
    if n == 0:
        raise CatvizError("constant map: the training recordings gave no frames")
    names = ", ".join(Path(p).name for p in recordings)
    return ConstantMap(
        total / n, f"mean safety-buffered trajectory mask of {n} frames (one in {every}) of {names}"
    )


def load_constant_map(
    path: Path,
    size: int,
    profiles: Mapping[str, RobotProfile],
    *,
    exclude: Sequence[str] = (),
    every: int = PRIOR_EVERY,
    on_frame: Callable[[], None] | None = None,
) -> ConstantMap:
    """The constant map from ``path``: an ``.npy`` (N, N) float array (loaded without
    pickle, resized to size x size with area averaging when it has another size), or a
    folder of recordings whose training runs (not :data:`catviz.catalog.TEST_SPLIT`, not
    named in ``exclude``) give :func:`trajectory_prior`."""
    path = Path(path)
    if path.suffix == ".npy":
        try:
            values = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise CatvizError(f"--prior {path}: cannot read it as a .npy array ({exc})") from None
        if values.ndim != 2 or not np.all(np.isfinite(values)):
            raise CatvizError(f"--prior {path}: needs a finite 2-D array, got shape {values.shape}")
        values = values.astype(np.float64)
        if values.shape != (size, size):
            values = cv2.resize(values, (size, size), interpolation=cv2.INTER_AREA)
        return ConstantMap(values, f"the array in {path.name}")
    if not path.exists():
        raise CatvizError(f"--prior {path}: not found (a folder of recordings or an .npy)")
    runs = [p for p in find_recordings(path) if p.name not in exclude and p.stem not in exclude]
    if not runs:
        raise CatvizError(
            f"--prior {path}: no training recording inside (held-out and "
            "evaluated ones are left out)"
        )
    return trajectory_prior(runs, profiles, size, every=every, on_frame=on_frame)


def save_constant_map(cmap: ConstantMap, path: Path) -> None:
    """Write the values as ``.npy`` (float64, no pickle), atomically; ``--prior`` reads it
    back."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(cmap.values, np.float64), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())
