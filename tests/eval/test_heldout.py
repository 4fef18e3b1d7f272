"""The model card's held-out evaluator (catviz.eval.heldout) on a bundled test-split run:
every profile's map against its own ground truth, the recording robot's path metrics and
the segmenter's scores, frames counted."""

from __future__ import annotations

import math

import pytest

from catviz.core.assets import RECORDINGS_DIR, trained_checkpoint
from catviz.eval.heldout import heldout_metrics, markdown_table
from catviz.profiles import load_profiles


@pytest.mark.skipif(trained_checkpoint() is None, reason="model/cat-lite is not shipped here")
def test_heldout_metrics_on_a_bundled_run():
    rec = RECORDINGS_DIR / "street-kerb-s3000_legged"
    metrics = heldout_metrics(trained_checkpoint(), [rec], load_profiles(), every=30)
    assert metrics["frames"] == 4  # 120 frames, every 30th
    assert metrics["recordings"] == [rec.name]
    for p in ("wheeled", "legged", "differential", "atv"):
        for key in ("auroc", "auprc", "suitability_auroc"):
            assert 0.0 <= metrics[f"gt/{p}/{key}"] <= 1.0
    # The shipped model separates the legged robot's own ground well on its own run.
    assert metrics["gt/legged/auroc"] > 0.9
    assert 0.0 <= metrics["path/legged/auroc"] <= 1.0
    assert "path/wheeled/auroc" not in metrics  # only the recording robot has a path
    assert 0.5 < metrics["semantic/pixel_acc"] <= 1.0
    assert not math.isnan(metrics["semantic/miou"])
    table = markdown_table(metrics, ["wheeled", "legged"])
    assert "| legged |" in table and "pixel accuracy" in table
