"""Label quality and health-check quality on the held-out catworld runs (classic backend).

For each run of ``catviz.synth.TEST_SPLIT`` (labelled with the profile of the run's own
robot), every frame's label mask is compared with the recording's ground-truth
traversable mask of that robot (``/gt/traversable/<robot>``):

- label IoU against GT per frame (mean, median, share of frames below 0.5);
- recall of failures: the share of frames *flagged* by the health check among the frames
  whose label IoU against GT is below 0.5;
- false alarms: the share of frames flagged among the frames with IoU >= 0.5.

The health thresholds are the defaults of :mod:`catviz.labels.health` (chosen on
training runs). The last line repeats the totals over frames that have trajectory seeds
only (frames without get an empty label, flagged as such).

Run: ``python benchmarks/labels.py [--every N] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from catviz.config import ReplayConfig
from catviz.io.sync import FrameSource
from catviz.labels.backends import ClassicBackend
from catviz.labels.health import HealthThresholds, mask_iou
from catviz.labels.labeler import label_recording
from catviz.labels.storage import load_labels
from catviz.profiles import get_profile
from catviz.synth import BUNDLED_RUNS, TEST_SPLIT

FAIL_IOU = 0.5


def evaluate(run_name: str, out: Path, every: int) -> list[tuple[float, bool, bool]]:
    """(label IoU vs GT, flagged, has trajectory seeds) per frame of one run."""
    run = next(r for r in BUNDLED_RUNS if r.name == run_name)
    profile = get_profile(run.robot)
    config = ReplayConfig(profile=run.robot)
    t0 = time.perf_counter()
    s = label_recording(
        run.path, out, ClassicBackend(), config, profile, HealthThresholds(), every=every, redo=True
    )
    dt = time.perf_counter() - t0
    labels = load_labels(out)
    rows = []
    gt_topic = f"/gt/traversable/{run.robot}"
    for frame in FrameSource(run.path, config, profile, every=every):
        lab = labels.get(frame.stamp_ns)
        if lab is None or gt_topic not in frame.ground_truth:
            continue
        rows.append(
            (
                mask_iou(lab.mask, frame.ground_truth[gt_topic] > 0),
                lab.flagged,
                lab.record.seed_px > 0,
            )
        )
    print(
        f"{run_name}: {s.computed} frames labelled in {dt:.1f} s "
        f"({1e3 * dt / max(s.computed, 1):.0f} ms/frame), {s.flagged} flagged"
    )
    return rows


def summarise(name: str, rows: list[tuple[float, bool, bool]]) -> None:
    iou = np.array([r[0] for r in rows])
    flag = np.array([r[1] for r in rows])
    bad = iou < FAIL_IOU
    recall = flag[bad].mean() if bad.any() else float("nan")
    false_alarm = flag[~bad].mean() if (~bad).any() else float("nan")
    print(
        f"  {name:24s} frames {len(rows):4d}  label IoU vs GT mean {iou.mean():.3f} "
        f"median {np.median(iou):.3f}  IoU<{FAIL_IOU}: {bad.sum():3d} ({bad.mean():.1%})  "
        f"flagged {flag.sum():3d}  recall of failures {recall:.1%} ({flag[bad].sum()}/"
        f"{bad.sum()})  false alarms {false_alarm:.1%} ({flag[~bad].sum()}/{(~bad).sum()})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=1, help="keep every N-th frame")
    ap.add_argument("--out", type=Path, default=None, help="keep the labels here")
    args = ap.parse_args()
    t = HealthThresholds()
    print(
        f"classic backend, thresholds: min_confidence {t.min_confidence}, "
        f"min_iou {t.min_iou}; failure = label IoU vs GT < {FAIL_IOU}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        per_run = {name: evaluate(name, root / name, args.every) for name in TEST_SPLIT}
    for name, rows in per_run.items():
        summarise(name, rows)
    every_row = [r for rows in per_run.values() for r in rows]
    summarise("all held-out", every_row)
    # Frames without any visible trajectory get an empty label and are flagged for that
    # alone; without them the recall measures the health check proper.
    summarise("all, with seeds only", [r for r in every_row if r[2]])


if __name__ == "__main__":
    main()
