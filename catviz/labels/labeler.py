"""The labelling loop: frames in time order → mask, health and a stored record per frame.

Per frame (colour image) of the recording:

1. project the trajectory (:class:`catviz.pipeline.Pipeline`) and make the seeds
   (:func:`catviz.labels.seeds.make_seeds`);
2. with a non-empty previous mask: carry it onto this frame with dense optical flow
   (:func:`catviz.labels.propagate.propagate`), let the backend track and refine it
   (provenance ``propagated``), and judge the result (:mod:`catviz.labels.health`):
   confidence and temporal IoU against the thresholds;
3. without one, or when step 2 flagged the frame: a fresh proposal from this frame's
   trajectory (provenance ``proposed``). A flagged frame keeps the health numbers and
   the reason that flagged it, so the record says why it was re-proposed;
4. store the masks and the record (:class:`catviz.labels.storage.LabelStore`).

A label is carried by optical flow alone (no trajectory seeds in view: the robot turned
away from its path, or the recording ends before its future does) for at most
``max_seedless_s`` seconds; after that the frame is left *unlabelled* (an empty mask,
which training skips) until the trajectory is back. Nothing checks such a label (no seed
re-anchors it and its temporal IoU is 1 by construction), so the carry is bounded; on the
catworld training runs carried labels stayed as precise as seeded ones for 2 s
(``catviz/labels/README.md``, "Health"). Unlabelled frames are counted in the summary,
not flagged: there is no trajectory to check a label against.

Frames already stored are skipped on a rerun (resume); frames with a human mask are
never recomputed, and their human mask is what the next frame propagates from. The
summary counts every frame of the range, resumed ones included: ``flagged`` is the
frames still waiting for a human.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.io.frame import Frame
from catviz.io.sync import FrameSource
from catviz.labels.health import (
    Health,
    HealthThresholds,
    add_support,
    assess,
    default_thresholds,
    reason_kinds,
    temporal_iou,
    trajectory_support,
)
from catviz.labels.interface import LabelBackend, LabelInput
from catviz.labels.propagate import propagate, to_gray
from catviz.labels.seeds import SeedParams, Seeds, make_seeds
from catviz.labels.storage import LabelRecord, LabelStore, folder_lock, stamp_name
from catviz.pipeline import Pipeline
from catviz.profiles import RobotProfile

# Seconds a label may be carried by flow without trajectory seeds before the frame is
# left unlabelled; chosen on the catworld training runs (catviz/labels/README.md "Health").
DEFAULT_MAX_SEEDLESS_S = 2.0


@dataclass
class LabelSummary:
    """What a run did, for the end-of-run summary. Counts are frames of the selected
    range; ``flagged``, ``reasons`` and ``unlabelled`` include frames stored by an
    earlier run (a resumed run reports what is still waiting for review)."""

    folder: Path
    frames: int = 0  # frames seen in the selected range
    computed: int = 0  # labelled in this run
    resumed: int = 0  # already stored, kept
    human: int = 0  # human masks kept
    flagged: int = 0  # flagged and not yet refined by a human (computed or resumed)
    flagged_now: int = 0  # of those, labelled in this run
    reasons: Counter = field(default_factory=Counter)  # flagged frames per check that failed
    unlabelled: int = 0  # empty label: no trajectory seeds and nothing (left) to carry
    proposed: int = 0  # fresh proposals among the computed frames
    skipped: Counter = field(default_factory=Counter)  # frames the reader skipped, by reason
    seconds: float = 0.0

    def to_dict(self) -> dict:
        """The counts as JSON (what a finished part is kept with)."""
        return {
            **{k: v for k, v in asdict(self).items() if k not in ("folder", "reasons", "skipped")},
            "reasons": dict(self.reasons),
            "skipped": dict(self.skipped),
        }

    @classmethod
    def kept(cls, folder: Path, d: dict) -> LabelSummary:
        """The summary of a finished run read back (:meth:`to_dict`) as this run's: every
        frame it labelled is now resumed, nothing computed, nothing flagged anew."""
        s = cls(folder, **{k: v for k, v in d.items() if k not in ("reasons", "skipped")})
        s.reasons, s.skipped = Counter(d["reasons"]), Counter(d["skipped"])
        s.resumed, s.computed, s.proposed, s.flagged_now = s.resumed + s.computed, 0, 0, 0
        s.seconds = 0.0
        return s


def _manifest(
    recording: Path,
    profile: RobotProfile,
    backend: LabelBackend,
    thresholds: HealthThresholds,
    seeds: SeedParams,
    max_seedless_s: float,
) -> dict:
    return {
        "recording": Path(recording).name,
        "recording_path": str(Path(recording).resolve()),
        "profile": profile.name,
        "backend": backend.name,
        "thresholds": asdict(thresholds),
        "max_seedless_s": max_seedless_s,
        "seeds": asdict(seeds),
        "format": 1,
    }


def _check_manifest(store: LabelStore, new: dict, redo: bool) -> None:
    old = store.manifest()
    if old is None:
        return
    if old.get("recording") != new["recording"]:
        raise CatvizError(
            f"{store.folder}: holds labels of {old.get('recording')!r}, not "
            f"{new['recording']!r}; pick another --out"
        )
    if old.get("profile") not in (None, new["profile"]) and store.records:
        # A mask says where one robot may drive: another robot's masks (a human's too,
        # which --redo keeps) are not its labels, so they are never relabelled as such.
        raise CatvizError(
            f"{store.folder}: holds labels for --profile {old.get('profile')}, not "
            f"{new['profile']}; pick another --out for {new['profile']}"
        )
    if old.get("backend") != new["backend"] and not redo and store.records:
        raise CatvizError(
            f"{store.folder}: was labelled with --backend {old.get('backend')}; pass --redo to "
            "relabel the machine-made frames (human masks are kept) or pick another --out"
        )


def label_recording(
    recording: Path,
    out: Path,
    backend: LabelBackend,
    config: ReplayConfig | None = None,
    profile: RobotProfile | None = None,
    thresholds: HealthThresholds | None = None,
    seed_params: SeedParams | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    every: int = 1,
    redo: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    frame_hook: Callable[[Frame], Frame] | None = None,
    max_seedless_s: float = DEFAULT_MAX_SEEDLESS_S,
) -> LabelSummary:
    """Label ``recording`` into the folder ``out``; see the module docstring.

    ``thresholds``: None takes the backend's defaults (:func:`default_thresholds`).
    ``start_s``/``end_s``: seconds from the bag's first message; ``every``: keep every
    N-th colour image. ``redo``: recompute stored machine-made frames (never human ones).
    ``progress(done, total)`` is called after each frame (total may be None).
    ``frame_hook`` may replace a frame before labelling (tests inject failures with it).
    ``max_seedless_s``: seconds (of the recording's stamps) a label is carried without
    trajectory seeds before frames are left unlabelled.
    The folder is locked for the whole run (:func:`catviz.labels.storage.folder_lock`).
    """
    if Path(out).exists() and not Path(out).is_dir():
        raise CatvizError(f"{out}: exists and is not a folder; pick another --out")
    with folder_lock(out, "catviz label"):
        return _label_recording(
            recording,
            out,
            backend,
            config,
            profile,
            thresholds or default_thresholds(backend.name),
            seed_params,
            start_s,
            end_s,
            every,
            redo,
            progress,
            frame_hook,
            max_seedless_s,
        )


def _label_recording(
    recording: Path,
    out: Path,
    backend: LabelBackend,
    config: ReplayConfig | None,
    profile: RobotProfile | None,
    thresholds: HealthThresholds,
    seed_params: SeedParams | None,
    start_s: float | None,
    end_s: float | None,
    every: int,
    redo: bool,
    progress: Callable[[int, int | None], None] | None,
    frame_hook: Callable[[Frame], Frame] | None,
    max_seedless_s: float,
) -> LabelSummary:
    from catviz.profiles import get_profile

    config = config or ReplayConfig()
    profile = profile or get_profile(config.profile)
    seed_params = seed_params or SeedParams()
    t0 = time.perf_counter()
    source = FrameSource(Path(recording), config, profile.mount, start_s, end_s, every)
    store = LabelStore(out)
    manifest = _manifest(recording, profile, backend, thresholds, seed_params, max_seedless_s)
    _check_manifest(store, manifest, redo)
    store.write_manifest(manifest)
    pipeline = Pipeline(config, profile)
    summary = LabelSummary(folder=store.folder)
    n_rgb = source.index.counts.get(source.index.choice.rgb)
    total = None if n_rgb is None else -(-n_rgb // every)

    prev_gray: np.ndarray | None = None
    prev_mask: np.ndarray | None = None
    pending: tuple[LabelInput, np.ndarray] | None = None  # stored mask to restart from
    last_anchor_ns: int | None = None  # stamp of the last frame with seeds or a human mask
    seen: list[int] = []  # stamps of this range, for the summary
    for frame in source:
        if frame_hook is not None:
            frame = frame_hook(frame)
        summary.frames += 1
        stamp = frame.stamp_ns
        seen.append(stamp)
        keep_human = store.is_human(stamp)
        if keep_human or (store.is_done(stamp) and not redo):
            # Resume: the stored mask (a human's first) is the state to go on from.
            mask = store.mask_of(stamp)
            if keep_human:
                summary.human += 1
            else:
                summary.resumed += 1
            if keep_human or store.records[stamp].seed_px > 0:
                last_anchor_ns = stamp
            prev_gray, prev_mask = to_gray(frame.rgb), mask
            empty = np.zeros_like(mask)
            no_seeds = Seeds(empty, empty, np.zeros((0, 2), np.float32))
            pending = (LabelInput(frame.index, stamp, frame.rgb, frame.depth, no_seeds), mask)
        else:
            result = pipeline.process(frame)
            seeds = make_seeds(result, seed_params)
            if seeds.has_foreground:
                last_anchor_ns = stamp
            inp = LabelInput(frame.index, stamp, frame.rgb, frame.depth, seeds)
            gray = to_gray(frame.rgb)
            propagated = None
            # Optical flow needs two images of one size: after the camera's size changes
            # the mask is proposed afresh (the reason says so) instead of carried over.
            resized = prev_gray is not None and prev_gray.shape != gray.shape
            if (
                prev_mask is not None
                and prev_mask.any()
                and not resized
                and _may_carry(stamp, last_anchor_ns, max_seedless_s)
            ):
                if pending is not None:
                    backend.restart_from(*pending)
                    pending = None
                if prev_gray is None:  # set with prev_mask
                    raise CatvizError(f"frame {frame.index}: a previous mask without its image")
                prop = propagate(prev_gray, gray, prev_mask)
                step = backend.track(inp, prop)
                health = assess(step.confidence, temporal_iou(prop.mask, step.mask), thresholds)
                provenance = "propagated"
                propagated = prop.mask
                if health.flagged:
                    fresh = backend.propose(inp)
                    step.mask, step.info = fresh.mask, {**step.info, **fresh.info}
                    provenance = "proposed"
            else:
                # First frame, after an empty label, or carried too long without seeds:
                # start afresh (an empty mask when this frame has no seeds either).
                step = backend.propose(inp)
                pending = None
                why = None
                if resized:
                    assert prev_gray is not None
                    why = f"image size changed ({prev_gray.shape[1]}x{prev_gray.shape[0]} before)"
                health = Health(step.confidence, None, False, why)
                provenance = "proposed"
            support = trajectory_support(seeds.foreground, step.mask)
            health = add_support(health, support, thresholds)
            name = stamp_name(stamp)
            rec = LabelRecord(
                stamp_ns=stamp,
                frame=frame.index,
                backend=backend.name,
                provenance=provenance,
                confidence=_round(health.confidence),
                iou=_round(health.iou),
                support=_round(support),
                flagged=health.flagged,
                reason=health.reason,
                mask=f"masks/{name}.png",
                proposal=f"masks/{name}.png",
                propagated=None if propagated is None else f"propagated/{name}.png",
                seed_px=int(seeds.foreground.sum()),
                width=frame.width,
                height=frame.height,
                info=step.info,
            )
            store.put(rec, mask=step.mask, propagated=propagated)
            summary.computed += 1
            summary.flagged_now += int(health.flagged)
            summary.proposed += int(provenance == "proposed")
            prev_gray, prev_mask = gray, step.mask
            mask = step.mask
        summary.unlabelled += int(not mask.any())
        if progress is not None:
            progress(summary.frames, total)
    store.compact()
    for stamp in seen:
        rec = store.records[stamp]
        if rec.flagged and rec.provenance != "human":
            summary.flagged += 1
            summary.reasons.update(reason_kinds(rec.reason))
    summary.skipped = Counter(source.stats.skipped)
    summary.seconds = time.perf_counter() - t0
    return summary


def _may_carry(stamp_ns: int, last_anchor_ns: int | None, max_seedless_s: float) -> bool:
    """A label may still be carried by flow: the last frame with trajectory seeds (or a
    human mask) is at most ``max_seedless_s`` seconds before this one."""
    return last_anchor_ns is not None and (stamp_ns - last_anchor_ns) <= max_seedless_s * 1e9


def _round(x: float | None) -> float | None:
    return None if x is None else round(float(x), 4)
