"""Bad input: each case is a one-line error with exit code 2, or a skipped-and-counted frame.

These run the real ``catviz`` console entry point (in this process, tests/_cli.py), so exit
codes and the absence of tracebacks are what a user sees.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from catviz.config import ReplayConfig
from catviz.io.writer import BagWriter
from catviz.replay import Sink, run_replay
from tests._cli import catviz as run_catviz
from tests._flatworld import START_NS, FlatWorld, write_flat_bag

S = 1_000_000_000
CAM = "camera_color_optical_frame"


def catviz(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The command in this process (tests/_cli.py), in a bare environment and 200 columns
    wide: an error that fits on one line there is one line."""
    return run_catviz(*args, cwd=cwd, env={"PATH": "/usr/bin:/bin", "COLUMNS": "200"})


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit code 2, no traceback, one stderr line containing every needle; returns it."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def replay(bag: Path, tmp_path: Path, **config) -> object:
    return run_replay(
        bag, ReplayConfig(**config), Sink("save", str(tmp_path / "o.rrd")), show_progress=False
    ).stats


def write_frames(
    path: Path,
    stamps_s: list[float],
    *,
    rgb_size=(64, 48),
    depth_size=(64, 48),
    depth_value: float | None = 2.0,
    encoding: str = "rgb8",
    odom_s: list[float] | None = None,
) -> None:
    """A small bag with raw colour + 32FC1 depth at the given stamps and odometry."""
    w = FlatWorld(width=rgb_size[0], height=rgb_size[1])
    with BagWriter(path, "mcap") as bag:
        bag.write(
            "/camera/color/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, *rgb_size)
        )
        bag.write("/tf_static", START_NS, bag.tf([(START_NS, "base_link", CAM, w.T_base_cam)]))
        for t_s in odom_s if odom_s is not None else np.arange(0, 12, 0.05):
            t = START_NS + int(t_s * S)
            bag.write("/odom", t, bag.odometry(t, "odom", "base_link", w.T_odom_base(t_s)))
        for i, t_s in enumerate(stamps_s):
            t = START_NS + int(t_s * S)
            log_t = START_NS + int(i * 0.1 * S)  # log order = write order
            rgb = np.full((rgb_size[1], rgb_size[0], 3), 100, np.uint8)
            bag.write("/camera/color/image_raw", log_t, bag.image(t, CAM, rgb, encoding))
            if depth_value is not None:
                d = np.full((depth_size[1], depth_size[0]), depth_value, np.float32)
                d[0, :3] = [np.nan, np.inf, 0.0]
                bag.write("/camera/depth/image_raw", log_t, bag.image(t, CAM, d, "32FC1"))


def test_missing_path(tmp_path):
    assert_one_line_error(catviz("replay", "nope.bag", cwd=tmp_path), "not found", "nope.bag")
    assert_one_line_error(catviz("info", "nope.mcap", cwd=tmp_path), "not found")


def test_file_that_is_not_a_bag(tmp_path):
    (tmp_path / "fake.bag").write_text("hello, I am not a bag\n")
    assert_one_line_error(catviz("info", "fake.bag", cwd=tmp_path), "fake.bag", "cannot open")
    (tmp_path / "notes.txt").write_text("x")
    assert_one_line_error(catviz("replay", "notes.txt", cwd=tmp_path), "not a recording")
    (tmp_path / "folder").mkdir()
    assert_one_line_error(catviz("replay", "folder", cwd=tmp_path), "no metadata.yaml")


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_truncated_bag(tmp_path, storage):
    bag = tmp_path / ("t.bag" if storage == "ros1" else "t")
    write_flat_bag(bag, storage, n_frames=10)
    data_file = bag if storage == "ros1" else next(bag.glob("*.mcap"))
    data = data_file.read_bytes()
    data_file.write_bytes(data[: len(data) // 2])
    assert_one_line_error(catviz("replay", bag.name, "--no-model", cwd=tmp_path), "t")


def test_bag_without_image_topic(tmp_path):
    with BagWriter(tmp_path / "noimg", "mcap") as bag:
        bag.write("/odom", START_NS, bag.odometry(START_NS, "odom", "base_link", np.eye(4)))
    assert_one_line_error(
        catviz("replay", "noimg", cwd=tmp_path), "no colour image topic", "--rgb-topic"
    )


def test_unknown_image_encoding(tmp_path):
    write_frames(tmp_path / "yuv", [0.0, 0.1], encoding="yuv422")
    assert_one_line_error(catviz("replay", "yuv", cwd=tmp_path), "yuv422", "--rgb-topic")
    # forcing the topic: every frame is skipped and counted, then a clear error
    assert_one_line_error(
        catviz(
            "replay", "yuv", "--rgb-topic", "/camera/color/image_raw", "--no-model", cwd=tmp_path
        ),
        "no frame could be shown",
        "2 unsupported image encoding 'yuv422'",
    )


def test_missing_camera_info_names_intrinsics(tmp_path):
    write_flat_bag(tmp_path / "noinfo", "mcap", n_frames=3, with_camera_info=False)
    assert_one_line_error(catviz("replay", "noinfo", cwd=tmp_path), "--intrinsics")
    ok = catviz(
        "replay", "noinfo", "--intrinsics", "250,250,160,120", "-q", "--no-model", cwd=tmp_path
    )
    assert ok.returncode == 0, ok.stderr
    assert_one_line_error(
        catviz("replay", "noinfo", "--intrinsics", "250,250", cwd=tmp_path), "fx,fy,cx,cy"
    )


def test_nan_inf_zero_depth_is_invalid_not_fatal(tmp_path):
    write_frames(tmp_path / "bad_depth", [0.0, 0.1, 0.2], depth_value=np.nan)
    stats = replay(tmp_path / "bad_depth", tmp_path)
    assert stats.frames_shown == 3
    assert stats.warnings["empty depth"] == 3


def test_rgb_and_depth_of_different_sizes(tmp_path):
    write_frames(tmp_path / "sizes", [0.0, 0.1, 0.2], depth_size=(32, 24))
    stats = replay(tmp_path / "sizes", tmp_path)
    assert stats.frames_synced == 3
    assert any("resized" in n for n in stats.notes)


def test_timestamps_out_of_order_are_skipped_and_counted(tmp_path):
    write_frames(tmp_path / "order", [0.0, 0.1, 0.2, 0.15, 0.3, 0.4])
    stats = replay(tmp_path / "order", tmp_path)
    assert stats.skipped["timestamp out of order"] == 1
    assert stats.frames_shown == 5


def test_pose_gap_frames_are_shown_with_a_counted_warning(tmp_path):
    odom = [t for t in np.arange(0, 12, 0.05) if not 0.5 < t < 2.0]
    write_frames(tmp_path / "gap", [0.1 * i for i in range(30)], odom_s=odom)
    stats = replay(tmp_path / "gap", tmp_path)
    assert stats.frames_shown == 30
    # stamps 0.6 .. 1.9 fall in the gap (> pose_max_gap_s = 0.5 s)
    assert stats.warnings["no pose"] == 14
    assert stats.frames_synced == 16


def test_depth_outside_tolerance_is_a_counted_warning(tmp_path):
    w = FlatWorld(width=32, height=24)
    with BagWriter(tmp_path / "tol", "mcap") as bag:
        bag.write(
            "/camera/color/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 32, 24)
        )
        for i, offset_ms in enumerate([10, 40, 60, 120]):
            t = START_NS + i * S
            bag.write(
                "/camera/color/image_raw",
                t,
                bag.image(t, CAM, np.zeros((24, 32, 3), np.uint8), "rgb8"),
            )
            td = t + offset_ms * 1_000_000
            bag.write(
                "/camera/depth/image_raw",
                td,
                bag.image(td, CAM, np.full((24, 32), 1500, np.uint16), "16UC1"),
            )
    stats = replay(tmp_path / "tol", tmp_path)
    assert stats.frames_shown == 4
    assert stats.warnings["no depth"] == 2  # 60 and 120 ms > 50 ms


def test_two_colour_cameras_rule_names_the_flag(tmp_path):
    w = FlatWorld(width=32, height=24)
    with BagWriter(tmp_path / "two", "mcap") as bag:
        for name, n in (("/front/image_raw", 3), ("/rear/image_raw", 5)):
            for i in range(n):
                t = START_NS + i * S // 10
                bag.write(name, t, bag.image(t, CAM, np.zeros((24, 32, 3), np.uint8), "rgb8"))
        bag.write("/front/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 32, 24))
        bag.write("/rear/camera_info", START_NS, bag.camera_info(START_NS, CAM, w.K, 32, 24))
    proc = catviz("info", "two", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = " ".join(proc.stdout.split())
    assert "took /rear/image_raw" in out and "--rgb-topic" in out
    assert "camera_info: shares the namespace /rear" in out
    proc = catviz("info", "two", "--rgb-topic", "/front/image_raw", cwd=tmp_path)
    assert "camera_info: shares the namespace /front" in " ".join(proc.stdout.split())


def test_spawn_without_a_display_is_a_clear_error(tmp_path):
    write_flat_bag(tmp_path / "run", "mcap", n_frames=2)
    assert_one_line_error(
        catviz("replay", "run", "--spawn", cwd=tmp_path), "--spawn needs a display", "--save"
    )


def test_connect_to_nothing_is_a_clear_error(tmp_path):
    write_flat_bag(tmp_path / "run", "mcap", n_frames=2)
    assert_one_line_error(
        catviz("replay", "run", "--connect", "rerun+http://127.0.0.1:9/proxy", cwd=tmp_path),
        "nothing answers at 127.0.0.1:9",
        "--save",
    )
    assert_one_line_error(
        catviz("replay", "run", "--connect", "localhost:9876", cwd=tmp_path),
        "expected rerun+http://HOST:PORT/proxy",
    )
