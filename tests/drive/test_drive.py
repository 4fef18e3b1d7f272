"""catviz drive: a two-second closed-loop trial in the tiny flat scene writes a bag that
rosbags reads back and catviz replay shows; the trial's own rules (goal, hazard and a
way to the goal by ground truth, the motion) on constructed cases; the trials table from
constructed outcomes, and one tiny --trials run that resumes."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
from _rrd import rows_per_entity
from rosbags.highlevel import AnyReader

from catviz.config import ReplayConfig
from catviz.core.assets import trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.core.topics import COLOR_TOPIC, DEPTH_TOPIC, ODOM_TOPIC
from catviz.drive.run import default_constant_map
from catviz.drive.trial import (
    PLAN_TOPIC,
    TrialConfig,
    TrialResult,
    drive_trial,
    footprint_on_hazard,
    goal_x,
    integrate,
    route_exists,
)
from catviz.drive.trials import default_arms, run_trials, trial_starts, trials_tables, wilson
from catviz.planner.grid import Command
from catviz.profiles import load_profiles
from catviz.replay import Sink, run_replay
from catviz.synth.scenes import build_scene
from tests._cli import catviz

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
    assert trial.perception_steps == 4  # the grid's map every 3rd step: 0, 3, 6, 9
    assert trial.distance_m == pytest.approx(speed * 2.0)
    assert trial.crossing_steps == 0 and trial.turn_steps == 0


def test_the_paper_pursuit_drives_on_a_map_every_step():
    config = TrialConfig("flat", 0, "legged", "gt", RATE_HZ, 1.0, planner="pursuit")
    result = drive_trial(config, None)
    assert result.steps == 5 and result.perception_steps == 5
    assert result.distance_m == pytest.approx(load_profiles()["legged"].planner.speed_mps)


def test_motion_arcs_and_turns_on_the_spot():
    x, y, yaw = integrate(0.0, 0.0, 0.0, Command(1.0, 0.0), 0.5)
    assert (x, y, yaw) == pytest.approx((0.5, 0.0, 0.0))
    x, y, yaw = integrate(1.0, 2.0, 0.3, Command(0.0, 1.0), 0.5)
    assert (x, y, yaw) == pytest.approx((1.0, 2.0, 0.8))
    # a quarter circle of radius 2 to the left
    x, y, yaw = integrate(0.0, 0.0, 0.0, Command(1.0, 0.5), np.pi)
    assert (x, y, yaw) == pytest.approx((2.0, 2.0, np.pi / 2))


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
    for topic in (COLOR_TOPIC, DEPTH_TOPIC):
        assert counts[topic] == 4, topic  # perception updates
    assert counts[PLAN_TOPIC] == 10  # a plan every control step
    assert counts[ODOM_TOPIC] == 11  # and the final pose
    assert np.all(np.diff(xs) > 0) and xs[-1] == pytest.approx(1.6, abs=0.01)


def test_the_trial_bag_replays_with_the_recordings_topics(trial, tmp_path):
    stats = run_replay(
        trial.bag, ReplayConfig(), Sink("save", str(tmp_path / "t.rrd")), show_progress=False
    ).stats
    assert stats.frames_shown == 4 and stats.frames_synced == 4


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


def test_a_start_behind_forest_trails_root_ridge_leaves_wheels_no_way_to_the_goal():
    # layout 3003: the 7 cm ridge (wheeled max step 5 cm) lies across the trail behind
    # x = 0, so a wheeled start 3 m back cannot reach the goal; a legged one can
    scene = build_scene("forest-trail", 3003)
    wheeled, legged = load_profiles()["wheeled"], load_profiles()["legged"]
    goal = goal_x(scene)
    assert not route_exists(scene, wheeled, -3.0, 0.0, goal)
    assert route_exists(scene, legged, -3.0, 0.0, goal)
    assert route_exists(scene, wheeled, 0.0, 0.0, goal)
    starts = trial_starts("forest-trail", 3003, 3, [wheeled, legged])
    assert starts == trial_starts("forest-trail", 3003, 3, [wheeled, legged])  # seeded
    for s in starts:
        assert route_exists(scene, wheeled, -s.back_m, s.y_m, goal)
        assert abs(s.y_m) <= 0.6 and abs(s.yaw_deg) <= 10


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
    """The error comes before the renderer or the model loads and before --out is
    written."""
    out = tmp_path / "drives"
    result = catviz("drive", *args, "--out", out)
    assert result.returncode == 2 and message in result.stderr, (result.stdout, result.stderr)
    assert not out.exists() or not any(out.iterdir())


def test_cli_drive_errors_are_one_line(tmp_path):
    out = str(tmp_path / "drives")
    run = catviz("drive", "--scene", "moon", "--out", out)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"error: {run.stderr.split('error: ', 1)[1].strip()}"
    ]
    assert "unknown catworld scene 'moon'" in run.stderr


def test_cli_drive_runs_and_says_where_the_bag_is(tmp_path):
    rrd = tmp_path / "routes.rrd"
    out = catviz(
        "drive",
        "--scene",
        "flat",
        "--seed",
        "0",
        "--profile",
        "wheeled,legged",
        "--map",
        "gt",
        "--timeout",
        "0.6",
        "--out",
        tmp_path,
        "--rrd",
        rrd,
        "--no-progress",
    )
    assert out.returncode == 0, out.stderr
    assert "timeout after 0.6 s" in out.stdout and "catviz replay" in out.stdout
    for profile in ("wheeled", "legged"):
        assert (tmp_path / f"drive_flat-s0_{profile}_gt" / "metadata.yaml").is_file()
    # both drives from above, read back with Rerun's reader: 3 steps and the final pose
    temporal, static = rows_per_entity(rrd)
    assert static["/routes/terrain"] >= 1 and static["/routes/goal"] == 1
    for profile in ("wheeled", "legged"):
        assert static[f"/routes/{profile}/untraversable"] >= 1
        assert temporal[f"/routes/{profile}/driven"] == 4
        assert temporal[f"/routes/{profile}/robot"] == 4
    assert not list(tmp_path.glob(".*partial*"))


def test_wilson_intervals_match_the_textbook_values():
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def test_trials_tables_count_successes_failure_reasons_and_targets():
    def result(profile, m, outcome, y=0.0, planner="grid"):
        return TrialResult(
            TrialConfig("street-kerb", 3000, profile, m, start_y_m=y, planner=planner),
            outcome,
            10.0,
            5.0,
            50,
            0,
        )

    results = [
        *(result("wheeled", "gt", "success", y) for y in (0.1, 0.2, 0.3, 0.4)),
        *(
            result("wheeled", "cat", o, y)
            for o, y in zip(
                ["success", "success", "success", "hazard"], (0.1, 0.2, 0.3, 0.4), strict=True
            )
        ),
        *(
            result("wheeled", "uniform", o, y)
            for o, y in zip(
                ["hazard", "hazard", "stuck", "success"], (0.1, 0.2, 0.3, 0.4), strict=True
            )
        ),
        result("legged", "gt", "success"),
        result("legged", "cat", "timeout"),
        result("legged", "uniform", "success"),
        result("wheeled", "gt", "stuck", 0.5, planner="pursuit"),
    ]
    arms = default_arms(["gt", "cat", "uniform"], "grid", ["gt"])
    assert [a.label for a in arms][-1] == "ground truth (pursuit)"
    summary, targets, breakdown = trials_tables(results, arms, ["wheeled", "legged"])
    rows = {r[0]: r[1:] for r in summary.rows}
    assert rows["CAT"][0] == "75% [30%–95%] 3/4 (hazard 1)"
    assert rows["uniform capability"][0].startswith("25% [5%–70%] 1/4 (hazard 2, stuck 1)")
    assert rows["ground truth (pursuit)"][0] == "0% [0%–79%] 0/1 (stuck 1)"
    assert rows["CAT"][2] == "60% [23%–88%] 3/5"  # both profiles
    got = {r[0]: r[1:] for r in targets.rows}
    assert got["CAT - ground truth, wheeled"] == ["-25", "-10", "missed"]
    assert got["CAT - ground truth, legged"] == ["-100", "-10", "missed"]
    assert got["CAT - uniform capability, wheeled"] == ["+50", "+20", "met"]
    assert got["CAT - uniform capability, all"] == ["+20", "+20", "met"]
    assert breakdown.rows[0][:3] == ["street-kerb", "wheeled", "100% [51%–100%] 4/4"]
    assert any("with the geometry layer" in n for n in summary.notes)
    alone = [TrialResult(replace(r.config, geometry=False), *_rest(r)) for r in results]
    assert any("the map alone" in n for n in trials_tables(alone, arms, ["wheeled"])[0].notes)


def _rest(r: TrialResult) -> tuple:
    return (r.outcome, r.time_s, r.distance_m, r.steps, r.crossing_steps)


def test_a_trial_without_the_geometry_layer_is_named_and_filed_apart():
    with_layer = TrialConfig("street-kerb", 3000, "wheeled", "cat")
    alone = replace(with_layer, geometry=False)
    assert alone.name == with_layer.name + "_nogeo"
    # the pursuit never had the layer: one name either way
    pursuit = replace(with_layer, planner="pursuit")
    assert replace(pursuit, geometry=False).name == pursuit.name


def test_cli_trials_write_the_table_and_resume(tmp_path):
    out = tmp_path / "trials"
    args = [
        "drive",
        "--trials",
        "--scenes",
        "flat",
        "--layouts",
        "1",
        "--seed",
        "0",
        "--maps",
        "gt,constant",
        "--pursuit-maps",
        "gt",
        "--timeout",
        "0.6",
        "--out",
        str(out),
        "--no-progress",
    ]
    first = catviz(*args)
    assert first.returncode == 0, first.stderr
    assert "6 trials: 0 kept" in first.stdout
    for name in ("trials.md", "trials.csv", "trials.json", "trials-runs.json"):
        assert (out / name).is_file()
    assert len(list((out / "runs").glob("*.json"))) == 6
    table = json.loads((out / "trials.json").read_text())
    cells = table["cells"]
    assert cells["flat/wheeled/grid/gt"]["trials"] == 1
    assert cells["flat/wheeled/grid/gt"]["failures"]["timeout"] == 1  # 9.5 m in 0.6 s
    assert cells["flat/legged/pursuit/gt"]["wilson95"] == pytest.approx([0.0, 0.7935], abs=1e-4)
    # a rerun drives nothing; without runs/ it reads the records back from trials-runs.json
    shutil.rmtree(out / "runs")
    lines: list[str] = []
    run_trials(
        ["flat"],
        0,
        1,
        1,
        ["wheeled", "legged"],
        default_arms(["gt", "constant"], "grid", ["gt"]),
        out,
        checkpoint=None,
        constant_map=default_constant_map(trained_checkpoint()),
        timeout_s=0.6,
        rate_hz=5.0,
        progress=False,
        log=lines.append,
    )
    assert lines == ["6 trials: 6 kept from " + str(out / "runs") + ", 0 to drive"]
    assert json.loads((out / "trials.json").read_text())["cells"] == cells
