"""Labels: seeded masks, flow propagation, health flags, storage/resume, review round trip."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from catviz.catalog import RECORDINGS_DIR
from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.io.sync import FrameSource
from catviz.labels import load_labels
from catviz.labels.backends import ClassicBackend, make_backend
from catviz.labels.health import (
    MIN_CONFIDENCE,
    HealthThresholds,
    add_support,
    assess,
    default_thresholds,
    reason_kinds,
    temporal_iou,
    trajectory_support,
)
from catviz.labels.interface import LabelInput
from catviz.labels.labeler import _may_carry, label_recording
from catviz.labels.propagate import Propagation, propagate, to_gray
from catviz.labels.review import export_review, import_review
from catviz.labels.seeds import Seeds, make_seeds
from catviz.labels.storage import LabelStore, read_index, stamp_name
from catviz.pipeline import Pipeline
from catviz.profiles import get_profile
from tests._cli import catviz
from tests._flatworld import write_flat_bag

RUN = RECORDINGS_DIR / "forest-trail_wheeled"  # a training run; any catworld run works
WHEELED = get_profile("wheeled")


def _texture(h: int = 120, w: int = 160, seed: int = 0) -> np.ndarray:
    """Smooth random texture (H, W, 3) uint8 that optical flow can track."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (h // 4, w // 4, 3), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), (5, 5), 0)


def test_trajectory_seeded_masks_contain_the_seeds() -> None:
    cfg = ReplayConfig()
    frame = next(iter(FrameSource(RUN, cfg, WHEELED.mount, end_s=0.1)))
    seeds = make_seeds(Pipeline(cfg, WHEELED).process(frame))
    assert seeds.foreground.sum() > 1000 and seeds.background.sum() > 1000
    assert not (seeds.foreground & seeds.background).any()
    step = ClassicBackend().propose(LabelInput(0, frame.stamp_ns, frame.rgb, frame.depth, seeds))
    assert step.mask[seeds.foreground].all()  # every seed pixel is in the mask
    assert not step.mask[seeds.background].any()
    assert step.mask.sum() > seeds.foreground.sum()  # and it grew beyond the ribbon
    again = ClassicBackend().propose(LabelInput(0, frame.stamp_ns, frame.rgb, frame.depth, seeds))
    assert np.array_equal(again.mask, step.mask)  # reproducible (seeded GrabCut init)


def test_grabcut_grows_the_seed_to_its_region() -> None:
    """A grey road on green grass, seeded by a thin strip: the mask is the road."""
    h, w = 120, 160
    rng = np.random.default_rng(0)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (60, 150, 50)
    road = np.zeros((h, w), bool)
    road[60:, 50:110] = True
    img[road] = (130, 130, 130)
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    fg = np.zeros((h, w), bool)
    fg[100:, 75:85] = True
    bg = np.zeros((h, w), bool)
    bg[:20] = True
    step = ClassicBackend().propose(LabelInput(0, 0, img, None, Seeds(fg, bg, np.zeros((0, 2)))))
    assert temporal_iou(step.mask, road) > 0.9


def test_flow_propagation_moves_a_mask_by_a_known_shift() -> None:
    prev = _texture()
    dx, dy = 6, -4
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    cur = cv2.warpAffine(prev, M, (prev.shape[1], prev.shape[0]), borderMode=cv2.BORDER_REFLECT)
    mask = np.zeros(prev.shape[:2], bool)
    mask[40:80, 50:100] = True
    expected = np.zeros_like(mask)
    expected[40 + dy : 80 + dy, 50 + dx : 100 + dx] = True
    prop = propagate(to_gray(prev), to_gray(cur), mask)
    assert temporal_iou(prop.mask, expected) > 0.95
    rows, cols = np.nonzero(prop.mask)
    assert abs(cols.mean() - (74.5 + dx)) < 0.5 and abs(rows.mean() - (59.5 + dy)) < 0.5
    assert prop.consistency > 0.9
    # The same mask on an unrelated (noise) frame: the flow does not survive the round trip.
    noise = np.random.default_rng(5).integers(0, 255, prev.shape, dtype=np.uint8)
    assert propagate(to_gray(prev), to_gray(noise), mask).consistency < 0.6


def test_health_thresholds_and_reasons() -> None:
    t = HealthThresholds(min_confidence=0.6, min_iou=0.75)
    assert not assess(0.9, 0.9, t).flagged
    assert not assess(None, None, t).flagged  # a fresh proposal is not judged
    h = assess(0.2, 0.5, t)
    assert h.flagged and "confidence 0.20 < 0.60" in h.reason and "IoU 0.50 < 0.75" in h.reason
    # The summary counts flags by the check that failed, read back from the stored reason.
    assert reason_kinds(h.reason) == ["confidence", "temporal IoU"]
    assert reason_kinds(assess(0.9, 0.5, t).reason) == ["temporal IoU"]
    assert reason_kinds(None) == []
    # Each backend's confidence is its own quantity, so each has its own default.
    assert default_thresholds("classic") == HealthThresholds()
    sam = default_thresholds("grounded-sam2")
    assert sam.min_confidence == MIN_CONFIDENCE["grounded-sam2"]
    assert sam.min_iou == HealthThresholds().min_iou


def test_trajectory_support_flags_a_label_grown_far_beyond_its_path() -> None:
    fg = np.zeros((100, 100), bool)
    fg[90:, 45:55] = True  # 100 px of visible footprint
    mask = np.zeros_like(fg)
    mask[50:, :] = True  # a 5000 px label around it
    assert trajectory_support(fg, mask) == pytest.approx(0.02)
    assert trajectory_support(fg, fg) == 1.0
    assert trajectory_support(np.zeros_like(fg), mask) is None  # no path: not judged
    assert trajectory_support(fg, np.zeros_like(fg)) is None  # no label: not judged
    t = HealthThresholds(min_confidence=0.6, min_iou=0.75, min_support=0.1)
    ok = assess(0.9, 0.9, t)
    assert add_support(ok, None, t) == ok and not add_support(ok, 0.5, t).flagged
    low = add_support(assess(0.9, 0.5, t), 0.02, t)
    assert low.flagged and reason_kinds(low.reason) == ["temporal IoU", "trajectory support"]
    assert "trajectory support 0.02 < 0.10" in low.reason


def test_a_label_is_carried_without_seeds_only_for_a_while() -> None:
    s = 1_000_000_000  # ns
    assert _may_carry(5 * s, 5 * s, 0.5)  # this frame has seeds
    assert _may_carry(5 * s + s // 2, 5 * s, 0.5)  # 0.5 s after the last seeds: still
    assert not _may_carry(5 * s + s // 2 + 1, 5 * s, 0.5)
    assert not _may_carry(5 * s, None, 10.0)  # never seen seeds: nothing to carry
    assert not _may_carry(5 * s + 1, 5 * s, 0.0)  # 0 s: never carried without seeds


def test_tracking_without_seeds_keeps_the_warped_mask() -> None:
    """No GrabCut runs without a seed, so nothing may shrink the carried mask."""
    h, w = 120, 160
    warped = np.zeros((h, w), bool)
    warped[60:, 40:120] = True
    sky = np.zeros((h, w), bool)
    sky[:30] = True
    none = np.zeros((h, w), bool)
    prior = Propagation(warped, 0.9, np.zeros((h, w, 2), np.float32), np.ones((h, w), bool))
    seeds = Seeds(none, sky, np.zeros((0, 2), np.float32))
    step = ClassicBackend().track(LabelInput(0, 0, _texture(h, w), None, seeds), prior)
    assert np.array_equal(step.mask, warped) and step.confidence == 0.9


def _noise_at(index: int, block: int = 8):
    """Frame ``index`` replaced by noise in ``block``-pixel squares, as a damaged JPEG
    decodes (its 8x8 blocks); pixel-fine noise is GrabCut's slowest input (4 s more of
    the test for the same flag)."""

    def hook(frame):
        if frame.index == index:
            rng = np.random.default_rng(index)
            shape = (-(-frame.height // block), -(-frame.width // block), 3)
            blocks = rng.integers(0, 255, shape, dtype=np.uint8)
            frame.rgb = np.ascontiguousarray(
                blocks.repeat(block, 0).repeat(block, 1)[: frame.height, : frame.width]
            )
        return frame

    return hook


def test_a_noise_frame_is_flagged_with_its_reason(tmp_path: Path) -> None:
    s = label_recording(
        RUN,
        tmp_path / "labels",
        ClassicBackend(),
        profile=WHEELED,
        end_s=0.75,
        frame_hook=_noise_at(5),
    )
    assert s.computed == 8
    recs = sorted(read_index(tmp_path / "labels").values(), key=lambda r: r.stamp_ns)
    assert not any(r.flagged for r in recs[:5]), [r.reason for r in recs[:5]]
    bad = recs[5]
    assert bad.flagged and bad.reason
    assert "confidence" in bad.reason or "IoU" in bad.reason
    # A new proposal was started from the noise frame's trajectory, seeds included.
    assert bad.provenance == "proposed" and bad.propagated is not None
    labels = load_labels(tmp_path / "labels")
    assert labels[bad.stamp_ns].flagged and labels[bad.stamp_ns].mask.any()


def test_resume_keeps_human_masks(tmp_path: Path) -> None:
    out = tmp_path / "labels"
    first = label_recording(RUN, out, ClassicBackend(), profile=WHEELED, end_s=0.35)
    assert first.computed == 4
    store = LabelStore(out)
    stamp = sorted(store.records)[2]
    human = np.zeros((240, 320), bool)
    human[150:, :] = True
    rec = store.records[stamp]
    store.put(
        replace(
            rec, provenance="human", mask=f"human/{stamp_name(stamp)}.png", machine=rec.provenance
        ),
        human=human,
    )
    human_png = (out / "human" / f"{stamp_name(stamp)}.png").read_bytes()
    with pytest.raises(CatvizError, match="never overwrites"):
        store.put(rec, mask=human)
    # A torn last line (a crash mid-write) is ignored and that frame redone.
    with open(out / "index.jsonl", "a") as f:
        f.write('{"stamp_ns": 12')

    again = label_recording(RUN, out, ClassicBackend(), profile=WHEELED, end_s=0.55)
    assert (again.resumed, again.human, again.computed) == (3, 1, 2)
    redo = label_recording(RUN, out, ClassicBackend(), profile=WHEELED, end_s=0.55, redo=True)
    assert (redo.human, redo.computed) == (1, 5)
    labels = load_labels(out)
    assert labels[stamp].provenance == "human"
    assert np.array_equal(labels[stamp].mask, human)
    assert (out / "human" / f"{stamp_name(stamp)}.png").read_bytes() == human_png
    assert labels[stamp].proposal.shape == human.shape  # the machine mask is kept
    lines = (out / "index.jsonl").read_text().splitlines()
    assert len(lines) == len(labels) == 6  # compacted: one line per frame


def _no_future_from(index: int):
    """A frame hook: from frame ``index`` on the robot has no future path (no seeds)."""

    def hook(frame):
        if frame.index >= index:
            frame.future_T_world_base = None
        return frame

    return hook


def test_seedless_frames_are_carried_then_unlabelled_and_a_rerun_counts_the_flags(
    tmp_path: Path,
) -> None:
    bag, out = tmp_path / "flat", tmp_path / "labels"
    write_flat_bag(bag, n_frames=7)  # 10 Hz
    strict = HealthThresholds(min_confidence=0.0, min_iou=0.999)  # flags tracked frames
    first = label_recording(
        bag,
        out,
        ClassicBackend(),
        profile=WHEELED,
        thresholds=strict,
        frame_hook=_no_future_from(4),
        max_seedless_s=0.15,
    )
    recs = sorted(read_index(out).values(), key=lambda r: r.stamp_ns)
    assert [r.seed_px > 0 for r in recs] == [True] * 4 + [False] * 3
    labels = load_labels(out)
    masks = [labels[r.stamp_ns].mask for r in recs]
    assert masks[4].any() and recs[4].provenance == "propagated"  # 0.1 s after the seeds
    assert not any(m.any() for m in masks[5:])  # 0.2 s and later: left unlabelled ...
    assert not any(r.flagged for r in recs[5:])  # ... and not sent to review
    assert first.unlabelled == 2
    flagged = [r for r in recs if r.flagged]
    assert len(flagged) >= 2 and first.flagged == first.flagged_now == len(flagged)
    assert first.reasons == {"temporal IoU": len(flagged)}
    # A rerun resumes every frame and still reports what waits for review.
    again = label_recording(
        bag, out, ClassicBackend(), profile=WHEELED, thresholds=strict, max_seedless_s=0.15
    )
    assert (again.computed, again.resumed, again.flagged_now) == (0, 7, 0)
    assert (again.flagged, again.reasons, again.unlabelled) == (first.flagged, first.reasons, 2)


def test_review_round_trip_on_a_generated_bag(tmp_path: Path) -> None:
    bag = tmp_path / "flat"
    write_flat_bag(bag, n_frames=6)
    labels = tmp_path / "labels"
    # A strict IoU threshold flags every tracked frame of the flat world.
    label_recording(
        bag,
        labels,
        ClassicBackend(),
        profile=WHEELED,
        thresholds=HealthThresholds(min_confidence=0.0, min_iou=0.999),
    )
    flagged = [r for r in read_index(labels).values() if r.flagged]
    assert len(flagged) >= 2

    review = tmp_path / "review"
    exp = export_review(labels, review)
    assert exp.frames == len(flagged)
    manifest = json.loads((review / "review.json").read_text())
    first, second = (review / e["folder"] for e in manifest["frames"][:2])
    for name in ("image.png", "proposal.png", "overlay.png", "edit.png", "reason.txt"):
        assert (first / name).is_file()
    edit = cv2.imread(str(first / "edit.png"), cv2.IMREAD_UNCHANGED)
    assert edit.shape == (240, 320) and not edit.any()
    assert (review / "README.txt").read_text().startswith("Human review")

    # Wrong size, then anti-aliased values: refused, nothing imported.
    cv2.imwrite(str(first / "edit.png"), np.full((100, 100), 255, np.uint8))
    with pytest.raises(CatvizError, match=r"edit\.png: 100x100, expected 320x240"):
        import_review(review, labels)
    soft = np.zeros((240, 320), np.uint8)
    soft[120:, :] = 255
    soft[119, :] = 128
    cv2.imwrite(str(first / "edit.png"), soft)
    with pytest.raises(CatvizError, match="neither 0 nor 255"):
        import_review(review, labels)
    assert all(r.provenance != "human" for r in read_index(labels).values())

    painted = np.zeros((240, 320), np.uint8)
    painted[130:, 40:280] = 255
    cv2.imwrite(str(first / "edit.png"), cv2.cvtColor(painted, cv2.COLOR_GRAY2BGR))  # RGB ok
    res = import_review(review, labels)
    assert (res.imported, res.unreviewed) == (1, len(flagged) - 1)
    stamp = manifest["frames"][0]["stamp_ns"]
    got = load_labels(labels)[stamp]
    assert got.provenance == "human" and got.record.machine in ("proposed", "propagated")
    assert np.array_equal(got.mask, painted > 0)
    assert np.array_equal(
        got.proposal, cv2.imread(str(first / "proposal.png"), cv2.IMREAD_UNCHANGED) > 0
    )
    assert got.record.human_source.endswith("edit.png")
    assert second.name != first.name
    # Relabelling keeps the human mask; the human frame is not exported again.
    label_recording(
        bag,
        labels,
        ClassicBackend(),
        profile=WHEELED,
        redo=True,
        thresholds=HealthThresholds(min_confidence=0.0, min_iou=0.999),
    )
    assert np.array_equal(load_labels(labels)[stamp].mask, painted > 0)
    assert export_review(labels, tmp_path / "review2").frames == len(flagged) - 1


def test_user_errors_are_catviz_errors(tmp_path: Path) -> None:
    with pytest.raises(CatvizError, match="unknown label backend"):
        make_backend("magic")
    with pytest.raises(CatvizError, match="needs --detector"):
        make_backend("grounded-sam2")
    with pytest.raises(CatvizError, match=r"no index\.jsonl"):
        load_labels(tmp_path)
    with pytest.raises(CatvizError, match=r"no review\.json"):
        import_review(tmp_path, tmp_path)


def test_commands_run_under_typer(tmp_path: Path) -> None:
    bag = tmp_path / "flat"
    write_flat_bag(bag, n_frames=4)
    # Brackets in the folder names: Rich would read "[red]" as markup and drop it.
    lab, rev = str(tmp_path / "l[red]"), str(tmp_path / "r[b]")
    res = catviz("label", bag, "--out", lab, "--min-iou", "0.999")
    assert res.returncode == 0, res.stderr

    def said(r) -> str:  # rich wraps long lines
        return "".join((r.stdout + r.stderr).split())

    assert "4frames" in said(res) and "flagged" in said(res)
    assert "l[red]--outreview/" in said(res)
    res = catviz("review", "export", lab, "--out", rev)
    assert res.returncode == 0 and "flaggedframesexported" in said(res)
    assert "r[b]:" in said(res) and said(res).endswith("l[red]")
    res = catviz("review", "import", rev, "--into", lab)
    assert res.returncode == 0 and "0humanmasksimported" in said(res)
    n = len([r for r in read_index(Path(lab)).values() if r.flagged])
    res = catviz("label", bag, "--out", lab, "--min-iou", "0.999")
    assert res.returncode == 0, res.stderr  # resumed: nothing computed, the flags still counted
    assert "0labelled" in said(res) and "4resumed" in said(res)
    assert f"{n}flagged(temporalIoU{n};{n}fromanearlierrun)" in said(res)
    res = catviz("label", bag, "--out", lab, "--min-iou", "2")
    assert res.returncode == 2 and "--min-iou" in res.stderr, res.stderr
