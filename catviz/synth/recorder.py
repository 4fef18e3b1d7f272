"""Record one catworld run (scene x robot) as a ROS 2 bag with mcap storage.

The bag holds what a real robot with a RealSense-style camera publishes (topic names in
:mod:`catviz.core.topics`), plus ground truth on its own topics:

====================================  ===========================  ======================
topic                                 type                         rate
====================================  ===========================  ======================
/camera/color/image_raw/compressed    sensor_msgs/CompressedImage  camera rate, JPEG
/camera/aligned_depth_to_color/...    sensor_msgs/Image            camera rate, 16UC1 mm
/camera/color/camera_info             sensor_msgs/CameraInfo       camera rate
/odom                                 nav_msgs/Odometry            50 Hz, odom→base_link
/tf                                   tf2_msgs/TFMessage           50 Hz, odom→base_link
/tf_static                            tf2_msgs/TFMessage           once, base_link→camera
/gt/semantic                          sensor_msgs/Image mono8      camera rate, class ids
/gt/traversable/<profile>             sensor_msgs/Image mono8      camera rate, 0/255
/catworld/metadata                    std_msgs/String (JSON)       once, at the start
====================================  ===========================  ======================

Timestamps are fixed (:data:`START_NS` plus simulated time), the random generator is
seeded from (seed, scene, robot), and rosbags' mcap writer embeds no wall-clock time, so
the same arguments give a byte-identical bag (with the same rosbags, numpy and OpenCV
versions: the mcap header names the rosbags version, and JPEG bytes depend on libjpeg).
The bag is written in a temporary folder next to the destination and renamed into place
when complete.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

from catviz.catalog import split_of, split_run_name
from catviz.core.errors import CatvizError
from catviz.core.terrain import GT_CLASSES, TERRAIN_CLASSES
from catviz.core.topics import (
    BASE_FRAME,
    CAMERA_FRAME,
    CAMERA_INFO_TOPIC,
    COLOR_TOPIC,
    DEPTH_TOPIC,
    GT_SEMANTIC_TOPIC,
    METADATA_TOPIC,
    ODOM_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    WORLD_FRAME,
    gt_traversable_topic,
)
from catviz.geometry.transforms import matrix_to_quat
from catviz.io.writer import BagWriter
from catviz.profiles import PROFILE_NAMES, RobotProfile, load_profiles
from catviz.synth import DEFAULT_DURATION_S, DEFAULT_RATE_HZ
from catviz.synth.events import Exposure, Occlusion, Pedestrian, active
from catviz.synth.groundtruth import rules_for, traversable_mask
from catviz.synth.renderer import CameraModel, Person, render
from catviz.synth.scenes import SCENE_NAMES, Scene, build_scene
from catviz.synth.sensor import ColorModel, DepthModel, covered_lens, noisy_depth, sensor_rgb
from catviz.synth.trajectories import Trajectory, plan_trajectory, route_key

CATWORLD_VERSION = 2  # 2: seed-dependent layouts, v2 materials, street-kerb and mud-field
START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z: fixed, so bags are reproducible
ODOM_HZ = 50.0
CAMERA_PHASE_S = 0.007  # camera clock offset against odometry (readers must interpolate)
ROS2_BAG_VERSION: Literal[8, 9] = 9
ZSTD_LEVEL = 19
# Seed-split runs live in a cache, not in the repository: a fast level (~0.1 s less per
# frame, ~12 % of the frame time) matters more there than the last 25-50 % of size.
SPLIT_ZSTD_LEVEL = 6

_TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
# A rosbags message instance: its classes are made at run time from the type store.
RosMsg = Any
_T = _TYPESTORE.types


@dataclass(frozen=True)
class RunConfig:
    """What to record. Times in seconds, rates in Hz."""

    scene: str
    robot: str
    seed: int
    duration_s: float = DEFAULT_DURATION_S
    rate_hz: float = DEFAULT_RATE_HZ
    frames: int | None = None  # cap on camera frames (None: duration_s * rate_hz)
    split: str | None = None  # a seed split's run (catviz.catalog.split_runs), else None

    @property
    def name(self) -> str:
        """Folder name: ``<scene>_<robot>``, or ``<scene>-s<seed>_<robot>`` in a split."""
        if self.split is not None:
            return split_run_name(self.scene, self.seed, self.robot)
        return recording_name(self.scene, self.robot)

    @property
    def n_frames(self) -> int:
        n = int(np.floor(self.duration_s * self.rate_hz + 1e-9))
        return min(n, self.frames) if self.frames is not None else n


def recording_name(scene: str, robot: str) -> str:
    """Folder name of a recording: ``<scene>_<robot>`` (e.g. ``stairs-plaza_legged``)."""
    return f"{scene}_{robot}"


def validate(scene: str, robot: str) -> None:
    """Raise CatvizError naming the valid choices for an unknown scene or robot."""
    if scene not in SCENE_NAMES and scene != "flat":
        raise CatvizError(f"unknown scene {scene!r}; choose one of: {', '.join(SCENE_NAMES)}")
    if robot not in PROFILE_NAMES:
        raise CatvizError(f"unknown robot {robot!r}; choose one of: {', '.join(PROFILE_NAMES)}")


# ---------------------------------------------------------------------------- messages


def _stamp(t_ns: int) -> RosMsg:
    return _T["builtin_interfaces/msg/Time"](
        sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
    )


def _header(t_ns: int, frame_id: str) -> RosMsg:
    return _T["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame_id)


def _image(t_ns: int, array: np.ndarray, encoding: str) -> RosMsg:
    arr = np.ascontiguousarray(array)
    h, w = arr.shape[:2]
    data = arr.reshape(h, -1).view(np.uint8)
    return _T["sensor_msgs/msg/Image"](
        header=_header(t_ns, CAMERA_FRAME),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=data.shape[1],
        data=data.ravel(),
    )


def _jpeg(t_ns: int, rgb: np.ndarray, quality: int) -> RosMsg:
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:  # pragma: no cover - OpenCV always encodes a valid uint8 image
        raise RuntimeError("JPEG encoding failed")
    return _T["sensor_msgs/msg/CompressedImage"](
        header=_header(t_ns, CAMERA_FRAME), format="rgb8; jpeg compressed bgr8", data=buf.ravel()
    )


def _camera_info(t_ns: int, camera: CameraModel) -> RosMsg:
    P = np.zeros((3, 4))
    P[:, :3] = camera.K
    return _T["sensor_msgs/msg/CameraInfo"](
        header=_header(t_ns, CAMERA_FRAME),
        height=camera.height,
        width=camera.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=camera.K.ravel(),
        r=np.eye(3).ravel(),
        p=P.ravel(),
        binning_x=0,
        binning_y=0,
        roi=_T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def _vec3(v: np.ndarray) -> RosMsg:
    return _T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(R: np.ndarray) -> RosMsg:
    q = matrix_to_quat(R)
    return _T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])


def _transform(t_ns: int, parent: str, child: str, T: np.ndarray) -> RosMsg:
    return _T["geometry_msgs/msg/TransformStamped"](
        header=_header(t_ns, parent),
        child_frame_id=child,
        transform=_T["geometry_msgs/msg/Transform"](
            translation=_vec3(T[:3, 3]), rotation=_quat(T[:3, :3])
        ),
    )


# Wheel/leg odometry is good but not perfect: a plausible diagonal covariance.
_POSE_COV = np.diag([0.01, 0.01, 0.02, 0.005, 0.005, 0.01]).ravel() ** 2
_TWIST_COV = np.diag([0.02, 0.02, 0.02, 0.01, 0.01, 0.02]).ravel() ** 2


def _odometry(t_ns: int, T: np.ndarray, speed: float, yaw_rate: float) -> RosMsg:
    point = _T["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3]))
    pose = _T["geometry_msgs/msg/Pose"](position=point, orientation=_quat(T[:3, :3]))
    twist = _T["geometry_msgs/msg/Twist"](
        linear=_vec3(np.array([speed, 0.0, 0.0])), angular=_vec3(np.array([0.0, 0.0, yaw_rate]))
    )
    return _T["nav_msgs/msg/Odometry"](
        header=_header(t_ns, WORLD_FRAME),
        child_frame_id=BASE_FRAME,
        pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=_POSE_COV),
        twist=_T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=_TWIST_COV),
    )


class CatworldBag:
    """catworld's messages, one method per kind (``catviz synth`` and ``catviz drive``
    write the same topics through it), written by catviz's one bag writer
    (:class:`catviz.io.writer.BagWriter`): a ROS 2 mcap bag with zstd chunks at ``level``
    and one connection per topic, renamed into place at :meth:`close`."""

    def __init__(self, path: Path, level: int = ZSTD_LEVEL) -> None:
        # Level 19 makes depth and ground truth ~25-50 % smaller than zstd's default at
        # ~0.05 s per frame, which keeps recordings/ in its size budget.
        self.bag = BagWriter(path, "mcap", version=ROS2_BAG_VERSION, zstd_level=level).open()

    def write(self, topic: str, t_ns: int, msg: RosMsg, latched: bool = False) -> None:
        self.bag.write(topic, t_ns, msg, latched=latched)

    def write_static(self, meta: dict, T_base_cam: np.ndarray) -> None:
        """The metadata JSON and the base -> camera extrinsic, latched, at the start."""
        self.write(
            METADATA_TOPIC,
            START_NS,
            _T["std_msgs/msg/String"](data=json.dumps(meta, sort_keys=True)),
            latched=True,
        )
        self.write(
            TF_STATIC_TOPIC,
            START_NS,
            _T["tf2_msgs/msg/TFMessage"](
                transforms=[_transform(START_NS, BASE_FRAME, CAMERA_FRAME, T_base_cam)]
            ),
            latched=True,
        )

    def write_pose(
        self, t_ns: int, T_world_base: np.ndarray, speed: float, yaw_rate: float
    ) -> None:
        """Odometry and the odom -> base_link TF at ``t_ns``."""
        self.write(ODOM_TOPIC, t_ns, _odometry(t_ns, T_world_base, speed, yaw_rate))
        self.write(
            TF_TOPIC,
            t_ns,
            _T["tf2_msgs/msg/TFMessage"](
                transforms=[_transform(t_ns, WORLD_FRAME, BASE_FRAME, T_world_base)]
            ),
        )

    def write_camera(
        self,
        t_ns: int,
        rgb: np.ndarray,
        depth_mm: np.ndarray,
        camera: CameraModel,
        semantic: np.ndarray,
        traversable: dict[str, np.ndarray],
        jpeg_quality: int,
    ) -> None:
        """One camera frame: JPEG colour, millimetre depth, camera info, and the ground
        truth (class ids, each profile's 0/255 traversable mask)."""
        self.write(COLOR_TOPIC, t_ns, _jpeg(t_ns, rgb, jpeg_quality))
        self.write(DEPTH_TOPIC, t_ns, _image(t_ns, depth_mm, "16UC1"))
        self.write(CAMERA_INFO_TOPIC, t_ns, _camera_info(t_ns, camera))
        self.write(GT_SEMANTIC_TOPIC, t_ns, _image(t_ns, semantic, "mono8"))
        for name, mask in traversable.items():
            self.write(gt_traversable_topic(name), t_ns, _image(t_ns, mask, "mono8"))

    def write_path(self, topic: str, t_ns: int, T_world: np.ndarray) -> None:
        """A nav_msgs/Path of poses (N, 4, 4) in the world (``odom``) frame."""
        header = _header(t_ns, WORLD_FRAME)
        poses = [
            _T["geometry_msgs/msg/PoseStamped"](
                header=header,
                pose=_T["geometry_msgs/msg/Pose"](
                    position=_T["geometry_msgs/msg/Point"](
                        x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])
                    ),
                    orientation=_quat(T[:3, :3]),
                ),
            )
            for T in T_world
        ]
        self.write(topic, t_ns, _T["nav_msgs/msg/Path"](header=header, poses=poses))

    def close(self, complete: bool = True) -> None:
        """Finish the bag: in place under its name when ``complete``, else removed."""
        self.bag.close(complete)


# ---------------------------------------------------------------------------- the run


@dataclass
class _Actors:
    """The moving people of a run, placed from the trajectory."""

    walks: list[tuple[Pedestrian, np.ndarray, np.ndarray, float]]  # event, point, dir, t_mid

    def at(self, scene: Scene, t: float) -> tuple[Person, ...]:
        people = []
        for ev, point, side, t_mid in self.walks:
            if active(ev, t):
                xy = point + side * ev.speed_mps * (t - t_mid)
                z = float(scene.height_at(np.array([xy[0]]), np.array([xy[1]]))[0])
                people.append(Person(float(xy[0]), float(xy[1]), z))
        return tuple(people)


def _place_pedestrians(events: tuple, traj: Trajectory) -> _Actors:
    walks = []
    for ev in events:
        if isinstance(ev, Pedestrian):
            t_mid = ev.start_s + ev.duration_s / 2
            xyz, rpy, _, _ = traj.sample(t_mid)
            heading = np.array([np.cos(rpy[2]), np.sin(rpy[2])])
            left = np.array([-heading[1], heading[0]])
            walks.append((ev, xyz[:2] + ev.ahead_m * heading, left * ev.direction, t_mid))
    return _Actors(walks)


def _rng(config: RunConfig) -> np.random.Generator:
    # Integers only (never hash()): the stream must not depend on the Python process.
    scene_i = SCENE_NAMES.index(config.scene) if config.scene in SCENE_NAMES else 99
    return np.random.default_rng([config.seed, scene_i, PROFILE_NAMES.index(config.robot)])


def _event_list(events: tuple, traj: Trajectory, duration_s: float) -> list[dict]:
    out = []
    items: list[tuple[str, float, float, dict]] = []
    for ev in events:
        params = {k: v for k, v in asdict(ev).items() if k not in ("kind", "start_s", "duration_s")}
        items.append((ev.kind, ev.start_s, ev.duration_s, params))
    for start, dur in traj.fast_turns:
        items.append(("fast_turn", start, dur, {}))
    for kind, start, dur, params in sorted(items, key=lambda e: (e[1], e[0])):
        if start >= duration_s:
            continue
        out.append(
            {
                "kind": kind,
                "start_s": round(start, 4),
                "end_s": round(start + dur, 4),
                "start_ns": START_NS + round(start * 1e9),
                "end_ns": START_NS + round((start + dur) * 1e9),
                **params,
            }
        )
    return out


def metadata(
    config: RunConfig,
    scene: Scene,
    traj: Trajectory,
    events: tuple,
    profiles: dict[str, RobotProfile],
    camera: CameraModel,
    depth: DepthModel,
    color: ColorModel,
) -> dict:
    """The JSON document published on /catworld/metadata (see recordings/README.md)."""
    terrain_ids = {c.id for c in TERRAIN_CLASSES}
    return {
        "catworld_version": CATWORLD_VERSION,
        "scene": scene.name,
        "scene_description": scene.description,
        "robot": config.robot,
        "seed": config.seed,
        # "test": never train on this run
        "split": config.split or split_of(config.scene, config.robot),
        "start_ns": START_NS,
        "duration_s": config.n_frames / config.rate_hz,
        "camera_rate_hz": config.rate_hz,
        "odom_rate_hz": ODOM_HZ,
        "frames": config.n_frames,
        "classes": [
            {
                "id": c.id,
                "name": c.name,
                "prompt": c.prompt,
                "color": list(c.color),
                "terrain": c.id in terrain_ids,
            }
            for c in GT_CLASSES
        ],
        "events": _event_list(events, traj, config.n_frames / config.rate_hz),
        "ground_truth": {
            "semantic_topic": GT_SEMANTIC_TOPIC,
            "traversable_topics": {p: gt_traversable_topic(p) for p in profiles},
            "traversable_encoding": "mono8, 255 = traversable, 0 = not",
            "rules": {p: asdict(rules_for(prof)) for p, prof in profiles.items()},
            "note": "during an occlusion event the ground truth shows the scene behind the cover",
        },
        "camera": {
            "width": camera.width,
            "height": camera.height,
            "K": camera.K.ravel().tolist(),
            "frame_id": CAMERA_FRAME,
        },
        "depth_model": depth.to_dict(),
        "color_model": color.to_dict(),
        "frames_ids": {"world": WORLD_FRAME, "base": BASE_FRAME, "camera": CAMERA_FRAME},
    }


ProgressFn = Callable[[int, int], None]


def record(
    config: RunConfig,
    out_dir: Path,
    progress: ProgressFn | None = None,
    camera: CameraModel | None = None,
) -> Path:
    """Render and write one recording to ``out_dir/<scene>_<robot>/``; returns that folder.

    An existing recording of the same name is replaced only once the new one is complete.
    ``progress(done, total)`` is called after every camera frame.
    """
    validate(config.scene, config.robot)
    camera = camera or CameraModel()
    depth_model, color_model = DepthModel(), ColorModel()
    profiles = load_profiles()
    profile = profiles[config.robot]
    scene = build_scene(config.scene, config.seed)
    route = scene.routes[route_key(config.robot)]
    duration = config.n_frames / config.rate_hz
    traj = plan_trajectory(scene, route, config.robot, profile.footprint_width_m, duration + 1.0)
    actors = _place_pedestrians(route.events, traj)
    rng = _rng(config)
    T_base_cam = profile.T_base_cam

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / config.name
    tmp_root = out_dir / f".{config.name}.tmp-{os.getpid()}"
    # Leftovers of an earlier, killed run of this recording.
    for stale in [*out_dir.glob(f".{config.name}.tmp-*"), *out_dir.glob(f".{config.name}.old-*")]:
        shutil.rmtree(stale, ignore_errors=True)
    tmp_root.mkdir()
    try:
        bag = CatworldBag(
            tmp_root / config.name, ZSTD_LEVEL if config.split is None else SPLIT_ZSTD_LEVEL
        )
        bag.write_static(
            metadata(config, scene, traj, route.events, profiles, camera, depth_model, color_model),
            T_base_cam,
        )

        n_odom = int(np.floor(duration * ODOM_HZ)) + 1
        next_odom = 0

        def write_odom_until(t_s: float) -> None:
            nonlocal next_odom
            while next_odom < n_odom and next_odom / ODOM_HZ <= t_s:
                t = next_odom / ODOM_HZ
                t_ns = START_NS + round(t * 1e9)
                _, _, speed, yaw_rate = traj.sample(t)
                bag.write_pose(t_ns, traj.pose(t), speed, yaw_rate)
                next_odom += 1

        for k in range(config.n_frames):
            t = k / config.rate_hz + CAMERA_PHASE_S
            t_ns = START_NS + round(t * 1e9)
            write_odom_until(t)
            T_world_cam = traj.pose(t) @ T_base_cam
            clean = render(scene, camera, T_world_cam, actors.at(scene, t))
            gain = 1.0
            for ev in route.events:
                if isinstance(ev, Exposure) and active(ev, t):
                    gain *= ev.gain
            covered = any(isinstance(ev, Occlusion) and active(ev, t) for ev in route.events)
            if covered:
                rgb = covered_lens(camera.height, camera.width, color_model, rng)
                depth_mm = np.zeros((camera.height, camera.width), np.uint16)
            else:
                rgb = sensor_rgb(clean.rgb, gain, color_model, rng)
                depth_mm = noisy_depth(clean.depth, camera.fx, depth_model, rng)
            bag.write_camera(
                t_ns,
                rgb,
                depth_mm,
                camera,
                clean.semantic,
                {
                    name: traversable_mask(scene, prof, clean.cell)
                    for name, prof in profiles.items()
                },
                color_model.jpeg_quality,
            )
            if progress is not None:
                progress(k + 1, config.n_frames)
        write_odom_until(duration)
        bag.close()
        # Swap the finished bag in: move any old one aside first, so the final name always
        # holds a complete recording.
        old = out_dir / f".{config.name}.old-{os.getpid()}"
        if final.exists():
            os.replace(final, old)
        os.replace(tmp_root / config.name, final)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return final
