"""catviz drive: a two-second closed-loop trial in the tiny flat scene writes a bag that
rosbags reads back and catviz replay shows; the trial's own rules (goal, hazard by ground
truth) on constructed cases."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from catviz.config import ReplayConfig
from catviz.drive.trial import (
    PLAN_TOPIC,
    TrialConfig,
    drive_trial,
    footprint_on_hazard,
    goal_x,
)
from catviz.errors import CatvizError
from catviz.profiles import load_profiles
from catviz.replay import Sink, run_replay
from catviz.synth.scenes import build_scene
from catviz.topics import COLOR_TOPIC, DEPTH_TOPIC, ODOM_TOPIC

RATE_HZ = 5.0


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("drive")
    config = TrialConfig("flat", 0, "wheeled", "gt", rate_hz=RATE_HZ, timeout_s=2.0)
    return drive_trial(config, out)


def test_two_second_trial_drives_straight_at_the_profile_speed(trial):
    speed = load_profiles()["wheeled"].planner.speed_mps
    assert trial.outcome == "timeout"  # the flat scene's goal is 9.5 m away
    assert trial.steps == 10
    assert trial.distance_m == pytest.approx(speed * 2.0)
    assert trial.crossing_steps == 0


def test_the_trial_bag_reads_back_with_rosbags(trial):
    counts: dict[str, int] = {}
    xs = []
    with AnyReader([trial.bag]) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == ODOM_TOPIC:
                xs.append(reader.deserialize(raw, conn.msgtype).pose.pose.position.x)
            if conn.topic == PLAN_TOPIC:
                path = reader.deserialize(raw, conn.msgtype)
                assert len(path.poses) > 10 and path.header.frame_id == "odom"
    for topic in (COLOR_TOPIC, DEPTH_TOPIC, PLAN_TOPIC):
        assert counts[topic] == 10, topic
    assert counts[ODOM_TOPIC] == 11  # and the final pose
    assert np.all(np.diff(xs) > 0) and xs[-1] == pytest.approx(1.6, abs=0.01)


def test_the_trial_bag_replays_with_the_recordings_topics(trial, tmp_path):
    stats = run_replay(
        trial.bag, ReplayConfig(), Sink("save", str(tmp_path / "t.rrd")), show_progress=False
    ).stats
    assert stats.frames_shown == 10 and stats.frames_synced == 10


def test_goal_region_and_ground_truth_hazard():
    scene = build_scene("street-kerb", 3000)
    wheeled, legged = load_profiles()["wheeled"], load_profiles()["legged"]
    kerb = scene.obstacles[0]
    assert goal_x(scene) > kerb.x1
    x = (kerb.x0 + kerb.x1) / 2
    # on the kerb away from the dropped kerb: a hazard for wheels, fine for legs
    y = kerb.lane_y - 2.5 * np.sign(kerb.side or 1)
    assert footprint_on_hazard(scene, wheeled, x, y, 0.0)
    assert not footprint_on_hazard(scene, legged, x, y, 0.0)
    assert not footprint_on_hazard(scene, wheeled, 0.0, 0.0, 0.0)


def test_bad_options_are_clear_errors(tmp_path):
    with pytest.raises(CatvizError, match="--map"):
        drive_trial(TrialConfig("flat", 0, "wheeled", "lidar"), None)
    with pytest.raises(CatvizError, match="needs a model"):
        drive_trial(TrialConfig("flat", 0, "wheeled", "cat"), None)
    with pytest.raises(CatvizError, match="unknown robot profile"):
        drive_trial(TrialConfig("flat", 0, "hovercraft", "gt"), None)


@pytest.mark.parametrize(
    "args,message",
    [
        (["--scene", "moon"], "unknown catworld scene 'moon'"),
        (["--profile", "hover"], "--profile(s) hover: not in"),
        (["--trials", "--scenes", "street-kerb,moon"], "unknown catworld scene 'moon'"),
        (["--trials", "--profiles", "wheeled,hover"], "--profile(s) hover: not in"),
    ],
)
def test_cli_drive_names_are_checked_before_any_work(tmp_path, args, message):
    """In this process (the command function itself): the error comes before the
    renderer or the model loads and before --out is written."""
    from typer.testing import CliRunner

    from catviz.cli import app

    out = tmp_path / "drives"
    result = CliRunner().invoke(app, ["drive", *args, "--out", str(out)])
    assert isinstance(result.exception, CatvizError), result.output
    assert message in str(result.exception)
    assert not out.exists() or not any(out.iterdir())


def test_cli_drive_errors_are_one_line(tmp_path):
    out = str(tmp_path / "drives")
    run = subprocess.run(
        [sys.executable, "-m", "catviz.cli", "drive", "--scene", "moon", "--out", out],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"error: {run.stderr.split('error: ', 1)[1].strip()}"
    ]
    assert "unknown catworld scene 'moon'" in run.stderr


def test_cli_drive_runs_and_says_where_the_bag_is(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "catviz.cli",
            "drive",
            "--scene",
            "flat",
            "--seed",
            "0",
            "--map",
            "gt",
            "--timeout",
            "0.6",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "timeout after 0.6 s" in out.stdout and "catviz replay" in out.stdout
    assert (tmp_path / "drive_flat-s0_wheeled_gt" / "metadata.yaml").is_file()


def test_trials_table_counts_successes_and_failure_reasons(tmp_path):
    from catviz.drive.trial import TrialResult
    from catviz.drive.trials import start_offsets, trials_table

    def result(profile, m, outcome, y=0.0):
        return TrialResult(
            TrialConfig("street-kerb", 3000, profile, m, start_y_m=y),
            outcome,
            10.0,
            5.0,
            50,
            5 if outcome == "hazard" else 0,
        )

    results = [
        result("wheeled", "cat", "success"),
        result("wheeled", "cat", "hazard", 0.3),
        result("wheeled", "gt", "success"),
        result("wheeled", "gt", "success", 0.3),
        result("legged", "cat", "stuck"),
        result("legged", "gt", "timeout"),
    ]
    table = trials_table(results, ["cat", "gt"])
    rows = {(r[0], r[1]): r[2:] for r in table.rows}
    assert rows[("street-kerb", "wheeled")] == ["1/2 (hazard 1)", "2/2"]
    assert rows[("street-kerb", "legged")] == ["0/1 (stuck 1)", "0/1 (timeout 1)"]
    assert rows[("all", "wheeled + legged")] == ["1/3", "2/3"]
    assert "CAT 3%" in table.notes[1]  # 5 crossing steps of 150
    assert start_offsets(3, 0) == start_offsets(3, 0) != start_offsets(3, 1)
    assert all(abs(y) <= 0.6 for y in start_offsets(10, 0))
