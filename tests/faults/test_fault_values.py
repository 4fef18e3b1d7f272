"""Fault injection: non-finite poses, zero quaternions, bad extrinsics and intrinsics.

Written with the real bag writer, then read by the real reader. The documented outcomes
(docs/faults.md): a pose or transform with NaN/inf or a zero quaternion is left out with
a note (frames at its time get no pose and are not counted as synced); a non-unit
quaternion is normalised with a note; NaN/inf intrinsics are a one-line error that
names ``--intrinsics``, which replaces them; a distortion vector OpenCV cannot use is
dropped with a note; a 0 x 0 CameraInfo takes the images' size.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.io.sync import FrameSource
from catviz.io.writer import BagWriter
from catviz.profiles import get_profile
from tests._cli import catviz
from tests._flatworld import START_NS, FlatWorld

S = 1_000_000_000
CAM = "camera_color_optical_frame"
N_FRAMES = 10


def write_bag(
    path: Path,
    *,
    bad_odom: dict[int, str] | None = None,
    K=None,
    D=None,
    info_size=(64, 48),
    bad_extrinsic: bool = False,
    q_scale: float = 1.0,
) -> None:
    """10 colour + depth frames at 10 Hz, odometry at 20 Hz. ``bad_odom``: odometry
    sample index -> "nan" | "inf" | "zero_q" (that sample is corrupted)."""
    w = FlatWorld(width=64, height=48)
    bad_odom = bad_odom or {}
    with BagWriter(path, "mcap") as bag:
        bag.write(
            "/camera/color/camera_info",
            START_NS,
            bag.camera_info(
                START_NS, CAM, w.K if K is None else np.asarray(K, float), *info_size, D=D
            ),
        )
        T_bc = w.T_base_cam.copy()
        if bad_extrinsic:
            T_bc[0, 3] = np.nan
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, T_bc)]))
        for i, t_s in enumerate(np.arange(0, 1.2, 0.05)):
            t = START_NS + int(t_s * S)
            msg = bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s))
            pose = msg.pose.pose
            q = pose.orientation
            pose = dataclasses.replace(
                pose,
                orientation=dataclasses.replace(
                    q, x=q.x * q_scale, y=q.y * q_scale, z=q.z * q_scale, w=q.w * q_scale
                ),
            )
            kind = bad_odom.get(i)
            if kind in ("nan", "inf"):
                pose = dataclasses.replace(
                    pose, position=dataclasses.replace(pose.position, x=float(kind))
                )
            elif kind == "zero_q":
                pose = dataclasses.replace(
                    pose,
                    orientation=dataclasses.replace(pose.orientation, x=0.0, y=0.0, z=0.0, w=0.0),
                )
            msg = dataclasses.replace(msg, pose=dataclasses.replace(msg.pose, pose=pose))
            bag.write("/odom", t, msg)
        for i in range(N_FRAMES):
            t = START_NS + int(i * 0.1 * S)
            bag.write(
                "/camera/color/image_raw",
                t,
                bag.image(t, CAM, np.full((48, 64, 3), 100, np.uint8), "rgb8"),
            )
            bag.write(
                "/camera/depth/image_raw",
                t,
                bag.image(t, CAM, np.full((48, 64), 2.0, np.float32), "32FC1"),
            )


def read(path: Path, **config):
    src = FrameSource(path, ReplayConfig(**config), get_profile("wheeled").mount)
    return list(src), src.stats


def test_clean_bag_is_fully_synced(tmp_path):
    write_bag(tmp_path / "ok.mcap")
    frames, stats = read(tmp_path / "ok.mcap")
    assert len(frames) == N_FRAMES and stats.frames_synced == N_FRAMES
    assert not any("left out" in n or "normalised" in n for n in stats.notes)


@pytest.mark.parametrize("kind", ["nan", "inf", "zero_q"])
def test_bad_pose_samples_are_left_out_and_their_frames_not_synced(tmp_path, kind):
    # odometry samples 8..23 corrupted: frames from t = 0.4 s on have no pose around them
    write_bag(tmp_path / "b.mcap", bad_odom=dict.fromkeys(range(8, 24), kind))
    frames, stats = read(tmp_path / "b.mcap")
    assert len(frames) == N_FRAMES  # shown, with the reason
    assert stats.frames_synced < N_FRAMES
    unposed = [f for f in frames if f.T_world_base is None]
    assert unposed and all("no pose" in dict(f.warnings) for f in unposed)
    for f in frames:
        if f.T_world_base is not None:
            assert np.isfinite(f.T_world_base).all()
    note = next(n for n in stats.notes if "left out" in n)
    want = "zero quaternion" if kind == "zero_q" else "NaN/inf"
    assert "16 pose/transform samples left out" in note and want in note


def test_non_unit_quaternions_are_normalised_with_a_note(tmp_path):
    write_bag(tmp_path / "b.mcap", q_scale=1.5)
    frames, stats = read(tmp_path / "b.mcap")
    assert stats.frames_synced == N_FRAMES
    R = frames[3].T_world_base[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert any("not unit quaternions" in n and "1.5" in n for n in stats.notes)


def test_a_nan_camera_extrinsic_is_left_out_and_the_profile_mount_used(tmp_path):
    write_bag(tmp_path / "b.mcap", bad_extrinsic=True)
    frames, stats = read(tmp_path / "b.mcap")
    assert len(frames) == N_FRAMES
    assert all(f.T_base_cam is None or np.isfinite(f.T_base_cam).all() for f in frames)
    assert any("transform base_link->" in n for n in stats.notes)


def test_nan_intrinsics_are_one_line_naming_the_flag_that_replaces_them(tmp_path):
    K = FlatWorld(width=64, height=48).K.copy()
    K[0, 2] = np.nan
    write_bag(tmp_path / "b.mcap", K=K)
    with pytest.raises(CatvizError, match="K has NaN/inf values; pass --intrinsics"):
        read(tmp_path / "b.mcap")
    frames, _ = read(tmp_path / "b.mcap", intrinsics="50,50,32,24")
    assert len(frames) == N_FRAMES and frames[0].camera.K[0, 2] == 32
    proc = catviz("replay", "b.mcap", "--save", "o.rrd", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "--intrinsics" in proc.stderr


def test_a_principal_point_far_outside_the_image_is_one_line(tmp_path):
    K = FlatWorld(width=64, height=48).K.copy()
    K[0, 2] = -1e6  # was replayed as given: no pixel of any path in view
    write_bag(tmp_path / "b.mcap", K=K)
    with pytest.raises(CatvizError, match=r"principal point \(-1e\+06, 24\) lies far outside"):
        read(tmp_path / "b.mcap")
    frames, _ = read(tmp_path / "b.mcap", intrinsics="50,50,32,24")
    assert len(frames) == N_FRAMES


@pytest.mark.parametrize("n", [3, 6])
def test_a_distortion_vector_opencv_cannot_use_is_dropped_with_a_note(tmp_path, n):
    write_bag(tmp_path / "b.mcap", D=np.full(n, 0.01))
    frames, stats = read(tmp_path / "b.mcap")
    assert len(frames) == N_FRAMES and stats.frames_synced == N_FRAMES
    assert not frames[0].camera.has_distortion
    assert any(f"distortion vector has {n} values" in note for note in stats.notes)


def test_a_zero_size_camera_info_takes_the_images_size(tmp_path):
    write_bag(tmp_path / "b.mcap", info_size=(0, 0))
    frames, stats = read(tmp_path / "b.mcap")
    assert len(frames) == N_FRAMES
    cam = frames[0].camera
    assert (cam.width, cam.height) == (64, 48)
    assert np.allclose(cam.K, FlatWorld(width=64, height=48).K)
    assert any("gives no image size" in n for n in stats.notes)


def write_stamped(path: Path, stamps_s: list[float]) -> None:
    """Colour + depth frames logged 0.1 s apart, header-stamped ``stamps_s``."""
    w = FlatWorld(width=64, height=48)
    with BagWriter(path, "mcap") as bag:
        bag.write(
            "/camera/color/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 64, 48)
        )
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, w.T_base_cam)]))
        for t_s in np.arange(0, 0.1 * len(stamps_s) + 1, 0.05):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s)))
        for i, stamp_s in enumerate(stamps_s):
            log_t, t = START_NS + int(i * 0.1 * S), START_NS + int(stamp_s * S)
            bag.write(
                "/camera/color/image_raw",
                log_t,
                bag.image(t, CAM, np.full((48, 64, 3), 100, np.uint8), "rgb8"),
            )
            bag.write(
                "/camera/depth/image_raw",
                log_t,
                bag.image(t, CAM, np.full((48, 64), 2.0, np.float32), "32FC1"),
            )


FIVE_YEARS_S = 5 * 365 * 86400.0


def test_one_image_stamped_five_years_ahead_is_one_bad_frame(tmp_path):
    stamps = [0.1 * i for i in range(N_FRAMES)]
    stamps[3] += FIVE_YEARS_S
    write_stamped(tmp_path / "b.mcap", stamps)
    frames, stats = read(tmp_path / "b.mcap")
    assert len(frames) == N_FRAMES - 1
    assert stats.skipped == {"timestamp far from its log time": 1}
    # the bad depth at the same log time is dropped too, and every other frame has depth
    assert all(f.has_depth for f in frames)
    assert any("were dropped" in n for n in stats.notes)


def test_a_clock_that_really_jumps_is_followed(tmp_path):
    stamps = [0.1 * i for i in range(4)] + [1000.0 + 0.1 * i for i in range(12)]
    write_stamped(tmp_path / "b.mcap", stamps)
    frames, stats = read(tmp_path / "b.mcap")
    # the new clock's first 4 frames are held as suspect; the 5th confirms it
    assert len(frames) == 12
    assert stats.skipped == {"timestamp far from its log time": 4}
    assert any("clock jumped" in n for n in stats.notes)
    assert "timestamp out of order" not in stats.skipped


# ----------------------------------------------------------------------------- config


def test_config_values_are_type_finiteness_and_range_checked_all_at_once(tmp_path):
    from catviz.config import load_config

    cfg = tmp_path / "bad.toml"
    cfg.write_text(
        '[trajectory]\nhorizon_s = "abc"\nhorizon_m = nan\n'
        "[sync]\ndepth_tolerance_s = -0.1\n[viz]\npoints_stride = 0\n"
        "jpeg_quality = 101\npoints = 1\n"
    )
    with pytest.raises(CatvizError) as err:
        load_config(cfg)
    msg = str(err.value)
    assert "\n" not in msg and "6 invalid value(s)" in msg
    for part in (
        "trajectory.horizon_s: 'abc' is not float or None",
        "trajectory.horizon_m: nan is not finite",
        "sync.depth_tolerance_s: -0.1 must be >= 0.0",
        "viz.points_stride: 0 must be >= 1",
        "viz.jpeg_quality: 101 must be <= 100",
        "viz.points: 1 is not bool",
    ):
        assert part in msg, part
    # an integer where a float is expected is fine
    cfg.write_text("[trajectory]\nhorizon_s = 4\n")
    assert load_config(cfg).trajectory.horizon_s == 4


def test_flags_are_checked_like_the_file(tmp_path):
    write_bag(tmp_path / "b.mcap")
    cases = [
        (["--depth-tolerance", "-1"], "sync.depth_tolerance_s: -1.0 must be >= 0.0"),
        (["--horizon-s", "nan"], "--horizon-s nan: must be a finite number"),
        (["--horizon-m", "0"], "trajectory.horizon_m: 0.0 must be > 0.0"),
        (["--every", "0"], "--every"),
        (["--start", "inf"], "--start inf: must be a finite number"),
        (["--start", "-5"], "--start -5.0: must be a finite number of seconds in [0, 1e+06]"),
        (["--intrinsics", "50,50,32,nan"], "fx and fy must be > 0 and all four finite"),
        (["--intrinsics", "0,0,32,24"], "fx and fy must be > 0"),
        (["--dtype", "fp8"], "--dtype 'fp8': fp32 or bf16"),
    ]
    for flags, needle in cases:
        proc = catviz("replay", "b.mcap", "--save", "o.rrd", *flags, cwd=tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, (flags, proc.stderr)
        assert needle in proc.stderr, (flags, proc.stderr)
    assert not (tmp_path / "o.rrd").exists()


_TOML_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.lists(st.integers(), max_size=3),
)


def _toml(value) -> str | None:
    if value is None:
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(str(value), repr(value))
    if isinstance(value, str):
        return json.dumps(value)
    return json.dumps(value) if isinstance(value, list) else str(value)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(
        sorted(
            f"{s}.{k}"
            for s, k in (
                ("sync", "depth_tolerance_s"),
                ("sync", "pose_max_gap_s"),
                ("sync", "max_image_pixels"),
                ("trajectory", "horizon_s"),
                ("trajectory", "near_m"),
                ("trajectory", "past_s"),
                ("viz", "jpeg_quality"),
                ("viz", "points"),
                ("viz", "points_stride"),
                ("frames", "base"),
                ("topics", "rgb"),
            )
        )
    ),
    _TOML_VALUES,
)
def test_any_config_value_loads_or_is_one_catviz_error(tmp_path_factory, key, value):
    from catviz.config import load_config

    text = _toml(value)
    if text is None:
        return
    section, name = key.split(".")
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_text(f"[{section}]\n{name} = {text}\n")
    try:
        cfg = load_config(path)
    except CatvizError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(path))
    else:
        got = getattr(getattr(cfg, section), name)
        assert got == value or (isinstance(value, int) and got == float(value))


@pytest.mark.parametrize(
    "args, flag",
    [
        (["label", "RUN", "--out", "l", "--bg-height", "-1"], "--bg-height"),
        (["label", "RUN", "--out", "l", "--bg-height", "nan"], "--bg-height"),
        (["label", "RUN", "--out", "l", "--every", "0"], "--every"),
        (["eval", "RUN", "--out", "e", "--trace-width", "5"], "--trace-width"),
        (["export", "RUN", "--out", "x", "--max-frames", "0"], "--max-frames"),
        (["drive", "--map", "gt", "--rate", "0"], "--rate"),
    ],
)
def test_label_eval_export_drive_flag_ranges(tmp_path, args, flag):
    """Out-of-range numbers are refused by the option itself (exit 2, the flag named),
    before any recording is read or anything is written."""
    write_bag(tmp_path / "RUN")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = catviz(*args, cwd=tmp_path)
    assert proc.returncode == 2 and flag in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
