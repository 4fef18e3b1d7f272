"""Held-out evaluation of a checkpoint on catworld recordings (the test split): the model
card's ground-truth numbers (``experiments.reproduce`` writes them to
``heldout_metrics.json``); the paper's tables are :mod:`catviz.eval.evaluate`'s.

Runs each frame through the same :class:`~catviz.cat.inference.CATRunner` that replay
uses and compares, in the model's square frame (224 x 224; masks resized nearest):

- ``gt``: per profile, T_r against the ground-truth traversable mask of THAT profile
  (``/gt/traversable/<profile>``, all four profiles on every frame): AUROC and AUPRC;
  the same for the modulated suitability Σ_c Ŝ_r alone (what the segmenter and the
  vector give without the decoder) as a baseline;
- ``path``: the paper's held-out metrics (Table II) for the robot that recorded the run,
  against its safety-buffered trajectory: Mean Trav. of (T + 1) / 2, AUROC, AUPRC,
  Ext. Act.@90R;
- ``semantic``: the segmenter's argmax against ``/gt/semantic`` (terrain pixels): pixel
  accuracy and mean IoU over the classes present;
- ``labels`` (when a labels folder for the run is given): IoU of the dense label masks
  against the recording robot's ground-truth traversable mask, camera resolution.

Every number is a per-frame value averaged over frames (frames where a metric is
undefined, e.g. no positives, are left out).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from catviz.cat.inference import CATRunner
from catviz.config import ReplayConfig
from catviz.core.terrain import NUM_TERRAIN_CLASSES
from catviz.core.topics import GT_SEMANTIC_TOPIC as GT_SEMANTIC
from catviz.core.topics import GT_TRAVERSABLE_PREFIX as GT_TRAVERSABLE
from catviz.io.recordings import robot_of
from catviz.io.sync import FrameSource
from catviz.labels.storage import read_dense_masks
from catviz.pipeline import Pipeline
from catviz.profiles import RobotProfile
from catviz.scoring.metrics import auroc, average_precision, iou, nanmean, path_metrics
from catviz.scoring.overlap import SemanticScores
from catviz.scoring.positives import to_square


def heldout_metrics(
    checkpoint: str | Path,
    recordings: Sequence[Path],
    profiles: dict[str, RobotProfile],
    *,
    every: int = 1,
    labels_root: Path | None = None,
) -> dict[str, Any]:
    """Metrics of ``checkpoint`` on ``recordings`` (see the module docstring)."""
    t0 = time.perf_counter()
    runner = CATRunner.from_checkpoint(checkpoint)
    names = list(runner.profiles)
    n = runner.out_size
    per: dict[str, list[float]] = {}
    semantic = SemanticScores(NUM_TERRAIN_CLASSES)
    frames = 0

    def add(key: str, value: float) -> None:
        per.setdefault(key, []).append(value)

    for path in recordings:
        probe = FrameSource(path, ReplayConfig(), next(iter(profiles.values())).mount)
        robot = robot_of(probe, path, profiles)
        source = FrameSource(path, ReplayConfig(), profiles[robot].mount, every=every)
        pipe = Pipeline(ReplayConfig(), profiles[robot])
        label_dir = labels_root / path.stem if labels_root is not None else None
        for frame in source:
            frames += 1
            depth = (
                frame.depth
                if frame.depth is not None
                else np.full((frame.height, frame.width), np.nan, np.float32)
            )
            maps = runner(frame.rgb, depth, names)
            gt = frame.ground_truth
            for name in names:
                t = (maps.traversability[name] + 1.0) / 2.0
                topic = GT_TRAVERSABLE + name
                if topic in gt:
                    g = to_square(gt[topic] > 127, n)
                    add(f"gt/{name}/auroc", auroc(t, g))
                    add(f"gt/{name}/auprc", average_precision(t, g))
                    add(f"gt/{name}/suitability_auroc", auroc(maps.suitability[name], g))
            traj = pipe.process(frame).trajectory
            if traj is not None and traj.buffered.any():
                t = (maps.traversability[robot] + 1.0) / 2.0
                for k, v in path_metrics(t, to_square(traj.buffered, n)).items():
                    add(f"path/{robot}/{k}", v)
            if GT_SEMANTIC in gt:
                import cv2

                g = cv2.resize(gt[GT_SEMANTIC], (n, n), interpolation=cv2.INTER_NEAREST)
                semantic.add(maps.semantic.argmax(axis=-1), g)
            if label_dir is not None and label_dir.is_dir():
                topic = GT_TRAVERSABLE + robot
                mask = read_dense_masks(label_dir, [frame.stamp_ns], [(frame.height, frame.width)])[
                    0
                ]
                if mask is not None and topic in gt:
                    add(f"labels/{robot}/iou", iou(mask, gt[topic] > 127))
    out: dict[str, Any] = {k: nanmean(v) for k, v in sorted(per.items())}
    out.update(
        {
            "semantic/pixel_acc": semantic.pixel_acc,
            "semantic/miou": semantic.miou,
            "frames": frames,
            "recordings": [p.stem for p in recordings],
            "every": every,
            "seconds": round(time.perf_counter() - t0, 1),
        }
    )
    return out


def markdown_table(metrics: dict[str, Any], profiles: Sequence[str]) -> str:
    """The held-out numbers as Markdown tables (for the model card)."""
    lines = [
        "| profile | AUROC T_r vs GT | AUPRC T_r vs GT | AUROC suitability only |",
        "|---|---|---|---|",
    ]
    for p in profiles:
        if f"gt/{p}/auroc" in metrics:
            lines.append(
                f"| {p} | {metrics[f'gt/{p}/auroc']:.3f} | "
                f"{metrics[f'gt/{p}/auprc']:.3f} | "
                f"{metrics[f'gt/{p}/suitability_auroc']:.3f} |"
            )
    lines += [
        "",
        "| robot (own run) | Mean Trav. | AUROC | AUPRC | Ext.Act.@90R | label IoU vs GT |",
        "|---|---|---|---|---|---|",
    ]
    for p in profiles:
        if f"path/{p}/auroc" in metrics:
            lab = metrics.get(f"labels/{p}/iou")
            lines.append(
                f"| {p} | {metrics[f'path/{p}/mean_trav']:.3f} | "
                f"{metrics[f'path/{p}/auroc']:.3f} | {metrics[f'path/{p}/auprc']:.3f} | "
                f"{metrics[f'path/{p}/ext_act_90r']:.3f} | "
                f"{'-' if lab is None else f'{lab:.3f}'} |"
            )
    lines += [
        "",
        f"Semantic (segmenter argmax vs GT, terrain pixels): pixel accuracy "
        f"{metrics['semantic/pixel_acc']:.3f}, mIoU {metrics['semantic/miou']:.3f}.",
    ]
    return "\n".join(lines)
