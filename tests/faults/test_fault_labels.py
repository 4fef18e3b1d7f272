"""Fault injection: two writers on one labels folder, a folder of another profile, and
review manifests that point outside their folder.

Outcomes (docs/faults.md): ``label``, ``review import`` and ``review export`` hold a lock
on the labels folder; a second one exits 2 at once with one line naming the holder, and
the folder (index, masks) is byte-for-byte what it was. ``label --profile B`` on a folder
labelled for profile A is one line and changes nothing. A ``review.json`` whose frame
folder is absolute or climbs out with ``..`` is refused before anything is imported.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from catviz.core.errors import CatvizError
from catviz.labels.backends import ClassicBackend
from catviz.labels.health import HealthThresholds
from catviz.labels.labeler import label_recording
from catviz.labels.review import export_review, import_review
from catviz.labels.storage import folder_lock, read_index
from catviz.profiles import get_profile
from tests._cli import catviz
from tests._flatworld import write_flat_bag


def folder_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != ".catviz.lock":
            h.update(str(p.relative_to(folder)).encode() + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def labelled_once(tmp_path_factory) -> Path:
    """A folder with flat/ (the bag), labels/ (flagged frames) and review/ (exported),
    labelled once for the module (seconds: the classic backend over four frames)."""
    root = tmp_path_factory.mktemp("labelled")
    bag = root / "flat"
    write_flat_bag(bag, n_frames=4)
    labels = root / "labels"
    label_recording(
        bag,
        labels,
        ClassicBackend(),
        profile=get_profile("wheeled"),
        thresholds=HealthThresholds(min_confidence=0.0, min_iou=0.999),
    )
    assert export_review(labels, root / "review").frames >= 1
    return root


@pytest.fixture()
def labelled(labelled_once, tmp_path) -> tuple[Path, Path, Path]:
    """(bag, labels folder with flagged frames, exported review folder): a test's own copy,
    which it may change."""
    for name in ("flat", "labels", "review"):
        shutil.copytree(labelled_once / name, tmp_path / name)
    return tmp_path / "flat", tmp_path / "labels", tmp_path / "review"


def test_a_second_writer_fails_at_once_and_changes_nothing(labelled, tmp_path):
    bag, labels, review = labelled
    before = folder_hash(labels)
    with folder_lock(labels, "catviz label"):
        for args in (
            ["review", "import", str(review), "--into", str(labels)],
            ["label", str(bag), "--out", str(labels), "--redo"],
            ["review", "export", str(labels), "--out", str(tmp_path / "r2")],
        ):
            proc = catviz(*args, cwd=tmp_path)  # flock: a second open conflicts, even here
            assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
            lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
            assert len(lines) == 1 and "in use by catviz label (pid" in lines[0], lines
    assert folder_hash(labels) == before
    # released: the import now goes through
    first = json.loads((review / "review.json").read_text())["frames"][0]
    painted = np.zeros((first["height"], first["width"]), np.uint8)
    painted[first["height"] // 2 :, :] = 255
    cv2.imwrite(str(review / first["folder"] / "edit.png"), painted)
    assert import_review(review, labels).imported == 1


@pytest.mark.parametrize("folder", ["../../somewhere", "/etc", "", None, "a/../../x"])
def test_review_manifest_folders_must_stay_inside_the_review_folder(labelled, tmp_path, folder):
    _, labels, review = labelled
    outside = tmp_path / "somewhere"
    outside.mkdir(exist_ok=True)
    cv2.imwrite(str(outside / "edit.png"), np.full((240, 320), 255, np.uint8))
    manifest = json.loads((review / "review.json").read_text())
    manifest["frames"][0]["folder"] = folder
    (review / "review.json").write_text(json.dumps(manifest))
    before = folder_hash(labels)
    with pytest.raises(
        CatvizError,
        match=r"frame folder .* (must be a relative name|points "
        r"outside)",
    ):
        import_review(review, labels)
    assert folder_hash(labels) == before
    assert all(r.provenance != "human" for r in read_index(labels).values())


def test_a_broken_review_manifest_is_one_error(labelled):
    _, labels, review = labelled
    for text in ("{not json", '{"frames": [{"folder": "x"}]}', '{"frames": 3}'):
        (review / "review.json").write_text(text)
        with pytest.raises(CatvizError, match="not a review manifest"):
            import_review(review, labels)


@pytest.mark.parametrize("redo", [False, True])
def test_resuming_a_folder_of_another_profile_is_refused_and_changes_nothing(labelled, redo):
    # Before: label --profile legged on a wheeled folder kept the wheeled masks (and
    # --redo the human ones) and rewrote labels.json as legged.
    bag, labels, _ = labelled
    before = folder_hash(labels)
    with pytest.raises(CatvizError, match="holds labels for --profile wheeled, not legged"):
        label_recording(bag, labels, ClassicBackend(), profile=get_profile("legged"), redo=redo)
    assert folder_hash(labels) == before
    assert json.loads((labels / "labels.json").read_text())["profile"] == "wheeled"
