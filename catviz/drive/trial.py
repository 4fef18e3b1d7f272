"""One closed-loop trial in catworld: the robot drives on its own map.

Every control step (``1 / rate_hz`` s) renders the RGB-D view from the robot's current
pose, makes the profile's map (the CAT model, its semantic prior alone, or the ground
truth), plans on it with the greedy pure pursuit (:mod:`catviz.planner`) and moves the
base along the planned curvature for one step at the profile's speed. The base stays on
the ground (height from the scene, roll and pitch left at 0: the camera's pose is what
the planner needs). The trial ends with one outcome:

- ``success``: the base reached the scene's goal region (past the end of its course);
- ``hazard``: the base entered ground the profile cannot traverse, by the scene's
  ground truth (class, step height and slope over the profile's limits);
- ``stuck``: no reachable target for ``STUCK_S`` seconds in a row;
- ``left scene``: the base left the scene's grid;
- ``timeout``: none of the above within ``timeout_s``.

Every step is written as a ROS 2 bag with the same topics as the bundled recordings
(colour, depth, camera info, odometry, TF, ground truth) plus the plan on
``/catviz/plan`` (nav_msgs/Path in ``odom``), so ``catviz replay`` shows a trial like
any other run.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from catviz.config import ReplayConfig
from catviz.errors import CatvizError
from catviz.geometry.camera import CameraModel, millimetres_to_metres
from catviz.paths import child_path
from catviz.pipeline import footprint_for
from catviz.planner.pursuit import Plan, advance, plan_on_map
from catviz.profiles import RobotProfile, load_profiles
from catviz.synth.groundtruth import rules_for, traversable_cells, traversable_mask
from catviz.synth.recorder import CATWORLD_VERSION, START_NS, CatworldBag
from catviz.synth.renderer import CameraModel as RenderCamera
from catviz.synth.renderer import render
from catviz.synth.scenes import Scene, build_scene
from catviz.synth.sensor import ColorModel, DepthModel, noisy_depth, sensor_rgb
from catviz.topics import CAMERA_FRAME, gt_traversable_topic

PLAN_TOPIC = "/catviz/plan"
MAP_SOURCES = ("cat", "prior", "gt")
STUCK_S = 3.0
GOAL_MARGIN_M = 0.5  # the goal region starts this far before the end of the course
BODY_LENGTH_M = 0.5  # the base's length checked against the ground truth
CENTRE_SAMPLES = 3  # front, centre, back
MapFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TrialConfig:
    """One trial: scene and layout seed, profile, which map it drives on, the control
    rate (Hz), the time limit (s), the start offset to the left (m, world y) and the
    start's distance before the course's start (m: the routes start at x = 0, facing
    the first obstacle; a start further back lets the planner see it coming)."""

    scene: str
    seed: int
    profile: str
    map_source: str = "cat"
    rate_hz: float = 5.0
    timeout_s: float = 40.0
    start_y_m: float = 0.0
    start_back_m: float = 0.0

    @property
    def name(self) -> str:
        y = f"_y{self.start_y_m:+.1f}" if self.start_y_m else ""
        x = f"_back{self.start_back_m:.1f}" if self.start_back_m else ""
        return f"drive_{self.scene}-s{self.seed}{x}{y}_{self.profile}_{self.map_source}"


@dataclass
class TrialResult:
    """What happened, with the trial's bag (None when not written)."""

    config: TrialConfig
    outcome: str
    time_s: float
    distance_m: float
    steps: int
    crossing_steps: int  # steps whose planned arc crossed ground the map masks
    bag: Path | None = None

    def to_dict(self) -> dict:
        return {
            **asdict(self.config),
            "outcome": self.outcome,
            "time_s": self.time_s,
            "distance_m": self.distance_m,
            "steps": self.steps,
            "crossing_steps": self.crossing_steps,
            "bag": None if self.bag is None else self.bag.name,
        }


def goal_x(scene: Scene) -> float:
    """The goal region is ``x >= goal_x``: past the end of the scene's course (where its
    shortest route ends, less :data:`GOAL_MARGIN_M`)."""
    ends = [route.legs[-1].points[-1][0] for route in scene.routes.values()]
    return min(ends) - GOAL_MARGIN_M


def base_pose(scene: Scene, x: float, y: float, yaw: float, profile: RobotProfile) -> np.ndarray:
    """T_world_base on the ground at (x, y) heading ``yaw`` (roll and pitch 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, float(scene.height_at(x, y)) + profile.ground_offset_m]
    return T


def footprint_on_hazard(
    scene: Scene, profile: RobotProfile, x: float, y: float, yaw: float
) -> bool:
    """Whether the base's centre line (front, centre and back of a
    :data:`BODY_LENGTH_M` body) stands on a cell the profile cannot traverse by the
    ground truth. The centre line, not the whole footprint: each ground-truth cell
    already accounts for the footprint's width (slope over a footprint-wide window, step
    heights spread around each edge, :mod:`catviz.synth.groundtruth`)."""
    grid = traversable_cells(scene, profile)
    along = np.linspace(-BODY_LENGTH_M / 2, BODY_LENGTH_M / 2, CENTRE_SAMPLES)
    iy, ix = scene.cell_of(x + np.cos(yaw) * along, y + np.sin(yaw) * along)
    return not bool(grid[iy, ix].all())


def inside(scene: Scene, x: float, y: float) -> bool:
    ny, nx = scene.shape
    return (
        scene.x0 <= x <= scene.x0 + (nx - 1) * scene.res
        and scene.y0 <= y <= scene.y0 + (ny - 1) * scene.res
    )


def model_map(runner, profile: str, source: str) -> MapFn:
    """``map(rgb, depth_m, gt_mask) -> (N, N)`` on the (T + 1) / 2 scale for ``source``:
    the CAT model's traversability, its semantic prior (segmenter x vector, the modulated
    map) or the ground-truth mask squashed to the model's square."""
    if source == "gt":
        n = 224 if runner is None else runner.out_size

        def gt(rgb, depth, mask):
            return cv2.resize(mask, (n, n), interpolation=cv2.INTER_NEAREST) / 255.0

        return gt
    if runner is None:
        raise CatvizError(f"--map {source} needs a model checkpoint")

    def run(rgb, depth, mask):
        out = runner(rgb, depth, [profile])
        if source == "prior":
            return out.suitability[profile]
        return (out.traversability[profile] + 1.0) / 2.0

    return run


def drive_trial(
    config: TrialConfig,
    out_dir: Path | None,
    runner=None,
    progress: Callable[[int, int], None] | None = None,
    profiles_file: Path | None = None,
) -> TrialResult:
    """Run one trial; with ``out_dir`` write its bag to ``out_dir/<config.name>/``.
    ``profiles_file``: the profiles (geometry, planner, ground-truth rules) to drive with
    (default model/profiles.toml)."""
    if config.map_source not in MAP_SOURCES:
        raise CatvizError(f"--map {config.map_source!r}: choose one of {', '.join(MAP_SOURCES)}")
    if not config.rate_hz > 0 or not config.timeout_s > 0:
        raise CatvizError("--rate and --timeout must be positive")
    profiles = load_profiles(profiles_file)
    if config.profile not in profiles:
        raise CatvizError(f"unknown robot profile {config.profile!r}; known: {', '.join(profiles)}")
    profile = profiles[config.profile]
    scene = build_scene(config.scene, config.seed)
    make_map = model_map(runner, profile.name, config.map_source)
    render_camera = RenderCamera()
    camera = CameraModel(
        render_camera.K,
        np.zeros(5),
        render_camera.width,
        render_camera.height,
        "plumb_bob",
        CAMERA_FRAME,
    )
    footprint = footprint_for(profile, ReplayConfig())
    depth_model, color_model = DepthModel(), ColorModel()
    rng = np.random.default_rng([config.seed, len(config.name)])
    dt = 1.0 / config.rate_hz
    n_steps = round(config.timeout_s * config.rate_hz)
    x, y, yaw = -config.start_back_m, config.start_y_m, 0.0
    goal = goal_x(scene)

    bag = tmp = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        child_path(out_dir, config.name, "trial")  # built from names: never outside --out
        tmp = child_path(out_dir, f".{config.name}.tmp-{os.getpid()}", "trial")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        bag = CatworldBag(tmp / config.name, level=6)
        bag.write_static(
            trial_metadata(config, scene, profiles, render_camera, goal), profile.T_base_cam
        )
    outcome, distance, crossing, stuck_since = "timeout", 0.0, 0, None
    step = 0
    try:
        for step in range(n_steps + 1):
            t = step * dt
            t_ns = START_NS + round(t * 1e9)
            T_world_base = base_pose(scene, x, y, yaw, profile)
            if x >= goal:
                outcome = "success"
            elif not inside(scene, x, y):
                outcome = "left scene"
            elif footprint_on_hazard(scene, profile, x, y, yaw):
                outcome = "hazard"
            if outcome != "timeout" or step == n_steps:
                if bag is not None:
                    bag.write_pose(t_ns, T_world_base, 0.0, 0.0)
                break
            clean = render(scene, render_camera, T_world_base @ profile.T_base_cam)
            rgb = sensor_rgb(clean.rgb, 1.0, color_model, rng)
            depth_mm = noisy_depth(clean.depth, render_camera.fx, depth_model, rng)
            depth = millimetres_to_metres(depth_mm)
            masks = {
                name: traversable_mask(scene, prof, clean.cell) for name, prof in profiles.items()
            }
            plan = plan_on_map(
                make_map(rgb, depth, masks[profile.name]),
                camera,
                profile.T_base_cam,
                depth,
                profile.planner,
                footprint,
                profile.horizon_m,
                heading=(float(np.cos(yaw)), float(-np.sin(yaw))),  # the goal's (+x)
            )
            speed = profile.planner.speed_mps if plan.target_base is not None else 0.0
            if bag is not None:
                bag.write_pose(t_ns, T_world_base, speed, speed * plan.curvature)
                bag.write_camera(
                    t_ns,
                    rgb,
                    depth_mm,
                    render_camera,
                    clean.semantic,
                    masks,
                    color_model.jpeg_quality,
                )
                bag.write_path(PLAN_TOPIC, t_ns, T_world_base @ plan_poses(plan))
            if progress is not None:
                progress(step + 1, n_steps)
            if plan.target_base is None:
                stuck_since = t if stuck_since is None else stuck_since
                if t - stuck_since >= STUCK_S:
                    outcome = "stuck"
                    break
                continue
            stuck_since = None
            crossing += plan.hazard_length_m > 0
            move = advance(plan.curvature, speed * dt)
            x, y = (
                x + np.cos(yaw) * move[0, 3] - np.sin(yaw) * move[1, 3],
                y + np.sin(yaw) * move[0, 3] + np.cos(yaw) * move[1, 3],
            )
            yaw += np.arctan2(move[1, 0], move[0, 0])
            distance += speed * dt
        final = None
        if bag is not None and tmp is not None and out_dir is not None:
            bag.close()
            bag = None
            final = child_path(out_dir, config.name, "trial")
            if final.is_dir() and not final.is_symlink():
                shutil.rmtree(final)
            elif final.exists() or final.is_symlink():
                final.unlink()
            os.replace(tmp / config.name, final)
    finally:
        if bag is not None:
            bag.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return TrialResult(
        config, outcome, round(step * dt, 2), round(distance, 2), step, crossing, final
    )


def plan_poses(plan: Plan) -> np.ndarray:
    """The plan's path as base-frame poses (just the base when it has no target)."""
    return plan.arc_base if plan.target_base is not None else np.eye(4)[None]


def trial_metadata(
    config: TrialConfig,
    scene: Scene,
    profiles: dict[str, RobotProfile],
    camera: RenderCamera,
    goal: float,
) -> dict:
    """The ``/catworld/metadata`` document of a trial: the recordings' keys that replay
    and eval read, and the trial's own settings."""
    return {
        "catworld_version": CATWORLD_VERSION,
        "scene": scene.name,
        "scene_description": scene.description,
        "robot": config.profile,
        "seed": config.seed,
        "split": "test",
        "start_ns": START_NS,
        "camera_rate_hz": config.rate_hz,
        "drive": {**asdict(config), "goal_x_m": goal, "plan_topic": PLAN_TOPIC},
        "ground_truth": {
            "traversable_topics": {p: gt_traversable_topic(p) for p in profiles},
            "traversable_encoding": "mono8, 255 = traversable, 0 = not",
            "rules": {p: asdict(rules_for(prof)) for p, prof in profiles.items()},
        },
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "K": camera.K.ravel().tolist(),
            "frame_id": CAMERA_FRAME,
        },
    }
