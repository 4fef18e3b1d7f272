"""Replay with --labels: every label stage and its health, one row per frame."""

from __future__ import annotations

from _rrd import rows_per_entity

from catviz.catalog import RECORDINGS_DIR
from catviz.config import ReplayConfig
from catviz.replay import Sink, run_replay
from tests._cli import catviz

N = 5
PER_FRAME = [
    "/labels/rgb",
    "/labels/mask",
    "/labels/proposal",
    "/labels/ground_truth",
    "/labels/trajectory/path_visible",
    "/health/labels/flagged",
    "/health/labels/iou_vs_ground_truth",
    "/health/labels/confidence_threshold",
    "/health/labels/iou_threshold",
]


def test_replay_shows_labels_health_and_ground_truth_iou(tmp_path):
    recording = RECORDINGS_DIR / "rocky-passage_wheeled"
    labels = tmp_path / "labels"
    end = f"{(N - 0.5) / 10:.2f}"  # 10 Hz: the first N frames
    proc = catviz("label", recording, "--out", labels, "--end", end)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "l.rrd"
    stats = run_replay(
        recording,
        ReplayConfig(),
        Sink("save", str(out)),
        end_s=float(end),
        show_progress=False,
        labels_dir=labels,
    ).stats
    assert stats.frames_shown == N
    temporal, static = rows_per_entity(out)
    for entity in PER_FRAME:
        assert temporal[entity] == N, (entity, temporal[entity])
    # temporal IoU and confidence exist from the second frame on (nothing to compare first)
    assert temporal["/health/labels/temporal_iou"] >= N - 1
    assert static["/labels/mask"] == 1  # its annotation context
