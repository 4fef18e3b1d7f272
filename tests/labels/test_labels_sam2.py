"""grounded-sam2 backend on tiny random GroundingDINO + SAM 2 video models (no downloads)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from catviz.catalog import RECORDINGS_DIR
from catviz.core.errors import CatvizError
from catviz.labels.backends import make_backend
from catviz.labels.interface import LabelInput
from catviz.labels.labeler import label_recording
from catviz.labels.seeds import Seeds
from catviz.labels.storage import load_labels
from catviz.profiles import get_profile
from tests._random_labels import save_tiny_grounding_dino, save_tiny_sam2_video


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> tuple[str, str]:
    root = tmp_path_factory.mktemp("models")
    return (str(save_tiny_grounding_dino(root / "gdino")), str(save_tiny_sam2_video(root / "sam2")))


def test_grounded_sam2_loads_from_pretrained_and_keeps_seeds(folders) -> None:
    detector, sam = folders
    be = make_backend("grounded-sam2", detector=detector, sam=sam)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    fg = np.zeros((60, 80), bool)
    fg[40:, 30:50] = True
    bg = np.zeros((60, 80), bool)
    bg[:10] = True
    pts = np.array([[40.0, 58.0], [40.0, 45.0]], np.float32)
    seeds = Seeds(fg, bg, pts)
    boxes, scores = be.detect(rgb)
    assert boxes.shape[1:] == (4,) and len(boxes) == len(scores)
    step = be.propose(LabelInput(0, 0, rgb, None, seeds))
    assert step.mask.shape == (60, 80) and step.mask[fg].all() and not step.mask[bg].any()
    assert step.confidence is not None and 0.0 <= step.confidence <= 1.0  # predicted IoU
    assert step.info["points"] == 2
    tracked = be.track(LabelInput(1, 1, rgb, None, seeds), prior=None)
    assert tracked.mask[fg].all() and 0.0 <= tracked.confidence <= 1.0
    be.restart_from(LabelInput(2, 2, rgb, None, seeds), step.mask)
    assert be.track(LabelInput(3, 3, rgb, None, seeds), prior=None).mask[fg].all()


def test_grounded_sam2_labels_a_recording(folders, tmp_path: Path) -> None:
    detector, sam = folders
    be = make_backend("grounded-sam2", detector=detector, sam=sam)
    s = label_recording(
        RECORDINGS_DIR / "forest-trail_wheeled",
        tmp_path / "l",
        be,
        profile=get_profile("wheeled"),
        end_s=0.25,
    )
    assert s.computed == 3
    labels = list(load_labels(tmp_path / "l").values())
    assert all(lab.record.backend == "grounded-sam2" for lab in labels)
    assert labels[0].confidence is not None and labels[1].iou is not None


def test_a_hub_id_without_network_is_a_one_line_error(folders) -> None:
    _, sam = folders
    with pytest.raises(CatvizError, match="cannot load GroundingDINO"):
        make_backend("grounded-sam2", detector="IDEA-Research/no-such-model", sam=sam)
