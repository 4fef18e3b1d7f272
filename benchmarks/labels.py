"""Label health: does a flag mean the label is wrong? Catworld runs against ground truth,
and the share a real street recording gets flagged (classic backend, default thresholds).

Every catworld run is labelled with the profile of its own robot, and each frame's stored
label (the mask training would use) is compared with the recording's ground-truth
traversable mask of that robot (``/gt/traversable/<robot>``). Per run and pooled:

- **flagged**: frames flagged for review, as a share of all frames;
- **unlabelled**: frames left with an empty label (no trajectory in view and nothing, or
  nothing recent, to carry; training skips them). They are no label, not a wrong one, so
  the IoU columns leave them out;
- **IoU flagged / unflagged**: mean label IoU against the ground truth of the labelled
  frames that were / were not flagged, and their **gap** (unflagged minus flagged; the
  target is at least 0.15 with at most 30 % of frames flagged);
- **caught**: of the labelled frames with IoU < 0.5, the share flagged;
- **IoU all**: mean IoU over every frame with ground truth, an empty label scored as
  what it is against it (0 where the robot could drive): a change that leaves frames
  unlabelled cannot look better here by dropping them from the IoU columns.

Default runs: the held-out ones (``catviz.catalog.TEST_SPLIT`` and the v2 test-split pair
``DEMO_PAIR``); ``--train`` takes the bundled training runs instead (the defaults were
chosen on training runs), ``--split-dir`` adds every run of a ``catviz synth --split``
folder. The real bag (``--real``, default ``../shared/real-train/kitti-street`` beside
the checkout) has no ground truth: it is labelled with the ``car`` profile (1.6 m; built
from the issue's numbers if ``model/profiles.toml`` has none) and its flagged share is
printed with the reasons counted.

Catworld renders at 10 Hz and the real bag at 5 Hz, so ``--every 2`` (catworld) with
``--real-every 1`` (the default) labels both at 5 Hz.

Run: ``python benchmarks/labels.py [--train] [--split-dir DIR] [--every N] [--real-every N]
[--jobs N] [--real PATH | --no-real] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from catviz.catalog import BUNDLED_RUNS, DEMO_PAIR, RECORDINGS_DIR, TEST_SPLIT
from catviz.config import ReplayConfig
from catviz.core.assets import REPO_ROOT
from catviz.io.sync import FrameSource
from catviz.labels.backends import ClassicBackend
from catviz.labels.health import default_thresholds, reason_kinds
from catviz.labels.labeler import DEFAULT_MAX_SEEDLESS_S, label_recording
from catviz.labels.storage import load_labels
from catviz.profiles import RobotProfile, load_profiles
from catviz.scoring.overlap import mask_iou

FAIL_IOU = 0.5  # a label below this IoU against the ground truth is a failure
REAL_BAG = REPO_ROOT.parent / "shared" / "real-train" / "kitti-street"
# The car: what the lead's `car` profile in model/profiles.toml holds.
CAR = {"footprint_width_m": 1.6, "horizon_s": 6.0, "horizon_m": 30.0, "safety_buffer_m": 0.2}


@dataclass
class RunResult:
    """One labelled run: per frame (label IoU vs GT or None without GT, flagged, empty)."""

    name: str
    iou: list[float | None] = field(default_factory=list)
    flagged: list[bool] = field(default_factory=list)
    empty: list[bool] = field(default_factory=list)
    event: list[str] = field(default_factory=list)  # catworld event at the frame, or "none"
    reasons: Counter = field(default_factory=Counter)
    seconds: float = 0.0


def car_profile() -> RobotProfile:
    """``car`` from model/profiles.toml, or the wheeled profile with the car's numbers."""
    profiles = load_profiles()
    if "car" in profiles:
        return profiles["car"]
    return replace(profiles["wheeled"], name="car", **CAR)


def robot_of(run: Path) -> str:
    """``<scene>_<robot>`` -> robot."""
    return run.name.rsplit("_", 1)[-1]


def label_run(run: Path, profile: RobotProfile, out: Path, every: int) -> RunResult:
    """Label ``run`` into ``out`` with the defaults and score every frame."""
    config = ReplayConfig(profile=profile.name)
    t0 = time.perf_counter()
    label_recording(run, out, ClassicBackend(), config, profile, every=every, redo=True)
    res = RunResult(run.name, seconds=time.perf_counter() - t0)
    labels = load_labels(out)
    gt_topic = f"/gt/traversable/{profile.name}"
    source = FrameSource(run, config, profile, every=every)
    events = (source.index.metadata or {}).get("events", [])
    for frame in source:
        lab = labels[frame.stamp_ns]
        mask = lab.mask
        gt = frame.ground_truth.get(gt_topic)
        res.iou.append(None if gt is None else mask_iou(mask, gt > 0, empty=1.0))
        res.flagged.append(lab.flagged)
        res.empty.append(not mask.any())
        res.reasons.update(reason_kinds(lab.reason))
        res.event.append(event_at(events, frame.stamp_ns))
    return res


def event_at(events: list[dict], stamp_ns: int) -> str:
    """The kind of the catworld event (``/catworld/metadata``) running at ``stamp_ns``."""
    kinds = [e["kind"] for e in events if e["start_ns"] <= stamp_ns <= e["end_ns"]]
    return kinds[0] if kinds else "none"


def by_event(results: Sequence[RunResult]) -> list[RunResult]:
    """The frames of ``results`` regrouped by catworld event kind (one result per kind)."""
    groups: dict[str, RunResult] = {}
    for r in results:
        for i, kind in enumerate(r.event):
            g = groups.setdefault(kind, RunResult(f"event: {kind}"))
            g.iou.append(r.iou[i])
            g.flagged.append(r.flagged[i])
            g.empty.append(r.empty[i])
    return [groups[k] for k in sorted(groups)]


def _job(args: tuple[Path, str, Path, int]) -> RunResult:
    run, robot, out, every = args
    profile = car_profile() if robot == "car" else load_profiles()[robot]
    return label_run(run, profile, out, every)


def row(name: str, results: Sequence[RunResult]) -> str:
    """One table line over the frames of ``results``."""
    flagged = np.array([f for r in results for f in r.flagged], bool)
    empty = np.array([e for r in results for e in r.empty], bool)
    iou = np.array([np.nan if i is None else i for r in results for i in r.iou], float)
    n = len(flagged)
    seconds = sum(r.seconds for r in results)
    ms = f"{1e3 * seconds / max(n, 1):7.0f}" if seconds else ""
    head = f"{name:34s} {n:6d} {empty.sum():5d} {flagged.sum():5d} {flagged.mean():6.1%}"
    labelled = ~empty & np.isfinite(iou)
    if not labelled.any():  # no ground truth (a real recording)
        return f"{head} {'':6s} {'':6s} {'':6s} {'':>8s} {'':7s} {ms}"
    fl, un = labelled & flagged, labelled & ~flagged
    m_fl = iou[fl].mean() if fl.any() else float("nan")
    m_un = iou[un].mean() if un.any() else float("nan")
    bad = labelled & (iou < FAIL_IOU)
    caught = f"{flagged[bad].sum()}/{bad.sum()}"
    m_all = iou[np.isfinite(iou)].mean()
    return f"{head} {m_fl:6.3f} {m_un:6.3f} {m_un - m_fl:+6.3f} {caught:>8s} {m_all:7.3f} {ms}"


HEADER = (
    f"{'run':34s} {'frames':>6s} {'unlab':>5s} {'flag':>5s} {'share':>6s} "
    f"{'IoU fl':>6s} {'IoU un':>6s} {'gap':>6s} {'caught':>8s} {'IoU all':>7s} {'ms/frm':>7s}"
)


def catworld_runs(train: bool, split_dirs: Sequence[Path]) -> list[Path]:
    """The bundled held-out (or training) runs, then every run of each split folder."""
    if train:
        runs = [r.path for r in BUNDLED_RUNS if r.split == "train"]
    else:
        runs = [RECORDINGS_DIR / n for n in (*TEST_SPLIT, *DEMO_PAIR)]
    for d in split_dirs:
        found = sorted(p.parent for p in Path(d).glob("*/metadata.yaml"))
        runs += [p for p in found if p.name not in {r.name for r in runs}]
    return runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", action="store_true", help="bundled training runs, not held-out")
    ap.add_argument(
        "--split-dir", type=Path, action="append", default=[], help="add a synth --split folder"
    )
    ap.add_argument("--every", type=int, default=1, help="keep every N-th catworld frame")
    ap.add_argument(
        "--real-every", type=int, default=1, help="keep every N-th real frame (it is 5 Hz)"
    )
    ap.add_argument("--jobs", type=int, default=1, help="runs labelled in parallel")
    ap.add_argument("--real", type=Path, default=REAL_BAG, help="real recording (car profile)")
    ap.add_argument("--no-real", action="store_true", help="skip the real recording")
    ap.add_argument("--out", type=Path, default=None, help="keep the labels here")
    args = ap.parse_args()
    t = default_thresholds("classic")
    car = car_profile()
    runs = catworld_runs(args.train, args.split_dir)
    real = None if args.no_real or not args.real.exists() else args.real
    print(
        f"classic backend, defaults: min_confidence {t.min_confidence}, min_iou {t.min_iou}, "
        f"min_support {t.min_support}, max_seedless {DEFAULT_MAX_SEEDLESS_S} s; every "
        f"{args.every} (real: {args.real_every}); failure = label IoU vs GT < {FAIL_IOU}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        jobs = [(r, robot_of(r), root / r.name, args.every) for r in runs]
        if real is not None:
            jobs.append((real, "car", root / real.name, args.real_every))
        with ProcessPoolExecutor(args.jobs) as pool:
            results = list(pool.map(_job, jobs))
    cat, real_res = (results[:-1], results[-1]) if real is not None else (results, None)
    print(HEADER)
    for r in cat:
        print(row(r.name, [r]))
    print(row(f"pooled ({len(cat)} runs)", cat))
    for group in by_event(cat):
        print(row(group.name, [group]))
    pooled = sum((r.reasons for r in cat), Counter())
    print("catworld reasons: " + (", ".join(f"{k} {n}" for k, n in pooled.most_common()) or "-"))
    if real_res is None:
        print("real recording: skipped (--no-real, or not found: pass --real PATH)")
        return
    print(row(f"{real_res.name} ({car.name}, {car.footprint_width_m:g} m)", [real_res]))
    reasons = ", ".join(f"{k} {n}" for k, n in real_res.reasons.most_common()) or "-"
    print(f"{real_res.name} reasons: {reasons}")


if __name__ == "__main__":
    main()
