"""One closed-loop trial in catworld: the robot drives on its own map.

Every control step (``1 / rate_hz`` s) the planner commands a forward speed and a yaw
rate, and the base moves along that arc (or turns on the spot) for one step. Every
``map_every``-th step is also a perception update: the RGB-D view is rendered from the
robot's current pose, the profile's map is made from it (:data:`MAP_SOURCES`) and handed
to the planner:

- ``--planner grid`` (default, :mod:`catviz.planner.grid`): a local grid fused over the
  last seconds of maps and depth, a goal-directed search over it and a controller that
  turns on the spot; between perception updates it plans on the grid it carries;
- ``--planner pursuit`` (:mod:`catviz.planner.pursuit`): the paper's greedy pure pursuit
  toward the goal's direction on the current map alone; it needs a map every step, so
  its default is ``map_every = 1`` (with more it holds the last command in between).

The base stays on the ground (height from the scene, roll and pitch left at 0: the
camera's pose is what the planner needs). The trial ends with one outcome:

- ``success``: the base reached the scene's goal region (past the end of its course);
- ``hazard``: the base entered ground the profile cannot traverse, by the scene's
  ground truth (class, step height and slope over the profile's limits);
- ``stuck``: no path or target for ``STUCK_S`` seconds in a row, or less than
  ``PROGRESS_M`` closer to the goal in ``NO_PROGRESS_S`` seconds;
- ``left scene``: the base left the scene's grid;
- ``timeout``: none of the above within ``timeout_s``.

Every step is written as a ROS 2 bag with the same topics as the bundled recordings
(colour, depth, camera info and ground truth at each perception update; odometry and
TF every control step) plus the plan on ``/catviz/plan`` (nav_msgs/Path in ``odom``),
so ``catviz replay`` shows a trial like any other run.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.paths import child_path
from catviz.core.topics import CAMERA_FRAME, gt_traversable_topic
from catviz.geometry.camera import CameraModel, millimetres_to_metres
from catviz.geometry.trajectory import Footprint
from catviz.pipeline import footprint_for
from catviz.planner.grid import Command, Goal, GridPlanner, StepLimits
from catviz.planner.pursuit import plan_on_map
from catviz.profiles import ProfileSet, RobotProfile
from catviz.synth.groundtruth import rules_for, traversable_cells, traversable_mask
from catviz.synth.recorder import CATWORLD_VERSION, START_NS, CatworldBag
from catviz.synth.renderer import CameraModel as RenderCamera
from catviz.synth.renderer import render
from catviz.synth.scenes import Scene, build_scene
from catviz.synth.sensor import ColorModel, DepthModel, noisy_depth, sensor_rgb

if TYPE_CHECKING:
    from catviz.cat.inference import CATRunner

PLAN_TOPIC = "/catviz/plan"
# cat: the CAT model; prior: its semantic prior alone (segmenter x vector); uniform: the
# same checkpoint with every profile's vector all ones (the paper's "uniform capability":
# only the prototype still tells the profiles apart); constant: one fixed map for every
# frame and profile (the mean training trajectory mask); gt: the ground-truth mask.
MAP_SOURCES = ("cat", "prior", "uniform", "constant", "gt")
MODEL_MAPS = ("cat", "prior", "uniform")  # the maps that run the model
PLANNERS = ("grid", "pursuit")
# Perception updates (render, sensor, map) every this many control steps, per planner:
# the grid carries the map between updates; the pursuit has no memory and plans on each.
MAP_EVERY = {"grid": 3, "pursuit": 1}
STUCK_S = 3.0
NO_PROGRESS_S = 10.0  # stuck when the goal is not PROGRESS_M nearer in this long
PROGRESS_M = 0.25
GOAL_MARGIN_M = 0.5  # the goal region starts this far before the end of the course
BODY_LENGTH_M = 0.5  # the base's length checked against the ground truth
CENTRE_SAMPLES = 3  # front, centre, back
MapFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TrialConfig:
    """One trial: scene and layout seed, profile, which map it drives on, the control
    rate (Hz), the time limit (s), the start offset to the left (m, world y) and the
    start's distance before the course's start (m: the routes start at x = 0, facing
    the first obstacle; a start further back lets the planner see it coming), the
    planner (:data:`PLANNERS`), the control steps per perception update (None: the
    planner's :data:`MAP_EVERY`), the start's heading (degrees from +x) and whether the
    grid planner's geometry layer (steps and slopes from depth) vetoes the map."""

    scene: str
    seed: int
    profile: str
    map_source: str = "cat"
    rate_hz: float = 5.0
    timeout_s: float = 40.0
    start_y_m: float = 0.0
    start_back_m: float = 0.0
    planner: str = "grid"
    map_every: int | None = None
    start_yaw_deg: float = 0.0
    geometry: bool = True

    @property
    def perceive_every(self) -> int:
        """Control steps per perception update."""
        return self.map_every or MAP_EVERY.get(self.planner, 1)

    @property
    def name(self) -> str:
        y = f"_y{self.start_y_m:+.1f}" if self.start_y_m else ""
        x = f"_back{self.start_back_m:.1f}" if self.start_back_m else ""
        a = f"_yaw{self.start_yaw_deg:+.0f}" if self.start_yaw_deg else ""
        p = "" if self.planner == "grid" else f"_{self.planner}"
        p += "" if self.geometry or self.planner != "grid" else "_nogeo"
        return f"drive_{self.scene}-s{self.seed}{x}{y}{a}_{self.profile}_{self.map_source}{p}"


@dataclass
class TrialResult:
    """What happened, with the trial's bag (None when not written)."""

    config: TrialConfig
    outcome: str
    time_s: float
    distance_m: float
    steps: int
    crossing_steps: int  # steps whose plan crossed ground the map masks
    bag: Path | None = None
    turn_steps: int = 0  # steps spent turning on the spot
    perception_steps: int = 0  # perception updates (renders and maps)

    def to_dict(self) -> dict:
        return {
            **asdict(self.config),
            "outcome": self.outcome,
            "time_s": self.time_s,
            "distance_m": self.distance_m,
            "steps": self.steps,
            "crossing_steps": self.crossing_steps,
            "turn_steps": self.turn_steps,
            "perception_steps": self.perception_steps,
            "bag": None if self.bag is None else self.bag.name,
        }

    @classmethod
    def from_dict(cls, d: dict) -> TrialResult:
        """The inverse of :meth:`to_dict` (the bag as its name only)."""
        fields = TrialConfig.__dataclass_fields__
        config = TrialConfig(**{k: v for k, v in d.items() if k in fields})
        return cls(
            config,
            d["outcome"],
            d["time_s"],
            d["distance_m"],
            d["steps"],
            d["crossing_steps"],
            None if d.get("bag") is None else Path(d["bag"]),
            d.get("turn_steps", 0),
            d.get("perception_steps", 0),
        )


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


def route_exists(scene: Scene, profile: RobotProfile, x: float, y: float, goal: float) -> bool:
    """Whether the ground truth leaves ``profile`` a way from (x, y) to the goal region
    (x >= ``goal``): a chain of cells whose every point within half the body's length is
    traversable (so the centre line is on traversable ground at any heading, the trial's
    hazard rule, :func:`footprint_on_hazard`)."""
    free = traversable_cells(scene, profile).astype(np.uint8)
    r = round(BODY_LENGTH_M / 2 / scene.res)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    room = cv2.erode(free, disk, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    _, labels = cv2.connectedComponents(room, connectivity=8)
    iy, ix = scene.cell_of(np.array(x), np.array(y))
    start = labels[int(iy), int(ix)]
    if start == 0:
        return False
    goal_cols = scene.x0 + np.arange(scene.shape[1]) * scene.res >= goal
    return bool((labels[:, goal_cols] == start).any())


def inside(scene: Scene, x: float, y: float) -> bool:
    ny, nx = scene.shape
    return (
        scene.x0 <= x <= scene.x0 + (nx - 1) * scene.res
        and scene.y0 <= y <= scene.y0 + (ny - 1) * scene.res
    )


@dataclass
class MapSources:
    """What the maps other than ``gt`` need: ``runner`` the CAT model (``cat``,
    ``prior``), ``uniform`` the same checkpoint with every vector all ones
    (:func:`uniform_runner`), ``constant`` the fixed (N, N) map on the (T + 1) / 2 scale,
    ``profiles`` the profile set the runners' vectors came from."""

    runner: CATRunner | None = None
    uniform: CATRunner | None = None
    constant: np.ndarray | None = None
    profiles: ProfileSet | None = None  # the profiles it was loaded with, once per process


def uniform_runner(checkpoint: Path, profiles: Mapping[str, RobotProfile]) -> CATRunner:
    """The checkpoint's CAT runner with the vector of every profile in ``profiles``
    replaced by all ones (the paper's "uniform capability" ablation, here on the same
    weights, not retrained): the maps of those profiles can then differ only through
    their prototypes."""
    from catviz.cat.inference import CATRunner

    runner = CATRunner.from_checkpoint(checkpoint)
    ones = np.ones(runner.model.config.num_classes, np.float32)
    runner.model.set_vectors({n: replace(p, traversability=ones) for n, p in profiles.items()})
    return runner


def model_map(sources: MapSources | None, profile: str, source: str) -> MapFn:
    """``map(rgb, depth_m, gt_mask) -> (N, N)`` on the (T + 1) / 2 scale for ``source``
    (:data:`MAP_SOURCES`): the CAT model's traversability, its semantic prior
    (segmenter x vector, the modulated map), the uniform-capability model's
    traversability, the constant map, or the ground-truth mask squashed to the model's
    square."""
    sources = sources or MapSources()
    if source == "gt":
        n = 224 if sources.runner is None else sources.runner.out_size

        def gt(rgb, depth, mask):
            return cv2.resize(mask, (n, n), interpolation=cv2.INTER_NEAREST) / 255.0

        return gt
    if source == "constant":
        if sources.constant is None:
            raise CatvizError("--map constant needs the constant map: pass --constant-map FILE.npy")
        fixed = np.asarray(sources.constant, np.float32)

        def constant(rgb, depth, mask):
            return fixed

        return constant
    runner = sources.uniform if source == "uniform" else sources.runner
    if runner is None:
        raise CatvizError(f"--map {source} needs a model checkpoint")

    def run(rgb, depth, mask):
        out = runner(rgb, depth, [profile])
        if source == "prior":
            return out.suitability[profile]
        return (out.traversability[profile] + 1.0) / 2.0

    return run


@dataclass
class Step:
    """What the planner asks for one control step: the command, the plan's path as
    world (``odom``) poses (M, 4, 4) for the bag, whether it has a path or target,
    whether the plan crosses ground its map masks, and whether it turns on the spot."""

    command: Command
    path_world: np.ndarray
    has_target: bool
    crossing: bool
    turning: bool = False


class PursuitDriver:
    """The paper's greedy pursuit as a trial's planner: a plan on each map toward the
    goal's direction (+x); between maps it holds the last command."""

    def __init__(self, camera: CameraModel, profile: RobotProfile, footprint: Footprint) -> None:
        self.camera, self.profile, self.footprint = camera, profile, footprint
        self.last = Step(Command(0.0, 0.0), np.eye(4)[None], False, False)

    def observe(self, traversability, depth, pose, now_s) -> None:
        x, y, yaw = pose
        p = self.profile
        plan = plan_on_map(
            traversability,
            self.camera,
            p.T_base_cam,
            depth,
            p.planner,
            self.footprint,
            p.horizon_m,
            heading=(math.cos(yaw), -math.sin(yaw)),  # the goal's (+x) in the base frame
        )
        T = pose_matrix(x, y, yaw)
        if plan.target_base is None:
            self.last = Step(Command(0.0, 0.0), T[None], False, False)
            return
        v = p.planner.speed_mps
        self.last = Step(
            Command(v, v * plan.curvature), T @ plan.arc_base, True, plan.hazard_length_m > 0
        )

    def command(self, pose, now_s) -> Step:
        return self.last


class GridDriver:
    """:class:`catviz.planner.grid.GridPlanner` as a trial's planner."""

    def __init__(self, planner: GridPlanner) -> None:
        self.planner = planner

    def observe(self, traversability, depth, pose, now_s) -> None:
        self.planner.observe(traversability, depth, pose, now_s)

    def command(self, pose, now_s) -> Step:
        plan = self.planner.command(pose, now_s)
        path = plan.path_odom if plan.has_path else np.array([pose[:2]])
        return Step(
            plan.command,
            np.stack([pose_matrix(px, py, pose[2]) for px, py in path]),
            plan.has_path,
            plan.crossing,
            plan.turning_in_place,
        )


def pose_matrix(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """A 4 x 4 pose at (x, y, z) heading ``yaw`` (roll and pitch 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [x, y, z]
    return T


def integrate(
    x: float, y: float, yaw: float, command: Command, dt: float
) -> tuple[float, float, float]:
    """The pose after driving ``command`` for ``dt`` seconds (an arc of constant speed
    and yaw rate; a turn on the spot when the speed is 0)."""
    v, w = command.v_mps, command.omega_rps
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw), yaw
    yaw1 = yaw + w * dt
    r = v / w
    return x + r * (math.sin(yaw1) - math.sin(yaw)), y - r * (math.cos(yaw1) - math.cos(yaw)), yaw1


def make_driver(
    config: TrialConfig,
    profile: RobotProfile,
    camera: CameraModel,
    footprint: Footprint,
    goal: float,
) -> PursuitDriver | GridDriver:
    """The trial's planner (:data:`PLANNERS`)."""
    if config.planner == "pursuit":
        return PursuitDriver(camera, profile, footprint)
    return GridDriver(
        GridPlanner(
            camera,
            profile.T_base_cam,
            profile.planner,
            footprint,
            profile.horizon_m,
            Goal((1.0, 0.0), goal),
            body_length_m=BODY_LENGTH_M,
            steps=StepLimits.of(profile) if config.geometry else None,
        )
    )


def drive_trial(
    config: TrialConfig,
    out_dir: Path | None,
    sources: MapSources | None = None,
    progress: Callable[[int, int], None] | None = None,
    profiles: ProfileSet | None = None,
    on_step: Callable[[int, float, tuple[float, float, float], np.ndarray], None] | None = None,
) -> TrialResult:
    """Run one trial; with ``out_dir`` write its bag to ``out_dir/<config.name>/``.
    ``sources``: what the model maps need (:class:`MapSources`); ``profiles``: the
    command's profiles (geometry, planner, ground-truth rules) to drive with (None: those
    of model/profiles.toml); ``on_step(step, t_s, (x, y, yaw), plan)``: called every control
    step with the base's pose in ``odom`` and the plan's world poses (M, 4, 4)."""
    if config.map_source not in MAP_SOURCES:
        raise CatvizError(f"--map {config.map_source!r}: choose one of {', '.join(MAP_SOURCES)}")
    if config.planner not in PLANNERS:
        raise CatvizError(f"--planner {config.planner!r}: choose one of {', '.join(PLANNERS)}")
    if not config.rate_hz > 0 or not config.timeout_s > 0:
        raise CatvizError("--rate and --timeout must be positive")
    if config.perceive_every < 1:
        raise CatvizError("--map-every must be 1 or more")
    profiles = profiles if profiles is not None else ProfileSet.load()
    if config.profile not in profiles:
        raise CatvizError(f"unknown robot profile {config.profile!r}; known: {', '.join(profiles)}")
    profile = profiles[config.profile]
    scene = build_scene(config.scene, config.seed)
    make_map = model_map(sources, profile.name, config.map_source)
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
    x, y, yaw = -config.start_back_m, config.start_y_m, math.radians(config.start_yaw_deg)
    goal = goal_x(scene)
    driver = make_driver(config, profile, camera, footprint, goal)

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
    outcome, distance, crossing, turns, views = "timeout", 0.0, 0, 0, 0
    stuck_since: float | None = None
    best_x, best_at = x, 0.0  # furthest toward the goal so far, and when it improved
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
            elif t - best_at >= NO_PROGRESS_S:
                outcome = "stuck"
            if outcome != "timeout" or step == n_steps:
                if bag is not None:
                    bag.write_pose(t_ns, T_world_base, 0.0, 0.0)
                if on_step is not None:
                    on_step(step, t, (x, y, yaw), T_world_base[None])
                break
            if step % config.perceive_every == 0:
                clean = render(scene, render_camera, T_world_base @ profile.T_base_cam)
                rgb = sensor_rgb(clean.rgb, 1.0, color_model, rng)
                depth_mm = noisy_depth(clean.depth, render_camera.fx, depth_model, rng)
                depth = millimetres_to_metres(depth_mm)
                # every profile's mask goes into the bag; without one only the trial's
                # (its first call per profile builds the scene's slope grid, ~0.3 s)
                masks = {
                    name: traversable_mask(scene, prof, clean.cell)
                    for name, prof in profiles.items()
                    if bag is not None or name == profile.name
                }
                driver.observe(make_map(rgb, depth, masks[profile.name]), depth, (x, y, yaw), t)
                views += 1
                if bag is not None:
                    bag.write_camera(
                        t_ns,
                        rgb,
                        depth_mm,
                        render_camera,
                        clean.semantic,
                        masks,
                        color_model.jpeg_quality,
                    )
            plan = driver.command((x, y, yaw), t)
            command = plan.command if plan.has_target else Command(0.0, 0.0)
            if on_step is not None:
                on_step(step, t, (x, y, yaw), plan.path_world)
            if bag is not None:
                bag.write_pose(t_ns, T_world_base, command.v_mps, command.omega_rps)
                z = T_world_base[2, 3]
                path = plan.path_world.copy()
                path[:, 2, 3] = z  # drawn at the base's height
                bag.write_path(PLAN_TOPIC, t_ns, path)
            if progress is not None:
                progress(step + 1, n_steps)
            if not plan.has_target:
                stuck_since = t if stuck_since is None else stuck_since
                if t - stuck_since >= STUCK_S:
                    outcome = "stuck"
                    break
                continue
            stuck_since = None
            crossing += plan.crossing
            turns += plan.turning
            x, y, yaw = integrate(x, y, yaw, command, dt)
            distance += abs(command.v_mps) * dt
            if x >= best_x + PROGRESS_M:
                best_x, best_at = x, t + dt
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
        if bag is not None:  # cut short: nothing of it is kept
            bag.close(complete=False)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return TrialResult(
        config,
        outcome,
        round(step * dt, 2),
        round(distance, 2),
        step,
        crossing,
        final,
        turns,
        views,
    )


def trial_metadata(
    config: TrialConfig,
    scene: Scene,
    profiles: Mapping[str, RobotProfile],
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
        "camera_rate_hz": config.rate_hz / config.perceive_every,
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
