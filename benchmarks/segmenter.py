"""Terrain segmenter recall per class on the held-out catworld runs, per checkpoint.

For every frame of ``catviz.catalog.TEST_SPLIT`` (every ``--every``-th), the checkpoint's
segmenter (through :class:`catviz.cat.inference.CATRunner`, exactly as replay runs it)
gives S at 224 x 224; its arg-max is compared with ``/gt/semantic`` resized (nearest) to
the same square frame, on terrain pixels (sky and person are not prompts). Printed per
checkpoint: pixel accuracy, mIoU over the classes present, and the recall of each class
present, with the gate of the capability issue (recall >= 0.7 on stairs, mud, rocks and
gravel) marked.

Run: ``python benchmarks/segmenter.py [CKPT ...] [--recordings DIR] [--every N] [--json OUT]``
(default: ``model/cat-lite`` on the bundled held-out runs; ``--recordings`` takes another
folder, e.g. the catworld v2 test split of ``catviz synth --split test``). Pass two
checkpoints to compare them in one table.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

from catviz.cat.inference import CATRunner
from catviz.catalog import BUNDLED_RUNS
from catviz.config import ReplayConfig
from catviz.core.terrain import NUM_TERRAIN_CLASSES, TERRAIN_NAMES
from catviz.core.topics import GT_SEMANTIC_TOPIC as GT_SEMANTIC
from catviz.io.recordings import find_recordings
from catviz.io.sync import FrameSource
from catviz.profiles import get_profile
from catviz.train.pretrain import confusion_summary

GATED = ("stairs", "mud", "rocks", "gravel")
GATE = 0.7


def test_runs(recordings: Path | None) -> list[tuple[Path, str]]:
    """(recording, robot) of the bundled held-out runs, or of every run in ``recordings``."""
    if recordings is None:
        return [(r.path, r.robot) for r in BUNDLED_RUNS if r.split == "test"]
    runs = find_recordings(recordings, allow_test=True)
    return [(p, p.name.rsplit("_", 1)[-1]) for p in runs]


def confusion(checkpoint: Path, runs: list[tuple[Path, str]], every: int) -> np.ndarray:
    """(C, C) counts, rows = GT class, columns = predicted class, over ``runs``."""
    runner = CATRunner.from_checkpoint(checkpoint)
    conf = np.zeros((NUM_TERRAIN_CLASSES, NUM_TERRAIN_CLASSES), np.int64)
    for path, robot in runs:
        for frame in FrameSource(path, ReplayConfig(), get_profile(robot), every=every):
            gt = frame.ground_truth.get(GT_SEMANTIC)
            if gt is None:
                continue
            depth = (
                frame.depth
                if frame.depth is not None
                else np.full((frame.height, frame.width), np.nan, np.float32)
            )
            pred = runner(frame.rgb, depth, []).semantic.argmax(-1)
            size = pred.shape[0]
            gt = cv2.resize(gt, (size, size), interpolation=cv2.INTER_NEAREST).astype(np.int64)
            valid = gt < NUM_TERRAIN_CLASSES
            conf += np.bincount(
                gt[valid] * NUM_TERRAIN_CLASSES + pred[valid], minlength=NUM_TERRAIN_CLASSES**2
            ).reshape(conf.shape)
    return conf


def summary(conf: np.ndarray) -> dict[str, object]:
    """The training code's confusion summary, only the classes present, plus counts."""
    out = confusion_summary(conf)
    gt = conf.sum(1)
    out["recall"] = {k: v for k, v in out["recall"].items() if not math.isnan(v)}
    out["gt_pixels"] = {TERRAIN_NAMES[c]: int(gt[c]) for c in range(len(gt)) if gt[c]}
    out["confusion"] = conf.tolist()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="*", type=Path, default=[Path("model/cat-lite")])
    ap.add_argument(
        "--recordings",
        type=Path,
        default=None,
        help="folder of test recordings (default: the bundled held-out runs)",
    )
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    runs = test_runs(args.recordings)
    results = {str(c): summary(confusion(c, runs, args.every)) for c in args.checkpoints}
    classes = sorted(
        {k for r in results.values() for k in r["recall"]},  # type: ignore[union-attr]
        key=TERRAIN_NAMES.index,
    )
    print(
        f"{len(runs)} held-out runs ({args.recordings or 'bundled'}), every {args.every}th "
        "frame; recall per GT class "
        f"(* = gated: >= {GATE} needed)"
    )
    print(
        f"{'checkpoint':30s} {'acc':>6s} {'mIoU':>6s} | "
        + " ".join(f"{c + ('*' if c in GATED else ''):>8s}" for c in classes)
    )
    for name, r in results.items():
        rec = r["recall"]
        print(
            f"{name[-30:]:30s} {r['pixel_acc']:6.3f} {r['miou']:6.3f} | "
            + " ".join(f"{rec.get(c, math.nan):8.3f}" for c in classes)
        )  # type: ignore[union-attr]
    for name, r in results.items():
        missed = [c for c in GATED if r["recall"].get(c, 0.0) < GATE]  # type: ignore[union-attr]
        absent = [c for c in GATED if c not in r["recall"]]  # type: ignore[operator]
        print(
            f"gate {name}: "
            + ("met" if not missed else f"MISSED on {', '.join(missed)}")
            + (f" (not in the split: {', '.join(absent)})" if absent else "")
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
