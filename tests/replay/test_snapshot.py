"""catviz snapshot: the headless viewer renders the side-by-side profile layout to a PNG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from catviz.cat.presets import lite_preset, save_untrained
from catviz.config import ReplayConfig
from catviz.replay import ModelOptions, Sink, run_replay
from catviz.viz.snapshot import NO_DRIVER, vulkan_driver_present
from tests._cli import catviz
from tests._flatworld import FlatWorld, write_flat_bag

needs_vulkan = pytest.mark.skipif(not vulkan_driver_present(), reason=NO_DRIVER)


@needs_vulkan
def test_snapshot_shows_two_different_profile_views(tmp_path):
    ckpt = save_untrained(tmp_path / "ckpt", lite_preset())
    bag = tmp_path / "run"
    write_flat_bag(
        bag,
        "mcap",
        n_frames=3,
        world=FlatWorld(width=160, height=120, fx=125.0, wall_distance_m=2.0),
    )
    rrd = tmp_path / "run.rrd"
    run_replay(
        bag,
        ReplayConfig(),
        Sink("save", str(rrd)),
        show_progress=False,
        model=ModelOptions(ckpt, ["wheeled", "legged"]),
    )
    out = tmp_path / "snap.png"
    proc = catviz(
        "snapshot",
        rrd,
        "--frame",
        "1",
        "--out",
        out,
        "--view",
        "wheeled: traversability",
        "--view",
        "legged: traversability",
    )
    assert proc.returncode == 0, proc.stderr
    full = cv2.imread(str(out))
    assert full is not None and full.shape[0] >= 600 and full.shape[1] >= 1000
    assert full.std() > 10, "blank screenshot"
    wheeled = cv2.imread(str(out.with_suffix(".wheeled__traversability.png"))).astype(float)
    legged = cv2.imread(str(out.with_suffix(".legged__traversability.png"))).astype(float)
    h, w = min(wheeled.shape[0], legged.shape[0]), min(wheeled.shape[1], legged.shape[1])
    wheeled, legged = wheeled[:h, :w], legged[:h, :w]  # views may differ by a pixel
    assert wheeled.std() > 5 and legged.std() > 5
    assert np.abs(wheeled - legged).mean() > 2.0, "the two profile views look the same"


@needs_vulkan
def test_snapshot_frame_out_of_range_is_a_clear_error(tmp_path):
    bag = tmp_path / "run"
    write_flat_bag(bag, "mcap", n_frames=2, world=FlatWorld(width=64, height=48, fx=50.0))
    rrd = tmp_path / "run.rrd"
    run_replay(bag, ReplayConfig(), Sink("save", str(rrd)), show_progress=False)
    proc = catviz("snapshot", rrd, "--frame", "99", "--out", tmp_path / "x.png")
    assert proc.returncode == 2
    assert "outside the recording" in proc.stderr and "Traceback" not in proc.stderr


def test_snapshot_negative_frame_is_refused_before_the_viewer_starts(tmp_path):
    """Frames are numbered from 0: a negative --frame is one line naming the flag, and no
    viewer (nor Vulkan driver) is needed to say so."""
    bag = tmp_path / "run"
    write_flat_bag(bag, "mcap", n_frames=1, world=FlatWorld(width=64, height=48, fx=50.0))
    rrd = tmp_path / "run.rrd"
    run_replay(bag, ReplayConfig(), Sink("save", str(rrd)), show_progress=False)
    proc = catviz("snapshot", rrd, "--frame", "-1", "--out", tmp_path / "x.png")
    assert proc.returncode == 2, proc.stderr
    assert "--frame -1: frames are numbered from 0" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "x.png").exists()
