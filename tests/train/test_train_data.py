"""Training data on a real bundled recording: feature cache keyed by recording, frame and
encoder; dense masks from a labels folder; the held-out split is never listed; the
command's options."""

import numpy as np
import pytest
import torch
import typer
from safetensors.torch import load_file
from typer.testing import CliRunner

from catviz.cat.presets import lite_preset
from catviz.catalog import DEMO_PAIR, RECORDINGS_DIR, TEST_SPLIT
from catviz.cli.train import train as train_command
from catviz.core.errors import CatvizError
from catviz.io.recordings import find_recordings
from catviz.labels.storage import LabelRecord, LabelStore
from catviz.perception.encoders import build_encoder
from catviz.perception.segmenter import build_segmenter
from catviz.profiles import load_profiles
from catviz.train.dataset import encoder_key, load_recording, rough_masks, split_frames
from catviz.train.densify import densify

RUN = RECORDINGS_DIR / "stairs-plaza_legged"
EVERY = 40  # 3 frames: enough to exercise every path, fast


def lite_modules(seed: int):
    torch.manual_seed(seed)
    p = lite_preset()
    return build_encoder(p.encoder), build_segmenter(p.segmenter)


def test_held_out_runs_are_never_training_recordings():
    names = [p.name for p in find_recordings(RECORDINGS_DIR)]
    assert names and not set(names) & set(TEST_SPLIT)
    assert len(find_recordings(RECORDINGS_DIR, allow_test=True)) == len(names) + len(
        TEST_SPLIT
    ) + len(DEMO_PAIR)  # the demo pair is v2 test-split
    with pytest.raises(CatvizError, match="held-out"):
        find_recordings(RECORDINGS_DIR / TEST_SPLIT[0])


def test_feature_cache_and_labels(tmp_path):
    profiles = load_profiles()
    enc, seg = lite_modules(0)
    logs: list[str] = []
    kw = dict(
        profiles=profiles, cache_dir=tmp_path / "cache", out_size=224, every=EVERY, log=logs.append
    )
    first = load_recording(RUN, encoder=enc, segmenter=seg, **kw)
    assert first.robot == "legged" and len(first) == 3
    assert first.f_vis.shape == (3, 14, 14, 256) and first.semantic.shape == (3, 10, 56, 56)
    assert torch.allclose(first.semantic.sum(1), torch.ones(3, 56, 56), atol=1e-5)
    # the cached features are exactly what inference computes for that frame
    from catviz.config import ReplayConfig
    from catviz.io.sync import FrameSource

    frame = next(iter(FrameSource(RUN, ReplayConfig(), profiles["legged"].mount, every=EVERY)))
    assert torch.allclose(first.f_vis[0], enc.encode(frame.rgb, frame.depth), atol=1e-5)
    files = list((tmp_path / "cache").rglob("*.safetensors"))
    assert len(files) == 1 and files[0].parent.name == encoder_key(enc, seg)
    assert load_file(str(files[0]))["stamp_ns"].tolist() == first.stamp_ns.tolist()
    again = load_recording(RUN, encoder=enc, segmenter=seg, **kw)
    assert any("from the cache" in s for s in logs[-2:]) and torch.equal(again.f_vis, first.f_vis)
    # geometry: per profile, the pixels its step and slope limits rule out (off by default)
    assert first.too_rough == {}
    rough = load_recording(RUN, encoder=enc, segmenter=seg, geometry=True, **kw).too_rough
    assert set(rough) == set(profiles) and rough["legged"].shape == (3, 224, 224)
    assert torch.equal(
        rough["differential"][0],
        torch.from_numpy(rough_masks(frame, profiles, 224)["differential"]),
    )
    share = {k: float(v.float().mean()) for k, v in rough.items()}
    assert share["differential"] > share["wheeled"] > share["legged"]  # 3 cm, 5 cm, 25 cm steps
    # other encoder weights: another key, recomputed
    enc2, seg2 = lite_modules(1)
    assert encoder_key(enc2, seg2) != encoder_key(enc, seg)
    load_recording(RUN, encoder=enc2, segmenter=seg2, **kw)
    assert any("computed" in s for s in logs[-2:])
    # masks: no labels -> the route grown over segments stands in (it keeps the route);
    # with a label, the label is used; "buffered-trajectory" is the older stand-in
    assert first.dense_source == {"labels": 0, "segments": 3}
    assert first.traj.any() and not (first.traj & ~first.dense).any()
    assert torch.equal(first.dense, densify(first.traj, first.semantic))
    plain = load_recording(
        RUN, encoder=enc, segmenter=seg, dense_fallback="buffered-trajectory", **kw
    )
    assert plain.dense_source == {"labels": 0, "buffered-trajectory": 3}
    assert torch.equal(plain.dense, plain.buffered)
    with pytest.raises(CatvizError, match="dense fallback 'sam'"):
        load_recording(RUN, encoder=enc, segmenter=seg, dense_fallback="sam", **kw)
    labels = tmp_path / "labels" / RUN.name
    store = LabelStore(labels)
    mask = np.zeros((frame.height, frame.width), bool)
    mask[200:, 100:220] = True
    store.put(
        LabelRecord(
            frame.stamp_ns,
            frame.index,
            "classic",
            "proposed",
            None,
            None,
            False,
            None,
            mask=f"masks/{frame.stamp_ns:019d}.png",
            proposal=f"masks/{frame.stamp_ns:019d}.png",
        ),
        mask=mask,
    )
    from catviz.train.dataset import labels_reader

    labelled = load_recording(
        RUN, encoder=enc, segmenter=seg, dense_reader=labels_reader(tmp_path / "labels"), **kw
    )
    assert labelled.dense_source == {"labels": 1, "segments": 2}
    d = labelled.dense[0]
    assert d[-1, 112] and not d[0, 0]
    assert d.float().mean() == pytest.approx(40 * 120 / (240 * 320), abs=0.005)
    train, val = split_frames([labelled], 0.3)
    # first 30 % validates; a training frame without any positive pixel is left out
    has_pos = [bool(labelled.traj[i].any() or labelled.dense[i].any()) for i in (1, 2)]
    assert [f.position for f in val] == [0]
    assert [f.position for f in train] == [i for i, h in zip((1, 2), has_pos, strict=True) if h]


def test_train_command_options():
    app = typer.Typer()
    app.command("train")(train_command)
    app.command("noop")(lambda: None)
    result = CliRunner().invoke(app, ["train", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    for opt in (
        "--recordings",
        "--labels",
        "--out",
        "--pretrain-lite",
        "--resume",
        "--seed",
        "--perturb-vectors",
        "--dense-fallback",
        "--bf16",
        "--lr-schedule",
        "--real",
        "--hold-out-route",
        "--geometric-demotion",
    ):
        assert opt in result.output


def test_train_on_a_real_run_alone_never_sees_its_held_out_end(tmp_path):
    """``catviz train --real BAG``: no catworld, the route's end held out; the checkpoint
    says which frames trained, and the feature cache holds only those."""
    import json

    from catviz.core.assets import CATWORLD_CHECKPOINT
    from tests._cli import catviz
    from tests._flatworld import FlatWorld, write_flat_bag

    bag = tmp_path / "street"
    write_flat_bag(bag, n_frames=24, world=FlatWorld(width=64, height=48, fx=50.0))
    out = tmp_path / "ckpt"
    proc = catviz(
        "train",
        "--real",
        str(bag),
        "--real-robot",
        "wheeled",
        "--hold-out-gap",
        "0.5",
        "--real-every",
        "2",
        "--init",
        str(CATWORLD_CHECKPOINT),
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--val-fraction",
        "0",
        "--cache-dir",
        str(tmp_path / "cache"),
        "--out",
        str(out),
        "--no-progress",
    )
    assert proc.returncode == 0, proc.stderr
    assert "held out: the last 25% of the route" in proc.stdout
    prov = json.loads((out / "config.json").read_text())["provenance"]
    assert prov["data"]["real"]["holdout"] == 0.25 and prov["data"]["recordings"] == ["street"]
    # 24 frames at 10 Hz, every 2nd: 12; the last quarter held out, 0.5 m before it left
    # out; all of the rest trains
    assert prov["data"]["val_frames"] == 0
    assert 5 <= prov["data"]["train_frames"] <= 7
    (cached,) = list((tmp_path / "cache").rglob("*.safetensors"))
    assert cached.name.endswith("-every2-train-h25-g0.safetensors")
