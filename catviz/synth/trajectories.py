"""Robot trajectories: a route of legs → smooth, timed 6-DoF base poses on the terrain.

A :class:`Route` is a list of :class:`Leg` polylines in the scene's world frame (``odom``:
x forward at the start of most routes, y left, z up; metres). The robot drives each leg
along a corner-cut (Chaikin) version of its polyline with a speed profile limited by
longitudinal acceleration and lateral (centripetal) acceleration, stops at the end of
every leg, optionally waits, and turns on the spot to the next leg's heading. A leg
marked ``fast_turn`` is preceded by a fast spot turn, reported as a ``fast_turn`` event.

The base pose (``base_link`` in ``odom``) follows the ground: its height is the mean
terrain height under the footprint's corners and its pitch and roll come from the
terrain under them, low-pass filtered in time like a suspension would. A legged robot
also bobs and rolls with its gait.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from catviz.geometry.transforms import make_T, rpy_to_matrix
from catviz.synth.routes import Route
from catviz.synth.scenes import Scene

# Planner resolution: the timeline is sampled at this rate before being interpolated to
# the odometry and camera rates.
PLAN_HZ = 200.0


@dataclass(frozen=True)
class Locomotion:
    """Motion limits of a robot type. Speeds in m/s, accelerations in m/s², rates in rad/s."""

    cruise_mps: float
    accel_mps2: float
    lateral_accel_mps2: float
    turn_rate: float
    fast_turn_rate: float
    gait_hz: float = 0.0  # 0 = wheels (no bobbing)
    bob_m: float = 0.0
    sway_rad: float = 0.0
    body_length_m: float = 0.6
    suspension_s: float = 0.12  # time constant of the pose low-pass


WHEELED = Locomotion(1.0, 0.6, 0.5, 0.9, 2.0, body_length_m=0.7, suspension_s=0.06)
LEGGED = Locomotion(
    0.7,
    0.5,
    0.4,
    0.7,
    1.8,
    gait_hz=2.0,
    bob_m=0.012,
    sway_rad=np.radians(1.8),
    body_length_m=0.8,
    suspension_s=0.15,
)


def locomotion_for(robot: str) -> Locomotion:
    """The motion model of a robot profile: quadruped for ``legged``, wheels otherwise."""
    return LEGGED if robot == "legged" else WHEELED


def route_key(robot: str) -> str:
    """Which of a scene's routes a robot drives: ``legged`` or ``wheeled`` (all wheeled types)."""
    return "legged" if robot == "legged" else "wheeled"


@dataclass
class Trajectory:
    """Base poses ``T_odom_base`` sampled at :data:`PLAN_HZ` from t = 0 (seconds).

    Arrays have one entry per sample: position (m), roll/pitch/yaw (rad, REP 103 fixed
    axes), forward speed (m/s) and yaw rate (rad/s) in ``base_link``.
    """

    t: np.ndarray
    xyz: np.ndarray  # (N, 3)
    rpy: np.ndarray  # (N, 3)
    speed: np.ndarray
    yaw_rate: np.ndarray
    fast_turns: list[tuple[float, float]] = field(default_factory=list)  # (start, duration)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Interpolated (xyz, rpy, speed, yaw_rate) at time ``t`` (s), clamped to the ends."""
        xyz = np.array([np.interp(t, self.t, self.xyz[:, k]) for k in range(3)])
        rpy = np.array([np.interp(t, self.t, self.rpy[:, k]) for k in range(3)])
        return (
            xyz,
            rpy,
            float(np.interp(t, self.t, self.speed)),
            float(np.interp(t, self.t, self.yaw_rate)),
        )

    def pose(self, t: float) -> np.ndarray:
        """``T_odom_base`` (4x4) at time ``t`` (s)."""
        xyz, rpy, _, _ = self.sample(t)
        return make_T(rpy_to_matrix(*rpy), xyz)


def _chaikin(points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Corner cutting: a smooth curve through the polyline's end points."""
    p = points
    for _ in range(iterations):
        if len(p) < 3:
            break
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        inner = np.empty((2 * (len(p) - 1), 2))
        inner[0::2] = q
        inner[1::2] = r
        p = np.vstack([p[:1], inner[1:-1], p[-1:]])
    return p


def _resample(points: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, round(s[-1] / ds) + 1)
    s_new = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(s_new, s, points[:, 0]), np.interp(s_new, s, points[:, 1])], 1)


def _drive_leg(points: np.ndarray, loco: Locomotion, cruise: float) -> tuple[np.ndarray, ...]:
    """Time-parameterise one smoothed leg: (t, x, y, yaw) at PLAN_HZ, at rest at both ends."""
    ds = 0.01
    path = _resample(_chaikin(points), ds)
    d = np.diff(path, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading = np.concatenate([heading, heading[-1:]])
    seg_len = np.linalg.norm(d, axis=1)
    # Curvature → lateral acceleration limit on speed: v <= sqrt(a_lat / kappa).
    # (Averaged over 0.3 m: the corner-cut polyline still has tiny kinks at 1 cm spacing.)
    k = max(1, round(0.3 / ds))
    kappa = np.convolve(np.abs(np.gradient(heading)) / ds, np.ones(k) / k, mode="same")
    v = np.minimum(cruise, np.sqrt(loco.lateral_accel_mps2 / np.maximum(kappa, 1e-6)))
    v[0] = v[-1] = 0.0
    # Forward and backward passes enforce the acceleration limit (v² = v0² + 2 a ds).
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * loco.accel_mps2 * seg_len[i - 1]))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * loco.accel_mps2 * seg_len[i]))
    v_mid = np.maximum(0.5 * (v[:-1] + v[1:]), 1e-3)
    t_path = np.concatenate([[0.0], np.cumsum(seg_len / v_mid)])
    s_path = np.concatenate([[0.0], np.cumsum(seg_len)])
    t = np.arange(0.0, t_path[-1], 1.0 / PLAN_HZ)
    s = np.interp(t, t_path, s_path)
    return (
        t,
        np.interp(s, s_path, path[:, 0]),
        np.interp(s, s_path, path[:, 1]),
        np.interp(s, s_path, heading),
    )


def _turn(yaw0: float, yaw1: float, rate: float) -> np.ndarray:
    """Yaw samples of a spot turn with a smooth (raised-cosine) rate profile."""
    delta = (yaw1 - yaw0 + np.pi) % (2 * np.pi) - np.pi
    # A raised-cosine profile peaks at pi/2 times its mean rate: size the turn on the peak.
    duration = abs(delta) * (np.pi / 2) / rate
    n = max(1, round(duration * PLAN_HZ))
    u = np.arange(n) / n
    return yaw0 + delta * 0.5 * (1 - np.cos(np.pi * u))


def plan_xy(
    route: Route, loco: Locomotion
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """Planar timeline (t, x, y, yaw) of a route at PLAN_HZ, plus fast-turn intervals."""
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    yaws: list[np.ndarray] = []
    fast: list[tuple[float, float]] = []
    n_total = 0
    yaw = None
    for leg in route.legs:
        pts = np.asarray(leg.points, dtype=float)
        first = np.arctan2(*(pts[1] - pts[0])[::-1])
        if yaw is None:
            yaw = first
        # Spot turn from the current heading to the leg's first heading.
        turn = _turn(yaw, first, loco.fast_turn_rate if leg.fast_turn else loco.turn_rate)
        if leg.fast_turn:
            fast.append((n_total / PLAN_HZ, len(turn) / PLAN_HZ))
        if len(turn) > 1:
            xs.append(np.full(len(turn), pts[0, 0]))
            ys.append(np.full(len(turn), pts[0, 1]))
            yaws.append(turn)
            n_total += len(turn)
        cruise = leg.speed_mps or loco.cruise_mps
        _, x, y, h = _drive_leg(pts, loco, cruise)
        # Keep headings continuous with the turn (shift by whole turns to the current yaw).
        h = h - 2 * np.pi * np.round((h[0] - turn[-1]) / (2 * np.pi))
        xs.append(x)
        ys.append(y)
        yaws.append(h)
        n_total += len(x)
        yaw = float(h[-1])
        if leg.pause_s > 0:
            n = round(leg.pause_s * PLAN_HZ)
            xs.append(np.full(n, x[-1]))
            ys.append(np.full(n, y[-1]))
            yaws.append(np.full(n, yaw))
            n_total += n
    x = np.concatenate(xs)
    t = np.arange(len(x)) / PLAN_HZ
    return t, x, np.concatenate(ys), np.unwrap(np.concatenate(yaws)), fast


def _lowpass(x: np.ndarray, tau_s: float) -> np.ndarray:
    """Zero-phase first-order low-pass (forward + backward), along axis 0."""
    if tau_s <= 0:
        return x
    a = 1.0 - np.exp(-1.0 / (PLAN_HZ * tau_s))
    y = np.array(x, dtype=float)
    for direction in (1, -1):
        idx = range(1, len(y)) if direction == 1 else range(len(y) - 2, -1, -1)
        for i in idx:
            y[i] = y[i - direction] + a * (y[i] - y[i - direction])
    return y


def plan_trajectory(
    scene: Scene, route: Route, robot: str, width_m: float, duration_s: float
) -> Trajectory:
    """Full 6-DoF base trajectory of ``robot`` on ``scene`` for ``duration_s`` seconds.

    ``width_m`` is the footprint width (profile ``footprint_width_m``), used with the
    locomotion's body length to sample the terrain under the corners. After the route
    ends the robot stands still.
    """
    loco = locomotion_for(robot)
    t, x, y, yaw, fast = plan_xy(route, loco)
    n = round(duration_s * PLAN_HZ) + 1
    if len(t) < n:  # stand still at the end
        pad = n - len(t)
        x = np.concatenate([x, np.full(pad, x[-1])])
        y = np.concatenate([y, np.full(pad, y[-1])])
        yaw = np.concatenate([yaw, np.full(pad, yaw[-1])])
    x, y, yaw = x[:n], y[:n], yaw[:n]
    t = np.arange(n) / PLAN_HZ

    # Terrain under the footprint corners (front/back along the heading, left/right).
    half_l, half_w = loco.body_length_m / 2, width_m / 2
    c, s = np.cos(yaw), np.sin(yaw)

    def ground(dx: float, dy: float) -> np.ndarray:
        return scene.height_at(x + c * dx - s * dy, y + s * dx + c * dy)

    front = 0.5 * (ground(half_l, half_w) + ground(half_l, -half_w))
    back = 0.5 * (ground(-half_l, half_w) + ground(-half_l, -half_w))
    left = 0.5 * (ground(half_l, half_w) + ground(-half_l, half_w))
    right = 0.5 * (ground(half_l, -half_w) + ground(-half_l, -half_w))
    z = 0.5 * (front + back)
    pitch = np.arctan2(back - front, 2 * half_l)  # REP 103: positive pitch = nose down
    roll = np.arctan2(left - right, 2 * half_w)  # positive roll = left side up
    z, pitch, roll = (_lowpass(v, loco.suspension_s) for v in (z, pitch, roll))

    dist = np.hypot(np.gradient(x), np.gradient(y)) * PLAN_HZ
    speed = _lowpass(dist, 0.02)
    if loco.gait_hz > 0:
        # Gait: vertical bob at the step frequency, roll sway at half of it, both scaled by
        # how fast the robot walks (a standing quadruped does not bob).
        walking = np.clip(speed / loco.cruise_mps, 0.0, 1.0)
        phase = 2 * np.pi * loco.gait_hz * t
        z = z + loco.bob_m * walking * np.sin(phase)
        roll = roll + loco.sway_rad * walking * np.sin(0.5 * phase)
        pitch = pitch + 0.4 * loco.sway_rad * walking * np.sin(phase + 0.7)
    yaw_rate = np.gradient(yaw) * PLAN_HZ
    return Trajectory(
        t=t,
        xyz=np.stack([x, y, z], 1),
        rpy=np.stack([roll, pitch, yaw], 1),
        speed=speed,
        yaw_rate=yaw_rate,
        fast_turns=[(s0, d) for s0, d in fast if s0 < duration_s],
    )
