"""Evaluate a checkpoint on recordings and on NaviTrace-format data (paper Sec. IV).

Per frame, in the model's square frame (224 x 224; masks resized nearest), for each
METHOD (:data:`METHODS`) and each scored profile:

- Table II (``t2/<method>/<metric>``): Mean Trav., AUROC, AUPRC, Ext.Act.@90R of the
  queried profile's map against the positive mask (see :mod:`catviz.scoring.positives` for the
  sources). On recordings the queried profile is the recording robot's own unless
  ``profile`` is given; on NaviTrace it is ``profile`` (default wheeled, as in the paper).
- Table III (``t3/<profile>/<path>``): the mean of (T_p + 1) / 2 under profile p over the
  wheeled path, the legged path, and the legged-only pixels (legged path minus wheeled
  path), on frames that have both paths;
- Embodiment AUROC (``emb/<method>/emb_w``, ``emb_l``): the wheeled (legged) map ranks
  wheeled-only (legged-only) path pixels above the other profile's exclusive pixels;
  ``emb_mean`` their mean and ``contrast`` (T_l − T_w ranking the legged path first),
  both 0.5 for any profile-independent map
  (:func:`catviz.eval.paired_paths.embodiment_metrics`). On catworld the two paths are
  the robots' own routes, and the camera's own is always one of them: read the planned
  paths below instead.

On recordings with catworld ground truth (both ``/gt/traversable/wheeled`` and
``/gt/traversable/legged``), measurements that the camera's own route cannot fool:

- capability (``cap/<method>/<region>``): mean ΔT = (T_l + 1)/2 − (T_w + 1)/2 on the
  ground-truth legged-only / wheeled-only / shared / neither pixels, for CAT, CAT with
  the prototype or the vector held fixed, and the baselines (:mod:`catviz.eval.capability`);
- Embodiment AUROC on paired planned paths (``pp/<method>/emb_w``, ``emb_l``,
  ``emb_mean``, ``contrast``): each profile's shortest route to a common goal on its own
  ground truth, so neither path is the camera's (:mod:`catviz.eval.paired_paths`).

Methods: ``cat`` (T_r of the checkpoint); ``semantic_prior`` (Σ_c Ŝ_r, the segmenter
scaled by the profile vector, no decoder); ``uniform_capability`` (the same checkpoint
with every profile vector set to 1 at inference, i.e. the decoder without the robot's
capabilities); with a constant map given, ``constant_map`` (that one per-pixel prior
for every profile, e.g. the mean training trajectory mask). Every number is a per-frame
value averaged over the frames where it is defined; the frames left out are counted per
metric.
"""

from __future__ import annotations

import copy
import hashlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from catviz.cat.inference import CATRunner, FrameMaps, process_profiles, process_runner
from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.topics import GT_TRAVERSABLE_PREFIX as GT_TRAVERSABLE
from catviz.eval.capability import (
    ConstantMap,
    DecoderCapture,
    Decomposition,
    capability_frame_metrics,
    ground_truth_pair,
)
from catviz.eval.defaults import TRACE_WIDTH_FRAC
from catviz.eval.paired_paths import (
    PlannerConfig,
    depth_width_fn,
    embodiment_metrics,
    plan_paired_paths,
)
from catviz.io.frame import Frame
from catviz.io.recordings import robot_of
from catviz.io.sync import FrameSource
from catviz.jobs.resumable import Part, inputs_key, resume
from catviz.pipeline import Pipeline, footprint_for
from catviz.profiles import RobotProfile
from catviz.scoring.metrics import FrameAverages, mean_inside, path_metrics
from catviz.scoring.positives import POSITIVE_SOURCES, load_route, paired_run, route_mask, to_square

METHODS: dict[str, str] = {
    "cat": "CAT",
    "semantic_prior": "Semantic prior only (Σ_c Ŝ_r)",
    "uniform_capability": "Uniform capability (v_r = 1)",
}
PAIR = ("wheeled", "legged")  # the embodiments of Table III and Embodiment AUROC


@dataclass
class DatasetResult:
    """Averages over one dataset (a set of recordings, or a NaviTrace folder)."""

    name: str
    positives: str  # which positive-mask source, in words
    queried: str  # the profile scored in Table II ("own" = each recording's robot)
    averages: FrameAverages = field(default_factory=FrameAverages)
    per_run: dict[str, FrameAverages] = field(default_factory=dict)
    frames: int = 0
    skipped_frames: dict[str, int] = field(default_factory=dict)  # reason -> count
    notes: list[str] = field(default_factory=list)

    def add(self, run: str, name: str, value: float) -> None:
        self.averages.add(name, value)
        self.per_run.setdefault(run, FrameAverages()).add(name, value)

    def skip(self, reason: str) -> None:
        self.skipped_frames[reason] = self.skipped_frames.get(reason, 0) + 1

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "positives": self.positives,
            "queried_profile": self.queried,
            "frames": self.frames,
            "skipped_frames": self.skipped_frames,
            "means": self.averages.means(),
            "frames_per_metric": self.averages.counts(),
            "skipped_per_metric": dict(sorted(self.averages.skipped.items())),
            "per_run": {r: a.means() for r, a in sorted(self.per_run.items())},
            "notes": self.notes,
        }


class MethodScores:
    """Each method's score maps for one frame, (N, N) float in [0, 1] per profile."""

    def __init__(self, runner: CATRunner, baselines: bool) -> None:
        self.runner = runner
        self.uniform = uniform_runner(runner) if baselines else None

    def __call__(
        self, rgb: np.ndarray, depth: np.ndarray, profiles: Sequence[str]
    ) -> dict[str, dict[str, np.ndarray]]:
        return self._scores(self.runner(rgb, depth, profiles), rgb, depth, profiles)

    def scores_and_decomposition(
        self, rgb: np.ndarray, depth: np.ndarray, profiles: Sequence[str]
    ) -> tuple[dict[str, dict[str, np.ndarray]], Decomposition]:
        """The scores and the capability decomposition of the same decoder pass
        (``profiles`` must include legged and wheeled)."""
        with DecoderCapture(self.runner.model) as cap:
            maps = self.runner(rgb, depth, profiles)
        return self._scores(maps, rgb, depth, profiles), cap.decomposition()

    def _scores(
        self, maps: FrameMaps, rgb: np.ndarray, depth: np.ndarray, profiles: Sequence[str]
    ) -> dict[str, dict[str, np.ndarray]]:
        out = {"cat": {p: (maps.traversability[p] + 1.0) / 2.0 for p in profiles}}
        if self.uniform is not None:
            out["semantic_prior"] = dict(maps.suitability)
            u = self.uniform(rgb, depth, profiles)
            out["uniform_capability"] = {p: (u.traversability[p] + 1.0) / 2.0 for p in profiles}
        return out


def uniform_runner(runner: CATRunner) -> CATRunner:
    """The same checkpoint with every profile's traversability vector set to 1."""
    model = copy.deepcopy(runner.model)
    with torch.no_grad():
        model.traversability.fill_(1.0)
    return CATRunner(model, runner.encoder, runner.segmenter, class_names=runner.class_names)


def _score_frame(
    result: DatasetResult,
    run: str,
    scores: dict[str, dict[str, np.ndarray]],
    queried: str,
    positive: np.ndarray | None,
    paths: dict[str, np.ndarray] | None,
) -> None:
    """Add one frame's Table II, Table III and Embodiment AUROC values."""
    if positive is not None:
        for method, per_profile in scores.items():
            for k, v in path_metrics(per_profile[queried], positive).items():
                result.add(run, f"t2/{method}/{k}", v)
    if paths is None:
        return
    w, g = paths["wheeled"], paths["legged"]
    legged_only = g & ~w
    for p in PAIR:
        t = scores["cat"][p]
        result.add(run, f"t3/{p}/wheeled_path", mean_inside(t, w))
        result.add(run, f"t3/{p}/legged_path", mean_inside(t, g))
        result.add(run, f"t3/{p}/legged_only", mean_inside(t, legged_only))
    for k, v in embodiment_metrics(scores, paths, "emb", PAIR).items():
        result.add(run, k, v)


def _square_depth(depth: np.ndarray, size: int) -> np.ndarray:
    """(H, W) float32 metres -> (size, size), nearest (NaN stays NaN)."""
    return cv2.resize(
        np.ascontiguousarray(depth, np.float32), (size, size), interpolation=cv2.INTER_NEAREST
    )


def _score_ground_truth(
    result: DatasetResult,
    run: str,
    frame: Frame,
    depth: np.ndarray,
    truth: dict[str, np.ndarray],
    dec: Decomposition,
    scores: dict[str, dict[str, np.ndarray]],
    camera_paths: dict[str, np.ndarray] | None,
    width_m: float,
    planner: PlannerConfig | None,
) -> None:
    """Add one frame's capability values (``cap/...``) and the Embodiment AUROC on its
    paired planned paths (``pp/...``).

    truth: both profiles' ground-truth masks in the square frame; dec: the frame's
    decomposition; width_m: the footprint width (metres) both planned paths are drawn
    with; camera_paths: this frame's own/other-route masks, when it has them, to score
    the decomposition there too (``emb/vector_only``, ``emb/prototype_only``).
    """
    n = next(iter(truth.values())).shape[0]
    pair_maps = {m: {p: per[p] for p in PAIR} for m, per in scores.items()}
    # The oracle: each profile's own ground-truth mask as its map, what a perfect
    # capability map scores here (planned paths on shared ground tie under it).
    pair_maps["ground_truth"] = {p: truth[p].astype(np.float64) for p in PAIR}
    baselines = {m: per for m, per in pair_maps.items() if m != "cat"}
    for k, v in capability_frame_metrics(dec, baselines, truth).items():
        result.add(run, k, v)
    variants = {k: v for k, v in dec.maps.items() if k != "cat"}
    if camera_paths is not None:
        for k, v in embodiment_metrics(variants, camera_paths, "emb", PAIR).items():
            result.add(run, k, v)
    fx = frame.camera.scaled_to(n, n).K[0, 0]
    widths = depth_width_fn(_square_depth(depth, n), float(fx), width_m, TRACE_WIDTH_FRAC * n)
    plan = plan_paired_paths(truth, widths, planner)
    if isinstance(plan, str):
        result.skip(f"planned paths: {plan}")
        return
    for k, v in embodiment_metrics({**pair_maps, **variants}, plan.masks, "pp", PAIR).items():
        result.add(run, k, v)
    w, g = plan.masks["wheeled"], plan.masks["legged"]
    for p, own, other in (("wheeled", w, g), ("legged", g, w)):
        result.add(run, f"pp/exclusive_share/{p}", mean_inside(own & ~other, own))


def evaluate_recordings(
    runner: CATRunner,
    recordings: Sequence[Path],
    profiles: Mapping[str, RobotProfile],
    *,
    positives: str = "trajectory",
    profile: str | None = None,
    robot: str | None = None,
    every: int = 1,
    baselines: bool = True,
    constant_map: ConstantMap | None = None,
    ground_truth: bool = True,
    planner: PlannerConfig | None = None,
    on_frame: Callable[[], None] | None = None,
    on_recording: Callable[[int], None] | None = None,
    name: str = "recordings",
    config: ReplayConfig | None = None,
    note_constant_map: bool = True,
) -> DatasetResult:
    """Table II/III, Embodiment AUROC, and on catworld frames the capability values and
    the planned-path Embodiment AUROC on ``recordings`` (see the module docstring).

    positives: "trajectory" (the robot's own buffered future path) or "gt" (catworld's
    traversable mask of the queried profile). profile: the queried profile of Table II;
    None = each recording's own robot. robot: the profile of the robot that recorded
    every recording (its footprint makes the trajectory mask); None = from catworld's
    metadata or the ``_<profile>`` name suffix. constant_map: a per-pixel prior scored
    as the ``constant_map`` method for every profile (:mod:`catviz.eval.capability`).
    ground_truth: score the capability table and the planned paths where a frame has
    both profiles' ground truth (from the same decoder pass; two searches per frame);
    planner: their planner's settings. on_frame: called after every frame;
    on_recording: called with the number of colour frames a recording will give, before
    its first (for a progress bar's total). config: the recording options (topics,
    intrinsics, ...; ``--config`` and its flags), default :class:`ReplayConfig`.
    note_constant_map: note the constant map's source (once per dataset: a fan-out notes
    it in its first recording's part only).
    """
    if robot is not None and robot not in profiles:
        raise CatvizError(f"--robot {robot!r}: not a profile ({', '.join(profiles)})")
    if positives not in ("trajectory", "gt"):
        raise CatvizError(f"--positives {positives!r}: recordings use 'trajectory' or 'gt'")
    missing = [p for p in (*PAIR, *([profile] if profile else [])) if p not in runner.profiles]
    if missing:
        raise CatvizError(
            f"checkpoint has no profile {', '.join(missing)}; it has {', '.join(runner.profiles)}"
        )
    result = DatasetResult(name, POSITIVE_SOURCES[positives], profile or "own")
    method_scores = MethodScores(runner, baselines)
    n = runner.out_size
    config = config or ReplayConfig()
    if constant_map is not None:
        if constant_map.values.shape != (n, n):
            raise CatvizError(
                f"constant map is {constant_map.values.shape}, the model frame {(n, n)}"
            )
        if note_constant_map:
            result.notes.append(f"constant map: {constant_map.source}")
    # both planned paths get the wider of the pair's safety-buffered footprints
    path_width_m = max(
        f.width_m + 2 * f.safety_buffer_m
        for f in (footprint_for(profiles[p], config) for p in PAIR)
    )
    for path in recordings:
        path = Path(path)
        probe = FrameSource(path, config, profiles[robot or next(iter(profiles))].mount)
        if robot is None:
            try:
                own_robot = robot_of(probe, path, profiles)
            except CatvizError as exc:
                raise CatvizError(f"{exc}; say which with --robot") from None
        else:
            own_robot = robot
        queried = profile or own_robot
        # the same index, now with the robot's own horizon and camera mount
        source = FrameSource(
            path, config, profiles[own_robot].mount, every=every, index=probe.index
        )
        if on_recording is not None:
            idx = probe.index
            on_recording(-(-idx.counts.get(idx.choice.rgb or "", 0) // every))
        pipe = Pipeline(config, profiles[own_robot])
        pair_path = paired_run(path, own_robot)
        other = None if pair_path is None else {"wheeled": "legged", "legged": "wheeled"}[own_robot]
        route = load_route(pair_path) if pair_path is not None else None
        if route is None:
            result.notes.append(
                f"{path.name}: no paired run of the other robot next to it;"
                " no Table III / Embodiment AUROC from this recording"
            )
        scored = sorted({*PAIR, queried})
        for frame in source:
            result.frames += 1
            depth = (
                frame.depth
                if frame.depth is not None
                else np.full((frame.height, frame.width), np.nan, np.float32)
            )
            truth = ground_truth_pair(frame.ground_truth, n) if ground_truth else None
            if ground_truth and truth is None:
                result.skip(
                    "no catworld ground truth of both wheeled and legged: no "
                    "capability table or planned paths"
                )
            dec = None
            if truth is None:
                scores = method_scores(frame.rgb, depth, scored)
            else:
                scores, dec = method_scores.scores_and_decomposition(frame.rgb, depth, scored)
            if constant_map is not None:
                scores["constant_map"] = dict.fromkeys(scored, constant_map.values)
            traj = pipe.process(frame).trajectory
            own = traj.buffered if traj is not None and traj.buffered.any() else None
            if positives == "gt":
                gt = frame.ground_truth.get(GT_TRAVERSABLE + queried)
                positive = None if gt is None else to_square(gt > 127, n)
                if gt is None:
                    result.skip(f"no {GT_TRAVERSABLE}{queried}")
            else:
                positive = None if own is None else to_square(own, n)
                if own is None:
                    result.skip("no visible future trajectory")
            paths = None
            if route is not None and own is not None and other is not None:
                seen = route_mask(
                    frame, route, footprint_for(profiles[other], config), profiles[other].horizon_m
                )
                if seen is not None and seen.any():
                    paths = {own_robot: to_square(own, n), other: to_square(seen, n)}
                else:
                    result.skip("the other robot's route is not visible")
            _score_frame(result, path.name, scores, queried, positive, paths)
            if truth is not None and dec is not None:
                _score_ground_truth(
                    result,
                    path.name,
                    frame,
                    depth,
                    truth,
                    dec,
                    scores,
                    paths,
                    path_width_m,
                    planner,
                )
            if on_frame is not None:
                on_frame()
    return result


def evaluate_navitrace(
    runner: CATRunner,
    root: Path,
    *,
    profile: str = "wheeled",
    trace_width_frac: float = TRACE_WIDTH_FRAC,
    baselines: bool = True,
    split: str | None = None,
    on_frame: Callable[[], None] | None = None,
) -> DatasetResult:
    """Table II/III and Embodiment AUROC on a NaviTrace-format folder.

    Positives are the human traces of ``profile`` drawn ``trace_width_frac`` x image
    width wide. The images have no depth: the encoder gets "no depth" (all invalid).
    """
    from catviz.eval.navitrace import load_navitrace_report, trace_mask

    samples, bad = load_navitrace_report(Path(root), split=split)
    if not samples:
        raise CatvizError(
            f"{root}: no usable NaviTrace sample ({len(bad)} skipped"
            + (f"; first: {bad[0]}" if bad else "")
            + ")"
        )
    result = DatasetResult(f"NaviTrace ({Path(root).name})", POSITIVE_SOURCES["traces"], profile)
    result.notes += [f"skipped sample: {b}" for b in bad]
    result.notes.append(
        f"traces drawn {trace_width_frac:.0%} of the image width wide; "
        "no depth (the encoder sees all-invalid depth)"
    )
    method_scores = MethodScores(runner, baselines)
    n = runner.out_size
    scored = sorted({*PAIR, profile})
    for sample in samples:
        result.frames += 1
        try:
            rgb = sample.load_image()
        except CatvizError as exc:  # a damaged, oversized or mis-sized image: that sample
            result.skip(str(exc).split(": ", 1)[-1][:80])
            result.notes.append(f"skipped sample: {exc}")
            continue
        h, w = rgb.shape[:2]
        inside = [
            bool(((pts >= 0) & (pts < (w, h))).all(axis=1).any())
            for lines in sample.traces.values()
            for pts in lines
        ]
        if not any(inside):
            result.skip("every trace lies outside the image")
            result.notes.append(
                f"skipped sample: {sample.sample_id!r}: no trace point inside its {w}x{h} image"
            )
            continue

        width_px = max(1.0, trace_width_frac * w)
        masks = {
            p: to_square(trace_mask(lines, (h, w), width_px), n)
            for p, lines in sample.traces.items()
            if len(lines)
        }
        scores = method_scores(rgb, np.full((h, w), np.nan, np.float32), scored)
        positive = masks.get(profile)
        if positive is None:
            result.skip(f"no {profile} trace")
        paths = {p: masks[p] for p in PAIR} if all(p in masks for p in PAIR) else None
        if paths is None:
            result.skip("not both wheeled and legged traces")
        _score_frame(result, sample.sample_id, scores, profile, positive, paths)
        if on_frame is not None:
            on_frame()
    return result


def merge_results(parts: Sequence[DatasetResult]) -> DatasetResult:
    """One dataset from per-recording parts, in their order: the per-frame values, counts,
    skips and notes laid end to end, exactly as one call over all the recordings would
    have gathered them (so its tables are the same, byte for byte)."""
    first = parts[0]
    out = DatasetResult(first.name, first.positives, first.queried)
    for part in parts:
        for k, v in part.averages.values.items():
            out.averages.values.setdefault(k, []).extend(v)
        for k, n in part.averages.skipped.items():
            out.averages.skipped[k] = out.averages.skipped.get(k, 0) + n
        for run, avg in part.per_run.items():
            mine = out.per_run.setdefault(run, FrameAverages())
            for k, v in avg.values.items():
                mine.values.setdefault(k, []).extend(v)
            for k, n in avg.skipped.items():
                mine.skipped[k] = mine.skipped.get(k, 0) + n
        out.frames += part.frames
        for reason, n in part.skipped_frames.items():
            out.skipped_frames[reason] = out.skipped_frames.get(reason, 0) + n
        out.notes.extend(part.notes)
    return out


@dataclass(frozen=True)
class EvalJob:
    """One recording's share of ``catviz eval``, as a picklable job for the fan-out: the
    checkpoint is loaded where the job runs (once per process)."""

    checkpoint: Path
    dtype: str
    profiles_file: Path | None
    recording: Path
    options: dict[str, Any]  # evaluate_recordings' keyword arguments
    first: bool  # the dataset's first recording (notes the constant map)
    # torch's intra-op threads: float sums depend on how work is split between threads,
    # so every job uses the driver's count and the maps are the same in any worker
    threads: int
    # where the finished result is kept (a part of ``--out``, :mod:`catviz.jobs.resumable`):
    # a rerun of an interrupted eval takes it instead of evaluating the recording again;
    # None: not kept
    part: Part | None = None


def evaluate_job(
    job: EvalJob,
    on_frame: Callable[[], None] | None = None,
    on_recording: Callable[[int], None] | None = None,
) -> DatasetResult:
    """:func:`evaluate_recordings` on the job's one recording: the same code path in
    this process and in a Ray worker."""
    torch.set_num_threads(job.threads)
    runner = process_runner(job.checkpoint, job.dtype, job.profiles_file)
    profiles = process_profiles(job.profiles_file)
    result = evaluate_recordings(
        runner,
        [job.recording],
        profiles,
        on_frame=on_frame,
        on_recording=on_recording,
        note_constant_map=job.first,
        **job.options,
    )
    if job.part is not None:
        job.part.finish(result_to_dict(result))
    return result


# ----------------------------------------------------------------------- resumable parts


def job_key(job: EvalJob) -> str:
    """:func:`catviz.jobs.resumable.inputs_key` of an eval job: the checkpoint's files, the
    profiles file, the recording, its options (the constant map by its values), dtype,
    thread count and whether it is the dataset's first."""
    from catviz.profiles import DEFAULT_PROFILES_PATH

    options = dict(job.options)
    cmap = options.pop("constant_map", None)
    cmap_sha = (
        None
        if cmap is None
        else hashlib.sha256(np.ascontiguousarray(cmap.values, np.float64).tobytes()).hexdigest()
    )
    return inputs_key(
        read=[Path(job.checkpoint), job.profiles_file or DEFAULT_PROFILES_PATH],
        stamped=[Path(job.recording)],
        options=(
            sorted(options.items(), key=lambda kv: kv[0]),
            cmap_sha,
            None if cmap is None else cmap.source,
            job.dtype,
            job.threads,
            job.first,
        ),
    )


def with_part(job: EvalJob, folder: Path, name: str) -> EvalJob:
    """``job`` kept as the part ``name`` of the job folder ``folder`` (``--out``)."""
    return replace(job, part=Part(folder, name, job_key(job)))


def result_to_dict(result: DatasetResult) -> dict[str, Any]:
    """One recording's result (per-frame values, not means) as JSON, for a resumed run."""
    return {
        "name": result.name,
        "positives": result.positives,
        "queried": result.queried,
        "values": result.averages.values,
        "skipped": result.averages.skipped,
        "per_run": {r: [a.values, a.skipped] for r, a in result.per_run.items()},
        "frames": result.frames,
        "skipped_frames": result.skipped_frames,
        "notes": result.notes,
    }


def result_from_dict(r: dict[str, Any]) -> DatasetResult | None:
    """:func:`result_to_dict` read back; None when it is not one (evaluated again)."""
    try:
        out = DatasetResult(r["name"], r["positives"], r["queried"])
        out.averages = FrameAverages(r["values"], r["skipped"])
        out.per_run = {run: FrameAverages(v, k) for run, (v, k) in r["per_run"].items()}
        out.frames = int(r["frames"])
        out.skipped_frames = dict(r["skipped_frames"])
        out.notes = list(r["notes"])
        return out
    except (ValueError, KeyError, TypeError):
        return None


def kept_results(jobs: Sequence[EvalJob]) -> tuple[dict[int, DatasetResult], list[int]]:
    """The jobs' kept results (index -> result) and the indices still to evaluate."""
    kept_payloads, _ = resume([j.part for j in jobs])
    kept = {
        i: r for i, payload in kept_payloads.items() if (r := result_from_dict(payload)) is not None
    }
    return kept, [i for i in range(len(jobs)) if i not in kept]


def timed(fn: Callable[..., DatasetResult], *args: Any, **kwargs: Any) -> DatasetResult:
    """``fn(*args, **kwargs)`` with its wall time noted in the result."""
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    result.notes.append(f"evaluated {result.frames} frames in {time.perf_counter() - t0:.0f} s")
    return result
