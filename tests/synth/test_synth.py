"""catworld: determinism, depth correctness, ground-truth consistency, bag round trip.

Real renders and real bags (small: a few frames at 320x240), read back with rosbags'
AnyReader and with catviz's own reader.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from catviz.catalog import (
    BUNDLED_RUNS,
    DEFAULT_DEMO_RECORDING,
    HELD_OUT_SCENE,
    SPLIT_SEED_BASE,
    TEST_SPLIT,
    TRAIN_SCENES,
    default_split_dir,
    split_of_run_name,
    split_runs,
)
from catviz.cli.synth import synth as synth_command
from catviz.core.errors import CatvizError
from catviz.core.terrain import GT_CLASSES, PERSON, SKY
from catviz.core.topics import (
    CAMERA_FRAME,
    CAMERA_INFO_TOPIC,
    COLOR_TOPIC,
    DEPTH_TOPIC,
    GT_SEMANTIC_TOPIC,
    METADATA_TOPIC,
    ODOM_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    gt_traversable_topic,
)
from catviz.geometry.transforms import R_BODY_OPTICAL, make_T, rpy_to_matrix
from catviz.profiles import PROFILE_NAMES, load_profiles
from catviz.synth import DEFAULT_DURATION_S
from catviz.synth.batch import select_runs, split_configs, write_manifest
from catviz.synth.events import Pedestrian
from catviz.synth.groundtruth import (
    CLASS_MARGIN,
    CLASS_MIN_TRAVERSABILITY,
    step_height,
    traversable_cells,
    traversable_mask,
)
from catviz.synth.preview import PREVIEW_VIEWS, write_preview
from catviz.synth.recorder import ODOM_HZ, RunConfig, _event_list, _place_pedestrians, record
from catviz.synth.renderer import CameraModel, render
from catviz.synth.scenes import CLS, SCENE_NAMES, build_scene
from catviz.synth.sensor import DepthModel, noisy_depth
from catviz.synth.trajectories import locomotion_for, plan_trajectory, plan_xy, route_key

SEED = 7
PROFILES = load_profiles()
LEGGED_ONLY = ("mud", "stairs", "rocks")  # traversable for the legged robot only


def _view(scene_name: str) -> tuple:
    """Scene and camera pose (T_world_cam) of the contact-sheet view of a scene."""
    robot, t = PREVIEW_VIEWS[scene_name]
    scene = build_scene(scene_name, SEED)
    prof = PROFILES[robot]
    traj = plan_trajectory(
        scene, scene.routes[route_key(robot)], robot, prof.footprint_width_m, t + 1
    )
    return scene, traj.pose(t) @ prof.T_base_cam


# ------------------------------------------------------------------------ determinism


def test_same_seed_renders_identically_and_another_seed_differs() -> None:
    builder = build_scene.__wrapped__  # bypass the cache: really build twice
    a, b = builder("stairs-plaza", SEED), builder("stairs-plaza", SEED)
    assert np.array_equal(a.height, b.height) and np.array_equal(a.classes, b.classes)
    _, T = _view("stairs-plaza")
    cam = CameraModel(width=160, height=120, fx=115, fy=115, cx=79.5, cy=59.5)
    ra, rb = render(a, cam, T), render(b, cam, T)
    for field in ("rgb", "depth", "semantic", "cell"):
        assert np.array_equal(getattr(ra, field), getattr(rb, field), equal_nan=True), field
    da = noisy_depth(ra.depth, cam.fx, DepthModel(), np.random.default_rng(1))
    db = noisy_depth(rb.depth, cam.fx, DepthModel(), np.random.default_rng(1))
    assert np.array_equal(da, db)
    other = builder("stairs-plaza", SEED + 1)  # the trees move
    assert not np.array_equal(a.classes, other.classes)


def test_same_seed_gives_byte_identical_bags(tmp_path: Path) -> None:
    config = RunConfig("stairs-plaza", "legged", SEED, frames=2)
    first = record(config, tmp_path / "a")
    second = record(config, tmp_path / "b")
    files = sorted(p.name for p in first.iterdir())
    assert files == ["metadata.yaml", "stairs-plaza_legged.mcap"]
    for name in files:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    # Re-recording over an existing bag replaces it in place and leaves no temporary files.
    record(config, tmp_path / "a")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["stairs-plaza_legged"]


# ------------------------------------------------------------------------ depth


@pytest.mark.parametrize(("height_m", "pitch_deg"), [(0.5, 12.0), (0.6, 20.0)])
def test_flat_ground_depth_matches_the_analytic_depth_per_row(
    height_m: float, pitch_deg: float
) -> None:
    """On the plane z = 0 a camera at height h pitched down by θ sees, in pixel row v,
    z-depth h / (sin θ + cos θ (v - cy) / fy), the same across the row."""
    scene = build_scene("flat", SEED)
    cam = CameraModel()
    theta = np.radians(pitch_deg)
    T_world_cam = make_T(rpy_to_matrix(0.0, theta, 0.0) @ R_BODY_OPTICAL, [0.0, 0.0, height_m])
    clean = render(scene, cam, T_world_cam)
    rows = np.arange(cam.height)
    denom = np.sin(theta) + np.cos(theta) * (rows - cam.cy) / cam.fy
    ground_rows = denom > 0.02  # rows that see the ground within the render distance
    expected = height_m / denom[ground_rows]
    # The clean render is exact (up to float32) on every ground pixel.
    got = clean.depth[ground_rows]
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, np.repeat(expected[:, None], cam.width, 1), rtol=2e-4)
    # Rows above the horizon are sky.
    assert np.all(clean.semantic[denom <= 0] == SKY.id)

    # The sensor: per row, the median measurement lies within the noise and quantisation
    # of the analytic depth, and the spread grows with range as the model says.
    model = DepthModel()
    mm = noisy_depth(clean.depth, cam.fx, model, np.random.default_rng(0))
    fb = cam.fx * model.baseline_m
    checked = 0
    for row, z in zip(rows[ground_rows], expected, strict=True):
        if not model.min_range_m <= z <= model.max_range_m * 0.8:
            continue
        values = mm[row][mm[row] > 0] / 1000.0
        assert len(values) > 0.8 * cam.width, f"row {row}: too many invalid pixels"
        quant = z * z * model.disparity_step_px / fb
        sigma = model.sigma_m(z, cam.fx)
        assert abs(np.median(values) - z) <= quant + 3 * sigma + 0.001, f"row {row}, z={z:.2f}"
        checked += 1
    assert checked > 50
    # Far away is noisier than near (error grows with range).
    near_row = rows[ground_rows][np.argmin(np.abs(expected - 1.0))]
    far_row = rows[ground_rows][np.argmin(np.abs(expected - 6.0))]
    err = lambda r, z: np.std(mm[r][mm[r] > 0] / 1000.0 - z)  # noqa: E731
    assert err(far_row, 6.0) > 5 * err(near_row, 1.0)


def test_sky_and_far_pixels_are_invalid_depth() -> None:
    scene, T = _view("rocky-passage")
    cam = CameraModel()
    clean = render(scene, cam, T)
    mm = noisy_depth(clean.depth, cam.fx, DepthModel(), np.random.default_rng(0))
    assert np.all(mm[clean.semantic == SKY.id] == 0)
    far = np.nan_to_num(clean.depth, nan=np.inf) > DepthModel().max_range_m + 0.5
    assert np.all(mm[far] == 0)


# ------------------------------------------------------------------------ ground truth


def test_stairs_are_untraversable_for_wheeled_and_traversable_for_legged() -> None:
    scene = build_scene("stairs-plaza", SEED)
    stairs = scene.classes == CLS["stairs"]
    assert stairs.sum() > 1000
    assert not traversable_cells(scene, PROFILES["wheeled"])[stairs].any()
    assert traversable_cells(scene, PROFILES["legged"])[stairs].mean() > 0.8
    # The same through the camera: the stairs in view are red for wheels, blue for legs.
    scene, T = _view("stairs-plaza")
    clean = render(scene, CameraModel(), T)
    in_view = clean.semantic == CLS["stairs"]
    assert in_view.sum() > 500
    assert np.all(traversable_mask(scene, PROFILES["wheeled"], clean.cell)[in_view] == 0)
    assert (traversable_mask(scene, PROFILES["legged"], clean.cell)[in_view] == 255).mean() > 0.8


def test_trees_walls_sky_and_people_are_traversable_for_no_one() -> None:
    scene = build_scene("forest-trail", SEED)
    trees = scene.classes == CLS["tree"]
    assert trees.sum() > 100
    for name in PROFILE_NAMES:
        assert not traversable_cells(scene, PROFILES[name])[trees].any(), name
    plaza = build_scene("stairs-plaza", SEED)
    walls = plaza.classes == CLS["wall"]
    for name in PROFILE_NAMES:
        assert not traversable_cells(plaza, PROFILES[name])[walls].any(), name
    cell = np.full((2, 2), -1, np.int32)  # what the renderer gives sky and person pixels
    assert not traversable_mask(scene, PROFILES["legged"], cell).any()


def test_geometry_matters_roots_block_small_wheels_but_not_legs() -> None:
    scene = build_scene("forest-trail", SEED)
    # The root ridge: dirt (a shared class) 7 cm above its surroundings (the step rule).
    steps = step_height(scene)
    dirt = scene.classes == CLS["dirt"]
    behind_start = np.broadcast_to(
        scene.x0 + scene.res * np.arange(scene.shape[1]) < -0.5, scene.shape
    )  # the ridge lies behind the common start
    root = dirt & behind_start & (steps > 0.06) & (steps < 0.09)
    assert root.sum() > 100
    assert not traversable_cells(scene, PROFILES["wheeled"])[root].any()
    assert traversable_cells(scene, PROFILES["legged"])[root].mean() > 0.9


@pytest.mark.parametrize("seed", [SEED, 1001])
def test_kerb_is_a_step_for_wheels_and_legged_only(seed: int) -> None:
    """A step over a profile's max_step_m is not traversable for it: the kerb blocks the
    wheeled robot (and is class stairs: legged-only), the dropped kerb's ramp does not."""
    scene = build_scene("street-kerb", seed)
    kerb = scene.classes == CLS["stairs"]
    assert kerb.sum() > 500
    kerb_ob = scene.obstacles[0]
    xs = scene.x0 + scene.res * np.arange(scene.shape[1])
    front = kerb & (np.abs(xs - kerb_ob.x0) < 0.05)[None, :]  # the riser, whatever the class
    steps = step_height(scene)
    assert front.sum() > 100
    assert (steps[front] > PROFILES["wheeled"].max_step_m).all()
    assert (steps[kerb] <= PROFILES["legged"].max_step_m).all()
    assert not traversable_cells(scene, PROFILES["wheeled"])[kerb].any()
    assert traversable_cells(scene, PROFILES["legged"])[kerb].mean() > 0.9
    for name in ("differential", "atv"):  # no wheeled profile climbs stairs
        assert not traversable_cells(scene, PROFILES[name])[kerb].any(), name
    iy, ix = scene.cell_of(
        np.array([kerb_ob.x0 - 0.4, kerb_ob.x1 + 0.05]), np.array([kerb_ob.lane_y] * 2)
    )
    assert traversable_cells(scene, PROFILES["wheeled"])[iy, ix].all()  # the ramp


def test_no_class_sits_on_the_training_demotion_threshold() -> None:
    """A value near 0.4 is kept as a positive or demoted by a segmenter's rounding, while
    the ground truth (0.5) refuses it: the car's dirt 0.4 taught it catworld's dirt trails."""
    from catviz.train.settings import LossConfig

    below = LossConfig().demote_below
    for name, prof in PROFILES.items():
        for cls, v in zip(CLS, prof.traversability, strict=True):
            assert v <= below - CLASS_MARGIN + 1e-6 or v >= below + CLASS_MARGIN, (name, cls, v)


def test_no_class_passes_the_ground_truth_rule_by_a_hair() -> None:
    for name, prof in PROFILES.items():
        for cls, v in zip(CLS, prof.traversability, strict=True):
            # float32 vectors: 0.4 is 0.09999999 from 0.5
            assert abs(v - CLASS_MIN_TRAVERSABILITY) >= CLASS_MARGIN - 1e-6, (name, cls, v)
    ok = {
        name: {
            c for c, v in zip(CLS, p.traversability, strict=True) if v >= CLASS_MIN_TRAVERSABILITY
        }
        for name, p in PROFILES.items()
    }
    assert {"paved", "dirt", "grass", "gravel"} <= ok["wheeled"] & ok["legged"]
    assert ok["legged"] - ok["wheeled"] == set(LEGGED_ONLY)
    assert ok["wheeled"] <= ok["legged"]


# ------------------------------------------------------------------------ layouts, routes


@pytest.mark.parametrize("name", ["street-kerb", "mud-field"])
def test_new_scenes_are_deterministic_per_seed(name: str) -> None:
    builder = build_scene.__wrapped__
    a, b = builder(name, SEED), builder(name, SEED)
    assert np.array_equal(a.height, b.height) and np.array_equal(a.classes, b.classes)
    assert a.routes == b.routes and a.obstacles == b.obstacles


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_every_scene_builds_a_different_layout_per_seed(name: str) -> None:
    a, b = build_scene(name, SEED), build_scene(name, 1001)
    assert not np.array_equal(a.classes, b.classes)
    assert a.routes["wheeled"] != b.routes["wheeled"]
    xa = [(o.x0, o.x1, o.side) for o in a.obstacles]
    xb = [(o.x0, o.x1, o.side) for o in b.obstacles]
    assert len(xa) == 2 and xa != xb  # obstacle positions and depths move with the seed


def _cells_along(scene, robot: str, duration: float = DEFAULT_DURATION_S):
    """Cells under the centre of a robot's planned route: (t, iy, ix, yaw)."""
    t, x, y, yaw, _ = plan_xy(scene.routes[robot], locomotion_for(robot))
    keep = t <= duration
    iy, ix = scene.cell_of(x[keep], y[keep])
    return t[keep], x[keep], y[keep], yaw[keep], iy, ix


@pytest.mark.parametrize("name", SCENE_NAMES)
@pytest.mark.parametrize("seed", [SEED, 1002])
def test_paired_routes_legged_crosses_wheeled_faces_then_detours(name: str, seed: int) -> None:
    scene = build_scene(name, seed)
    wheeled_ok = traversable_cells(scene, PROFILES["wheeled"])
    legged_ok = traversable_cells(scene, PROFILES["legged"])
    legged_only_cls = np.isin(scene.classes, [CLS[c] for c in LEGGED_ONLY])
    # Both robots start from the same start, facing the same way.
    w0, l0 = scene.routes["wheeled"].legs[0].points, scene.routes["legged"].legs[0].points
    assert w0[0] == l0[0] and np.sign(w0[1][0] - w0[0][0]) == np.sign(l0[1][0] - l0[0][0])

    # The legged route stays on legged ground and crosses every legged-only obstacle
    # (within the recording's 12 s).
    _, _, _, _, iy, ix = _cells_along(scene, "legged")
    assert legged_ok[iy, ix].all()
    crossed = {int(c) for c in scene.classes[iy, ix][legged_only_cls[iy, ix]]}
    assert crossed == {CLS[o.cls] for o in scene.obstacles} and len(crossed) >= 2
    assert (~wheeled_ok[iy, ix]).sum() > 50

    # The wheeled route (all of it) never touches a cell it cannot traverse ...
    t, x, y, yaw, iy, ix = _cells_along(scene, "wheeled", duration=1e9)
    assert wheeled_ok[iy, ix].all() and not legged_only_cls[iy, ix].any()
    # ... and before each obstacle it faces it from close by for over a second
    # (approaching, then waiting), within the recording.
    dt = t[1] - t[0]
    for ob in scene.obstacles:
        y_lo, y_hi = ob.y_range(20.0)
        facing = (
            (x < ob.x0)
            & (x > ob.x0 - 3.0)
            & (np.cos(yaw) > 0.9)
            & (y > y_lo)
            & (y < y_hi)
            & (t <= DEFAULT_DURATION_S)
        )
        assert facing.sum() * dt > 1.0, (ob.cls, facing.sum() * dt)
    first = scene.obstacles[0]
    y_lo, y_hi = first.y_range(20.0)
    facing_first = (x < first.x0) & (np.cos(yaw) > 0.9) & (y > y_lo) & (y < y_hi)
    assert facing_first.sum() * dt > 2.5  # the whole approach from the start


def test_training_scenes_teach_the_contrast() -> None:
    """Every training scene type has at least two legged-only classes next to shared
    ground, gravel among it."""
    for name in TRAIN_SCENES:
        scene = build_scene(name, SEED)
        present = {c for c, i in CLS.items() if (scene.classes == i).sum() > 2000}
        assert len(present & set(LEGGED_ONLY)) >= 2, (name, present)
        assert "gravel" in present, name
        assert len(present & {"paved", "dirt", "grass"}) >= 1, name
    rocky = build_scene("rocky-passage", SEED)
    assert (rocky.classes == CLS["wall"]).sum() > (rocky.classes == CLS["rocks"]).sum()


# ------------------------------------------------------------------------ splits


def test_splits_are_deterministic_disjoint_and_hold_out_a_scene_type() -> None:
    runs = {s: split_runs(s, 3) for s in ("train", "val", "test")}
    assert split_runs("train", 3) == runs["train"]
    seeds = {s: {r.seed for r in rs} for s, rs in runs.items()}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"])
    assert not (seeds["val"] & seeds["test"])
    for s in ("train", "val"):
        assert {r.scene for r in runs[s]} == set(TRAIN_SCENES)
        assert HELD_OUT_SCENE not in {r.scene for r in runs[s]}
    assert {r.scene for r in runs["test"]} == {*TRAIN_SCENES, HELD_OUT_SCENE}
    assert len(runs["train"]) == len(TRAIN_SCENES) * 3 * 2
    names = [r.name for r in runs["train"]]
    assert len(set(names)) == len(names) and "street-kerb-s1001_legged" in names
    for s, rs in runs.items():
        assert all(split_of_run_name(r.name) == s for r in rs)
    assert split_of_run_name("rocky-passage-s1000_wheeled") == "test"
    assert split_of_run_name("stairs-plaza_legged") is None
    assert default_split_dir("val").parts[-3:] == ("catviz", "catworld", "val")
    with pytest.raises(CatvizError, match="train, val, test"):
        split_configs("dev", 3, 12.0, 10.0, None)


def test_split_run_is_named_and_labelled_with_its_split(tmp_path: Path) -> None:
    config = split_configs("val", 1, DEFAULT_DURATION_S, 10.0, 1)[2]  # forest-trail
    path = record(config, tmp_path)
    assert path.name == f"forest-trail-s{SPLIT_SEED_BASE['val']}_wheeled"
    with AnyReader([path]) as reader:
        conn = next(c for c in reader.connections if c.topic == METADATA_TOPIC)
        _, _, raw = next(reader.messages(connections=[conn]))
        meta = json.loads(reader.deserialize(raw, conn.msgtype).data)
    assert (meta["split"], meta["seed"], meta["catworld_version"]) == ("val", 2000, 2)
    manifest = json.loads(write_manifest(tmp_path, "val", [config]).read_text())
    assert manifest["runs"][0]["name"] == path.name
    assert manifest["held_out_scene"] == HELD_OUT_SCENE


# ------------------------------------------------------------------------ bags


def test_bag_round_trip_topics_counts_and_encodings(tmp_path: Path) -> None:
    n = 4
    config = RunConfig("stairs-plaza", "legged", SEED, frames=n)
    path = record(config, tmp_path)
    duration = n / config.rate_hz
    n_odom = int(np.floor(duration * ODOM_HZ)) + 1
    expected = {
        COLOR_TOPIC: ("sensor_msgs/msg/CompressedImage", n),
        DEPTH_TOPIC: ("sensor_msgs/msg/Image", n),
        CAMERA_INFO_TOPIC: ("sensor_msgs/msg/CameraInfo", n),
        GT_SEMANTIC_TOPIC: ("sensor_msgs/msg/Image", n),
        ODOM_TOPIC: ("nav_msgs/msg/Odometry", n_odom),
        TF_TOPIC: ("tf2_msgs/msg/TFMessage", n_odom),
        TF_STATIC_TOPIC: ("tf2_msgs/msg/TFMessage", 1),
        METADATA_TOPIC: ("std_msgs/msg/String", 1),
        **{gt_traversable_topic(p): ("sensor_msgs/msg/Image", n) for p in load_profiles()},
    }
    with AnyReader([path]) as reader:
        got = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert got == expected
        msgs: dict[str, list] = {}
        stamps: list[int] = []
        for conn, t_ns, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
            stamps.append(t_ns)
    assert stamps == sorted(stamps)

    color = msgs[COLOR_TOPIC][0]
    assert "jpeg" in color.format and color.header.frame_id == CAMERA_FRAME
    rgb = cv2.imdecode(color.data, cv2.IMREAD_COLOR)
    assert rgb.shape == (240, 320, 3)
    depth = msgs[DEPTH_TOPIC][0]
    assert (depth.encoding, depth.height, depth.width, depth.step, depth.is_bigendian) == (
        "16UC1",
        240,
        320,
        640,
        0,
    )
    mm = depth.data.view("<u2").reshape(240, 320)
    assert 0 < (mm > 0).mean() < 1 and mm.max() <= 12_500  # some invalid (sky), none > range
    semantic = msgs[GT_SEMANTIC_TOPIC][0]
    assert (semantic.encoding, semantic.step) == ("mono8", 320)
    assert set(np.unique(semantic.data)) <= {c.id for c in GT_CLASSES}
    for p in PROFILE_NAMES:
        mask = msgs[gt_traversable_topic(p)][0]
        assert mask.encoding == "mono8" and set(np.unique(mask.data)) <= {0, 255}
    # Every camera-rate message of one frame shares the colour image's stamp.
    for topic in (DEPTH_TOPIC, CAMERA_INFO_TOPIC, GT_SEMANTIC_TOPIC):
        assert (
            msgs[topic][1].header.stamp == color.header.stamp
            or msgs[topic][0].header.stamp == color.header.stamp
        )
    info = msgs[CAMERA_INFO_TOPIC][0]
    np.testing.assert_allclose(info.k.reshape(3, 3), CameraModel().K)
    odom = msgs[ODOM_TOPIC][0]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    static = msgs[TF_STATIC_TOPIC][0].transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == ("base_link", CAMERA_FRAME)
    meta = json.loads(msgs[METADATA_TOPIC][0].data)
    assert meta["scene"] == "stairs-plaza" and meta["seed"] == SEED and meta["frames"] == n
    assert [c["name"] for c in meta["classes"]] == [c.name for c in GT_CLASSES]
    # Only events that start within these 0.4 s are listed.
    assert all(e["start_s"] < duration for e in meta["events"])
    assert set(meta["ground_truth"]["rules"]) == set(load_profiles())


def test_bag_round_trips_through_the_catviz_reader(tmp_path: Path) -> None:
    from catviz.config import ReplayConfig
    from catviz.io.sync import FrameSource

    path = record(RunConfig("forest-trail", "wheeled", SEED, frames=3), tmp_path)
    source = FrameSource(path, ReplayConfig(), PROFILES["wheeled"].mount)
    assert source.index.metadata is not None and source.index.metadata["robot"] == "wheeled"
    frames = list(source)
    assert len(frames) == 3
    for frame in frames:
        assert frame.depth is not None and frame.depth.dtype == np.float32
        assert np.isnan(frame.depth).any() and np.nanmax(frame.depth) <= 12.5
        assert frame.T_world_cam is not None
        assert GT_SEMANTIC_TOPIC in frame.ground_truth
        assert gt_traversable_topic("legged") in frame.ground_truth


def test_pedestrian_appears_as_person_class() -> None:
    scene = build_scene("forest-trail", SEED)
    route = scene.routes["legged"]
    traj = plan_trajectory(scene, route, "legged", PROFILES["legged"].footprint_width_m, 5.0)
    walker = next(e for e in route.events if isinstance(e, Pedestrian))
    t = walker.start_s + walker.duration_s / 2  # in front of the robot, on its path
    people = _place_pedestrians(route.events, traj).at(scene, t)
    assert len(people) == 1
    clean = render(scene, CameraModel(), traj.pose(t) @ PROFILES["legged"].T_base_cam, people)
    person = clean.semantic == PERSON.id
    assert person.sum() > 200
    assert np.all(clean.cell[person] == -1)  # so never traversable in the ground truth


def test_every_bundled_run_has_all_four_events_within_its_duration() -> None:
    for run in BUNDLED_RUNS:
        scene = build_scene(run.scene, SEED)
        route = scene.routes[route_key(run.robot)]
        traj = plan_trajectory(
            scene, route, run.robot, PROFILES[run.robot].footprint_width_m, DEFAULT_DURATION_S
        )
        events = _event_list(route.events, traj, DEFAULT_DURATION_S)
        kinds = {e["kind"] for e in events}
        assert kinds == {"pedestrian", "exposure_change", "occlusion", "fast_turn"}, run.name
        assert all(0 <= e["start_s"] < e["end_s"] for e in events)


# ------------------------------------------------------------------------ commands


def test_bad_scene_or_robot_names_the_choices() -> None:
    with pytest.raises(CatvizError, match="stairs-plaza, forest-trail, rocky-passage"):
        select_runs("moon-base", "legged", False)
    with pytest.raises(CatvizError, match="wheeled, legged, differential, atv"):
        select_runs("stairs-plaza", "hovercraft", False)
    with pytest.raises(CatvizError, match="nothing to do"):
        synth_command(scene=None, robot=None, all_=False, out=Path("x"), seed=1, preview=None)
    assert len(select_runs(None, None, True)) == len(BUNDLED_RUNS)
    assert select_runs("forest-trail", None, False) == [
        ("forest-trail", "wheeled"),
        ("forest-trail", "legged"),
    ]


def test_bundled_runs_cover_every_scene_with_both_robots_and_a_test_split() -> None:
    for scene in {r.scene for r in BUNDLED_RUNS}:
        robots = {r.robot for r in BUNDLED_RUNS if r.scene == scene}
        assert {"wheeled", "legged"} <= robots
    test_runs = [r for r in BUNDLED_RUNS if r.split == "test"]
    assert {r.robot for r in test_runs} >= {"wheeled", "legged"}
    assert len({r.scene for r in test_runs}) == 1 and TEST_SPLIT
    assert (DEFAULT_DEMO_RECORDING / "metadata.yaml").is_file()


def test_preview_contact_sheet(tmp_path: Path) -> None:
    out = write_preview(tmp_path / "sheet.png", SEED, scenes=("rocky-passage",))
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 5 * 320 + 4 * 4 and img.shape[0] > 240
    with pytest.raises(CatvizError, match="PNG"):
        write_preview(tmp_path / "sheet.jpg", SEED, scenes=("rocky-passage",))
