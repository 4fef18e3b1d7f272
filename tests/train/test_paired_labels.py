"""Both robots labelled on the same images: the paired run's route in training data, and
the feature-head segmenter fitted on the frozen EfficientNet maps."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from catviz.cat.presets import offline_preset
from catviz.catalog import RECORDINGS_DIR
from catviz.config import ReplayConfig
from catviz.io.sync import FrameSource
from catviz.perception.encoders import EncoderConfig, build_encoder
from catviz.perception.segmenter import HeadSegmenter, SegmenterConfig, build_segmenter
from catviz.profiles import load_profiles
from catviz.train.dataset import paired_masks
from catviz.train.loop import profile_masks
from catviz.train.pretrain import (
    HeadFitConfig,
    SemanticFrames,
    build_tap_bank,
    class_weights,
    confusion_summary,
    fit_head_segmenter,
    head_confusion,
)

RUN = RECORDINGS_DIR / "stairs-plaza_wheeled"  # it sees the legged route in its first 4 s


def test_paired_route_is_the_other_robots_and_labels_it_on_the_same_frames():
    profiles = load_profiles()
    frames = list(FrameSource(RUN, ReplayConfig(), profiles["wheeled"].mount, every=8))
    other, pm = paired_masks(RUN, "wheeled", frames, profiles, ReplayConfig(), 224)
    assert other == "legged" and pm.run == "stairs-plaza_legged"
    assert pm.traj.shape == (len(frames), 224, 224) and pm.seen.dtype == torch.bool
    assert pm.seen.any()
    i = int(torch.nonzero(pm.seen)[0])
    assert pm.traj[i].any() and bool((pm.buffered[i] | ~pm.traj[i]).all())  # ribbon ⊆ buffer

    empty = torch.zeros(len(frames), 224, 224, dtype=torch.bool)
    Rec = SimpleNamespace(
        robot="wheeled",
        traj=empty,
        buffered=empty,
        dense=empty,
        paired={"legged": pm},
        shared_labels=False,
        background=None,
    )  # the fields profile_masks reads

    robots = {"legged", "wheeled"}
    m = profile_masks(Rec, i, "legged", robots)  # type: ignore[arg-type]
    assert m is not None and torch.equal(m.traj, pm.traj[i]) and torch.equal(m.dense, pm.traj[i])
    assert profile_masks(Rec, i, "legged", robots, paired=False) is None  # type: ignore[arg-type]
    unseen = [j for j in range(len(frames)) if not pm.seen[j]]
    assert unseen  # the legged route turns away after ~4 s
    assert profile_masks(Rec, unseen[0], "legged", robots) is None  # type: ignore[arg-type]
    # a profile without recordings learns from every route in the frame: the paired
    # route here (the own one is empty), and with paired=False the own masks alone
    atv = profile_masks(Rec, i, "atv", robots)  # type: ignore[arg-type]
    assert atv is not None and torch.equal(atv.traj, pm.traj[i])
    alone = profile_masks(Rec, i, "atv", robots, paired=False)  # type: ignore[arg-type]
    assert alone is not None and not alone.traj.any()


def test_no_pair_for_a_run_without_one(tmp_path):
    profiles = load_profiles()
    alone = tmp_path / "street_legged"
    alone.mkdir()
    assert paired_masks(alone, "legged", [], profiles, ReplayConfig(), 224) is None


def test_class_weights_balance_rare_classes():
    sem = torch.zeros(1, 10, 10, dtype=torch.uint8)
    sem[0, :1] = 5  # 10 % stairs
    sem[0, 1:3] = 11  # person: not a terrain class
    w = class_weights(torch.where(sem < 10, sem, torch.full_like(sem, 255)), 1.0, 10.0)
    assert w[5] > w[0] > 0 and w[3] == 0  # absent classes weigh nothing


@pytest.fixture(scope="module")
def two_class_frames() -> SemanticFrames:
    """8 frames: a bright striped 'stairs' band over a flat grey 'paved' one, at varying
    heights; depth steps where the band is."""
    rng = np.random.default_rng(0)
    n, s = 8, 224
    rgb = np.full((n, 3, s, s), 120, np.uint8)
    depth = np.tile(np.linspace(1.0, 0.2, s, dtype=np.float32)[:, None], (n, 1, 1, s))
    sem = np.zeros((n, s, s), np.uint8)
    for i in range(n):
        top = int(rng.integers(40, 120))
        rows = slice(top, top + 60)
        rgb[i, :, rows] = 200
        rgb[i, :, top : top + 60 : 8] = 40  # tread edges
        sem[i, rows] = 5
        depth[i, 0, rows] -= 0.05
    return SemanticFrames(
        torch.from_numpy(rgb),
        torch.from_numpy(depth).half(),
        torch.from_numpy(sem),
        ["synthetic"] * n,
    )


def test_head_learns_a_class_the_colour_alone_would_confuse(two_class_frames):
    enc = build_encoder(EncoderConfig(kind="efficientnet"))
    cfg = SegmenterConfig(kind="head", image_size=224)
    fit = fit_head_segmenter(
        two_class_frames,
        enc,
        cfg,
        HeadFitConfig(epochs=6, batch_size=4, views=1, lr=1e-2),
        log=lambda s: None,
    )
    assert isinstance(fit.segmenter, HeadSegmenter) and not fit.segmenter.training
    summary = confusion_summary(
        head_confusion(fit.segmenter, build_tap_bank(two_class_frames, enc, 1, (1.0, 1.0), 0))
    )
    assert summary["recall"]["stairs"] > 0.8 and summary["recall"]["paved"] > 0.8
    assert fit.history[-1]["seg_ce"] < fit.history[0]["seg_ce"]


def test_offline_preset_parts_fit_together():
    p = offline_preset()
    enc, seg = build_encoder(p.encoder), build_segmenter(p.segmenter)
    assert enc.dim == p.cat.enc_dim and seg.config.head_in[0] == 2 * enc.dim


def test_validation_recordings_follow_the_training_ones_with_fresh_uids():
    from catviz.train.dataset import validation_frames

    recs = [list(range(3)), list(range(2))]
    refs = validation_frames(recs, first_recording=4, first_uid=10)  # type: ignore[arg-type]
    assert [(r.recording, r.position, r.uid) for r in refs] == [
        (4, 0, 10),
        (4, 1, 11),
        (4, 2, 12),
        (5, 0, 13),
        (5, 1, 14),
    ]
