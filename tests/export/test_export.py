"""catviz export: one .npz per recording (T/, positive/, gt/, stamp_ns, meta) on a bundled
catworld recording with the shipped checkpoint, checked against the runner and the
pipeline called directly. No test depends on the checkpoint's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from catviz.cat.inference import CATRunner
from catviz.catalog import RECORDINGS_DIR, TEST_SPLIT
from catviz.config import ReplayConfig
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.topics import gt_traversable_topic
from catviz.export.npz import (
    check_output,
    export_recordings,
    future_within,
    longest_horizon,
    resolve_recordings,
)
from catviz.io.sync import FrameSource
from catviz.jobs.resumable import PARTS_DIR
from catviz.pipeline import Pipeline
from catviz.profiles import load_profiles
from catviz.scoring.positives import to_square
from tests._cli import catviz
from tests._flatworld import FlatWorld, write_flat_bag

RUN = RECORDINGS_DIR / "stairs-plaza_legged"
PROFILES = ("legged", "atv")  # the ATV: another horizon (5 s, 15 m) and footprint
EVERY, MAX_FRAMES = 20, 2


@pytest.fixture(scope="module")
def runner() -> CATRunner:
    return CATRunner.from_checkpoint(CATWORLD_CHECKPOINT)


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, str]:
    """The command run in-process on two frames of a legged catworld run."""
    out = tmp_path_factory.mktemp("export")
    res = catviz(
        "export",
        RUN,
        "--out",
        out,
        "--checkpoint",
        CATWORLD_CHECKPOINT,
        "--profiles",
        ",".join(PROFILES),
        "--every",
        str(EVERY),
        "--max-frames",
        str(MAX_FRAMES),
        "--no-progress",
    )
    assert res.returncode == 0, (res.stdout, res.stderr)
    return out / f"{RUN.name}.npz", res.stdout + res.stderr


def _load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_keys_shapes_and_dtypes(exported):
    path, output = exported
    # no temp file left; the recording's resume marker in .parts/ (catviz.jobs.resumable)
    assert sorted(p.name for p in path.parent.iterdir()) == [PARTS_DIR, path.name]
    assert [p.name for p in (path.parent / PARTS_DIR).iterdir()] == [f"{RUN.name}.done.json"]
    data = _load(path)
    want = {"stamp_ns", "meta"} | {f"{k}/{p}" for k in ("T", "positive", "gt") for p in PROFILES}
    assert set(data) == want
    n = MAX_FRAMES
    assert data["stamp_ns"].dtype == np.int64 and data["stamp_ns"].shape == (n,)
    assert np.all(np.diff(data["stamp_ns"]) > 0)
    for p in PROFILES:
        t = data[f"T/{p}"]
        assert t.dtype == np.float16 and t.shape == (n, 224, 224)
        assert np.isfinite(t).all() and t.min() >= -1.0 and t.max() <= 1.0
        for key in (f"positive/{p}", f"gt/{p}"):
            assert data[key].dtype == np.uint8 and data[key].shape == (n, 224, 224)
            assert set(np.unique(data[key])) <= {0, 1}
    meta = json.loads(str(data["meta"]))
    assert meta["format"] == "catviz-export" and meta["recording"] == RUN.name
    assert meta["profiles"] == list(PROFILES) and meta["robot"] == "legged"
    assert meta["gt_profiles"] == list(PROFILES) and meta["every"] == EVERY
    assert meta["checkpoint"].endswith(CATWORLD_CHECKPOINT.name) and meta["frames"] == n
    assert meta["footprints"]["atv"]["horizon_s"] == load_profiles()["atv"].horizon_s
    assert set(meta["keys"]) == want
    assert "export stairs-plaza_legged" in output and "frames exported" in output


def test_masks_are_not_empty_where_the_robot_moves(exported):
    data = _load(exported[0])
    for p in PROFILES:
        # the robot drives from the first frame on: its future path is in view
        assert data[f"positive/{p}"][0].sum() > 100, p
        assert data[f"gt/{p}"].sum() > 0, p
    # each profile's own footprint and horizon: not the same mask
    assert not np.array_equal(data["positive/atv"], data["positive/legged"])


def test_values_equal_the_runner_and_the_pipeline_on_one_frame(exported, runner):
    data = _load(exported[0])
    config = ReplayConfig()
    legged = load_profiles()["legged"]
    source = FrameSource(RUN, config, legged.mount, every=EVERY)
    frames = iter(source)
    next(frames)
    frame = next(frames)  # the second exported frame
    i = 1
    assert data["stamp_ns"][i] == frame.stamp_ns
    maps = runner(frame.rgb, frame.depth, list(PROFILES))
    for p in PROFILES:
        want = maps.traversability[p].astype(np.float16)
        np.testing.assert_allclose(data[f"T/{p}"][i].astype(np.float32), want, atol=2e-3)
        gt = to_square(frame.ground_truth[gt_traversable_topic(p)] > 127, 224)
        np.testing.assert_array_equal(data[f"gt/{p}"][i], gt)
    # the recording robot's own profile: exactly the pipeline's buffered future path
    traj = Pipeline(config, legged).process(frame).trajectory
    assert traj is not None
    np.testing.assert_array_equal(data["positive/legged"][i], to_square(traj.buffered, 224))


def test_each_profile_gets_its_own_horizon():
    """Cutting the longest horizon's future gives what a source with the profile's own
    horizon reads (profiles.toml gives them different horizons in seconds and metres)."""
    profiles = load_profiles()
    chosen = [profiles[p] for p in ("legged", "atv", "differential")]
    longest = FrameSource(
        RUN, longest_horizon(ReplayConfig(), chosen), profiles["legged"].mount, every=40
    )
    frames = list(longest)
    for p in chosen:
        own = list(FrameSource(RUN, ReplayConfig(), p.mount, every=40))
        for long_frame, own_frame in zip(frames, own, strict=True):
            cut = future_within(long_frame, p.horizon_s, p.horizon_m)
            np.testing.assert_array_equal(cut.future_T_world_base, own_frame.future_T_world_base)
            np.testing.assert_array_equal(cut.future_stamps_ns, own_frame.future_stamps_ns)


def test_a_recording_without_ground_truth_has_no_gt_key(tmp_path, runner):
    bag = tmp_path / "flat.bag"
    write_flat_bag(bag, "ros1", n_frames=2, world=FlatWorld(width=64, height=48, fx=50.0))
    out = tmp_path / "out"
    [summary] = export_recordings(runner, [bag], ["wheeled"], out, robot="wheeled", progress=False)
    data = _load(out / "flat.npz")
    assert set(data) == {"stamp_ns", "meta", "T/wheeled", "positive/wheeled"}
    assert summary.frames == 2 and summary.gt_profiles == ()
    assert any("no gt/wheeled" in note for note in summary.notes)
    assert "no gt/wheeled" in " ".join(json.loads(str(data["meta"]))["notes"])
    with pytest.raises(CatvizError, match="say which with --robot"):
        export_recordings(runner, [bag], ["wheeled"], out, progress=False)


def test_bad_input_is_refused_before_any_frame(tmp_path, runner):
    with pytest.raises(CatvizError, match="inside the input recording"):
        check_output([RUN], RUN / "npz")
    with pytest.raises(CatvizError, match="that is an input recording"):
        check_output([RUN], RUN)
    with pytest.raises(CatvizError, match="recording not found"):
        resolve_recordings(tmp_path / "nope")
    with pytest.raises(CatvizError, match=r"known: wheeled, legged"):
        export_recordings(runner, [RUN], ["legged", "hover"], tmp_path, progress=False)
    assert not any(tmp_path.iterdir())


def test_a_folder_of_recordings_includes_the_held_out_runs():
    found = resolve_recordings(RECORDINGS_DIR)
    assert {p.name for p in found} >= {RUN.name, *TEST_SPLIT}


def test_unknown_profile_is_one_line_and_exit_code_2(tmp_path):
    proc = catviz("export", RUN, "--out", tmp_path, "--profiles", "legged,hover")
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "\n" not in err and "Traceback" not in err, err
    assert "hover" in err and "wheeled" in err
    assert not any(tmp_path.iterdir())


def test_frames_in_parallel_write_the_same_file_as_one_thread(tmp_path):
    """--threads 2 runs two frames at once (catviz.core.threads.frame_parallel), each on one
    torch thread: the arrays are those of --threads 1, bit for bit, in frame order."""
    data = {}
    for n in ("1", "2"):
        out = tmp_path / n
        args = ["export", str(RUN), "--out", str(out), "--profiles", "legged"]
        args += ["--every", "30", "--max-frames", "3", "--no-progress", "--threads", n]
        res = catviz(*args)
        assert res.returncode == 0, (res.stdout, res.stderr)
        data[n] = _load(out / f"{RUN.name}.npz")
    assert data["1"].keys() == data["2"].keys()
    for key in data["1"]:
        if key != "meta":  # it names the threads
            np.testing.assert_array_equal(data["1"][key], data["2"][key], err_msg=key)
