"""``catviz eval --real``: how a map ranks ground above obstacles on a real recording.

A real recording has no class ground truth, but metric depth and the camera's pose in the
base say which pixels lie on the road plane and which stand up from it
(:mod:`catviz.geometry.ground`: ground within 0.25 m of the fitted plane, obstacle at least
0.6 m above it and nearer than 30 m). On the held-out end of the route
(:mod:`catviz.io.holdout`, never trained on) every map is scored by:

- **within-row AUROC**: in each image row, ground ranked above obstacles, averaged over
  the rows of a frame and then over frames. Where a pixel lies in the image says a lot
  (ground low, walls high); within one row that knowledge cancels;
- **whole-image AUROC**: the same over the whole image (the row position helps here);
- the **path metrics** of Table II against the robot's own safety-buffered future path.

Always beside the maps that could fool the metric: the **position prior** (each pixel's
share of ground over the training part's frames: where road lies in the image), the
**catworld-only model** (``--baseline-checkpoint``), and, as a reference, **log depth**
itself: the ground/obstacle labels come from that depth, so a map that is the depth
ranks every row almost perfectly. A model that reads depth can learn that; what the
metric shows is that a map ranks by geometry, not that it knows terrain.

The segmenter is scored on the same pixels (**geometry agreement**): the share of ground
pixels whose argmax class is a ground surface and of obstacle pixels whose class is a
structure (:data:`catviz.core.terrain.GROUND_SURFACES` / ``OBSTACLE_STRUCTURES``).
Every map is compared at the camera image's size (the maps are resized from the model's
square), so a row is an image row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from catviz.cat.inference import CATRunner
from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.terrain import GROUND_SURFACE_IDS, OBSTACLE_STRUCTURE_IDS
from catviz.eval.tables import METRIC_HEADERS, Table
from catviz.geometry.ground import GroundRule, ground_masks
from catviz.io.frame import Frame
from catviz.io.holdout import RouteHoldout, route_holdout
from catviz.io.index import index_recording
from catviz.io.sync import FrameSource
from catviz.pipeline import Pipeline
from catviz.profiles import RobotProfile
from catviz.scoring.metrics import FrameAverages, auroc, path_metrics, within_row_auroc

PRIOR = "position prior"
DEPTH = "log depth (the labels' own source)"
REAL_METRICS = ("within_row_auroc", "auroc", "path_auroc", "path_mean_trav", "path_ext_act_90r")
# Where the legged map differs from the wheeled one: the robot's buffered route, ground
# off it (pavements, verges, kerbs the car never drove) and obstacles.
DIFFERENCE_REGIONS = ("route", "ground_off_route", "obstacle")


@dataclass(frozen=True)
class RealEvalRequest:
    """One real recording, the checkpoints to score and how the route is split.

    profiles: the profiles of ``checkpoint`` to score (e.g. car, wheeled, legged);
    baseline: the catworld-only checkpoint (None: no such row); baseline_profiles: its
    profiles, in the same order (it may have no ``car``: its wheeled stands in).
    """

    recording: Path
    robot: str
    checkpoint: Path
    profiles: tuple[str, ...]
    baseline: Path | None = None
    baseline_profiles: tuple[str, ...] = ()
    holdout: float = 0.25
    gap_m: float = 50.0
    every: int = 1
    rule: GroundRule = field(default_factory=GroundRule)
    config: ReplayConfig = field(default_factory=ReplayConfig)


@dataclass
class RealEvalResult:
    """Per-map frame averages on the held-out frames, the segmenter agreement per model,
    and the split."""

    recording: str
    split: RouteHoldout
    start_ns: int
    frames: int
    train_frames: int
    route_gap_m: float  # nearest approach of the held-out route to a training frame's base
    maps: dict[str, FrameAverages]
    segmenter: dict[str, dict[str, float]]
    rows: dict[str, int]
    # mean (T_legged − T_wheeled) on the (T + 1) / 2 scale per DIFFERENCE_REGIONS; None
    # when the checkpoint was not asked for both profiles
    difference: FrameAverages | None = None

    def difference_table(self) -> Table | None:
        """ΔT = legged − wheeled per region, or None without both maps."""
        if self.difference is None:
            return None
        m, c = self.difference.means(), self.difference.counts()
        header = ["Map", "ΔT route", "ΔT ground off the route", "ΔT obstacles"]
        rows: list[list[str | float]] = [
            ["CAT legged − wheeled", *(m.get(k, math.nan) for k in DIFFERENCE_REGIONS)]
        ]
        notes = [
            "ΔT = (T_legged + 1) / 2 − (T_wheeled + 1) / 2, the mean over a region's pixels "
            "per frame, averaged over frames (frames with pixels in the region: "
            + ", ".join(f"{k} {c.get(k, 0)}" for k in DIFFERENCE_REGIONS)
            + ")",
            "route: the robot's own safety-buffered future path; ground off the route: depth "
            "ground outside it (pavements, verges, the far lane)",
        ]
        return Table(
            "real_difference",
            f"Real recording {self.recording}: where the legged map differs from the wheeled",
            header,
            rows,
            notes,
        )

    def table(self) -> Table:
        """Rows: every map; columns: the real-image metrics."""
        header = [
            "Map",
            "Within-row AUROC ↑",
            "Whole-image AUROC ↑",
            "Path AUROC ↑",
            METRIC_HEADERS["mean_trav"].replace("Mean", "Path Mean"),
            METRIC_HEADERS["ext_act_90r"],
        ]
        rows: list[list[str | float]] = []
        for name, avg in self.maps.items():
            m = avg.means()
            rows.append([name, *(m.get(k, math.nan) for k in REAL_METRICS)])
        notes = [
            f"{self.frames} held-out frames of {self.recording} ({self.split.heldout_m:.0f} m "
            f"of {self.split.route_m:.0f} m, the last {self.split.fraction:.0%} of the route); "
            f"{self.train_frames} training frames; the held-out route stays "
            f"{self.route_gap_m:.1f} m or more from every training frame",
            "ground: within 0.25 m of the road plane fitted to the depth; obstacle: at least "
            "0.6 m above it and nearer than 30 m (catviz.geometry.ground)",
            f"{DEPTH}: the labels are made from this depth; a map equal to it ranks every "
            "row almost perfectly, so the metric rewards reading geometry",
        ]
        return Table(
            "real", f"Real recording {self.recording}: ground vs obstacles", header, rows, notes
        )

    def segmenter_table(self) -> Table:
        """Segmenter argmax against the depth geometry, per model."""
        header = ["Segmenter", "Ground → ground surface ↑", "Obstacle → structure ↑", "Mean ↑"]
        rows: list[list[str | float]] = [
            [name, s["ground"], s["obstacle"], (s["ground"] + s["obstacle"]) / 2]
            for name, s in self.segmenter.items()
        ]
        return Table(
            "real_segmenter",
            f"Real recording {self.recording}: segmenter vs depth geometry",
            header,
            rows,
            [
                "ground surfaces: paved, dirt, grass, gravel, mud; structures: bushes, tree, "
                "wall (stairs and rocks count as neither)"
            ],
        )

    def to_dict(self) -> dict:
        return {
            "recording": self.recording,
            "frames": self.frames,
            "train_frames": self.train_frames,
            "heldout_from_s": (self.split.heldout_from_ns - self.start_ns) / 1e9,
            "heldout_m": self.split.heldout_m,
            "route_m": self.split.route_m,
            "route_gap_m": self.route_gap_m,
            "maps": {k: {"means": v.means(), "frames": v.counts()} for k, v in self.maps.items()},
            "rows": self.rows,
            "segmenter": self.segmenter,
            "difference": None
            if self.difference is None
            else {"means": self.difference.means(), "frames": self.difference.counts()},
        }


def resize_to(image: np.ndarray, height: int, width: int, nearest: bool = False) -> np.ndarray:
    """A model-square map back onto the camera image (the inverse of the squash)."""
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interp)


def score_map(
    avg: FrameAverages, scores: np.ndarray, masks, path: np.ndarray | None, rows: list[int]
) -> None:
    """Add one frame's real-image metrics of ``scores`` (H, W) to ``avg``."""
    g, o = masks.ground, masks.obstacle
    value, n_rows = within_row_auroc(scores, g, o)
    avg.add("within_row_auroc", value)
    rows.append(n_rows)
    keep = g | o
    avg.add("auroc", auroc(scores[keep], g[keep]) if keep.any() else math.nan)
    if path is not None and path.any():
        pm = path_metrics(scores, path)
        avg.add("path_auroc", pm["auroc"])
        avg.add("path_mean_trav", pm["mean_trav"])
        avg.add("path_ext_act_90r", pm["ext_act_90r"])


def add_differences(avg: FrameAverages, diff: np.ndarray, masks, path: np.ndarray | None) -> None:
    """Add one frame's mean ``diff`` (H, W) per :data:`DIFFERENCE_REGIONS` to ``avg``
    (a region without pixels in this frame is left out of its mean)."""
    route = path if path is not None else np.zeros_like(masks.ground)
    regions = {
        "route": route,
        "ground_off_route": masks.ground & ~route,
        "obstacle": masks.obstacle,
    }
    for name, region in regions.items():
        avg.add(name, float(diff[region].mean()) if region.any() else math.nan)


def agreement(classes: np.ndarray, masks) -> tuple[float, float]:
    """(share of ground pixels labelled a ground surface, share of obstacle pixels
    labelled a structure) of one frame's argmax classes (H, W)."""
    g, o = masks.ground, masks.obstacle
    ground = float(np.isin(classes[g], GROUND_SURFACE_IDS).mean()) if g.any() else math.nan
    obstacle = float(np.isin(classes[o], OBSTACLE_STRUCTURE_IDS).mean()) if o.any() else math.nan
    return ground, obstacle


def evaluate_real(
    req: RealEvalRequest,
    profiles: Mapping[str, RobotProfile],
    on_frame: Callable[[], None] | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> RealEvalResult:
    """Score the checkpoint (and the baselines) on the held-out end of ``req.recording``."""
    if req.robot not in profiles:
        raise CatvizError(
            f"--real-robot {req.robot!r} is not a profile; known: {', '.join(profiles)}"
        )
    index = index_recording(req.recording, req.config)
    split = route_holdout(index, req.holdout, req.gap_m)
    log(f"{req.recording.name}: {split.describe(index.start_ns)}")
    runners = {"CAT": CATRunner.from_checkpoint(req.checkpoint)}
    if req.baseline is not None:
        runners["catworld-only"] = CATRunner.from_checkpoint(req.baseline)
    for name, profs in (("CAT", req.profiles), ("catworld-only", req.baseline_profiles)):
        if name in runners:
            missing = [p for p in profs if p not in runners[name].profiles]
            if missing:
                raise CatvizError(
                    f"{name} checkpoint has no profile {', '.join(missing)}; it has "
                    f"{', '.join(runners[name].profiles)}"
                )

    # pass 1: the training part gives the position prior (mean ground mask)
    prior_sum: np.ndarray | None = None
    n_train = 0
    train_xy = []
    for f in FrameSource(req.recording, req.config, profiles[req.robot].mount, every=req.every):
        if split.role(f.stamp_ns, f.T_world_base) != "train" or not _usable(f):
            continue
        assert f.depth is not None and f.T_base_cam is not None  # _usable
        g = ground_masks(f.camera, f.depth, f.T_base_cam, req.rule).ground
        prior_sum = g.astype(np.float64) if prior_sum is None else prior_sum + g
        n_train += 1
        train_xy.append(np.asarray(f.T_world_base)[:2, 3])
    if prior_sum is None:
        raise CatvizError(
            f"{req.recording}: no training frames outside the held-out route "
            f"(hold-out {req.holdout}, gap {req.gap_m} m): hold out less"
        )
    prior = (prior_sum / n_train).astype(np.float32)
    gap = float(
        np.min(np.linalg.norm(split.heldout_xy[:, None] - np.array(train_xy)[None], axis=-1))
    )

    # pass 2: the held-out frames
    labels = [f"CAT {p}" for p in req.profiles]
    labels += [f"catworld-only {p}" for p in req.baseline_profiles if "catworld-only" in runners]
    maps = {name: FrameAverages() for name in [*labels, PRIOR, DEPTH]}
    rows: dict[str, list[int]] = {name: [] for name in maps}
    seg_scores: dict[str, list[tuple[float, float]]] = {name: [] for name in runners}
    pipe = Pipeline(req.config, profiles[req.robot])
    both = "wheeled" in req.profiles and "legged" in req.profiles
    difference = FrameAverages() if both else None
    n = 0
    for f in FrameSource(req.recording, req.config, profiles[req.robot].mount, every=req.every):
        if split.role(f.stamp_ns, f.T_world_base) != "heldout" or not _usable(f):
            continue
        assert f.depth is not None and f.T_base_cam is not None  # _usable
        masks = ground_masks(f.camera, f.depth, f.T_base_cam, req.rule)
        traj = pipe.process(f).trajectory
        path = traj.buffered if traj is not None else None
        h, w = f.height, f.width
        for name, runner in runners.items():
            profs = req.profiles if name == "CAT" else req.baseline_profiles
            out = runner(f.rgb, f.depth, list(profs))
            for p in profs:
                score_map(
                    maps[f"{name} {p}"],
                    resize_to((out.traversability[p] + 1) / 2, h, w),
                    masks,
                    path,
                    rows[f"{name} {p}"],
                )
            classes = resize_to(out.semantic.argmax(-1).astype(np.uint8), h, w, nearest=True)
            seg_scores[name].append(agreement(classes, masks))
            if name == "CAT" and difference is not None:
                t = out.traversability
                d = resize_to((t["legged"] - t["wheeled"]) / 2, h, w)
                add_differences(difference, d, masks, path)
        score_map(maps[PRIOR], prior, masks, path, rows[PRIOR])
        log_depth = np.log(np.nan_to_num(f.depth, nan=1e-3).clip(1e-3)).astype(np.float32)
        score_map(maps[DEPTH], log_depth, masks, None, rows[DEPTH])  # not a [0, 1] map
        n += 1
        if on_frame is not None:
            on_frame()
    if n == 0:
        raise CatvizError(f"{req.recording}: no held-out frames with depth and a camera pose")
    segmenter = {
        f"{name} ({runners[name].segmenter.config.kind} segmenter)": {
            "ground": float(np.nanmean([s[0] for s in v])),
            "obstacle": float(np.nanmean([s[1] for s in v])),
        }
        for name, v in seg_scores.items()
    }
    return RealEvalResult(
        recording=req.recording.name,
        split=split,
        start_ns=index.start_ns,
        frames=n,
        train_frames=n_train,
        route_gap_m=gap,
        maps=maps,
        segmenter=segmenter,
        rows={k: int(sum(v)) for k, v in rows.items()},
        difference=difference,
    )


def _usable(f: Frame) -> bool:
    return f.depth is not None and f.T_base_cam is not None and f.T_world_base is not None


def default_profiles(checkpoint_profiles: Sequence[str], robot: str) -> tuple[str, ...]:
    """The robot's own profile first, then wheeled and legged, where the checkpoint has
    them."""
    wanted = [robot, "wheeled", "legged"]
    return tuple(dict.fromkeys(p for p in wanted if p in checkpoint_profiles))
