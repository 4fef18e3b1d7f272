"""catworld scenes: small outdoor worlds as a 2.5-D heightfield with a class per cell.

A :class:`Scene` is a regular grid over the world frame ``odom`` (x, y in metres, z up):
``height[iy, ix]`` is the surface height (m) and ``classes[iy, ix]`` the terrain class id
of :mod:`catviz.terrain` at cell centre ``(x0 + ix * res, y0 + iy * res)``. Geometry is
real: stairs are steps in the heightfield, rocks, bushes, walls and tree trunks stick up.
A heightfield cannot overhang, so trees are trunks without canopies.

Each scene also carries its routes (one for wheeled robots, one for the legged robot,
see :mod:`catviz.synth.trajectories`) and the events of those runs, because both depend
on the layout. A scene is a pure function of its name and the seed: both runs of a scene
see the same world.

The scenes (see recordings/README.md for pictures):

- ``stairs-plaza``: paved plaza, a flight of six 15 cm steps up to a terrace with a
  parapet wall, a 10° ramp beside it, benches, grass strips with trees, a building.
- ``forest-trail``: a winding dirt trail over a gentle hill, grass, bushes, trees, rocks,
  roots across half the trail (7 cm: a step for small wheels), a mud puddle.
- ``rocky-passage``: a gravel corridor narrowing between rock walls, boulders, a mud patch.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from catviz.errors import CatvizError
from catviz.synth.events import Exposure, Occlusion, Pedestrian
from catviz.synth.noise import fbm
from catviz.synth.trajectories import Leg, Route
from catviz.terrain import TERRAIN_CLASSES

CLS = {c.name: c.id for c in TERRAIN_CLASSES}

GRID_RES_M = 0.025
# Sun direction (unit vector towards the sun, world frame): afternoon sun, 40° elevation,
# from the front left of most routes so shadows fall towards the camera's right.
SUN_DIR = np.array([0.55, 0.45, 0.70]) / np.linalg.norm([0.55, 0.45, 0.70])


@dataclass
class Scene:
    """A heightfield world. See the module docstring for conventions."""

    name: str
    description: str
    seed: int
    x0: float
    y0: float
    res: float
    height: np.ndarray  # (ny, nx) float32, metres
    classes: np.ndarray  # (ny, nx) uint8, terrain class ids
    routes: dict[str, Route]
    shade: np.ndarray = field(default=None, repr=False)  # (ny, nx) float32 sun visibility * AO
    max_height: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape  # type: ignore[return-value]

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest cell indices (iy, ix) of world points, clamped to the grid."""
        ny, nx = self.shape
        ix = np.clip(np.rint((np.asarray(x) - self.x0) / self.res), 0, nx - 1).astype(np.int32)
        iy = np.clip(np.rint((np.asarray(y) - self.y0) / self.res), 0, ny - 1).astype(np.int32)
        return iy, ix

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinearly interpolated surface height (m) at world points (x, y)."""
        ny, nx = self.shape
        gx = np.clip((np.asarray(x, dtype=np.float32) - self.x0) / self.res, 0, nx - 1.001)
        gy = np.clip((np.asarray(y, dtype=np.float32) - self.y0) / self.res, 0, ny - 1.001)
        ix = gx.astype(np.int32)
        iy = gy.astype(np.int32)
        fx = gx - ix
        fy = gy - iy
        h = self.height
        a = h[iy, ix] + fx * (h[iy, ix + 1] - h[iy, ix])
        b = h[iy + 1, ix] + fx * (h[iy + 1, ix + 1] - h[iy + 1, ix])
        return a + fy * (b - a)


class _Canvas:
    """Drawing helpers on a scene grid while it is being built."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float],
                 fill: str, seed: int) -> None:
        self.res = GRID_RES_M
        self.x0, self.y0 = x_range[0], y_range[0]
        nx = round((x_range[1] - x_range[0]) / self.res) + 1
        ny = round((y_range[1] - y_range[0]) / self.res) + 1
        xs = (self.x0 + np.arange(nx) * self.res).astype(np.float32)
        ys = (self.y0 + np.arange(ny) * self.res).astype(np.float32)
        self.xg, self.yg = np.meshgrid(xs, ys)
        self.H = np.zeros((ny, nx), np.float32)
        self.C = np.full((ny, nx), CLS[fill], np.uint8)
        self.seed = seed

    def noise(self, frequency: float, octaves: int, salt: int) -> np.ndarray:
        return fbm(self.xg, self.yg, self.seed + salt, frequency, octaves)

    def _px(self, pts: np.ndarray) -> np.ndarray:
        g = (np.asarray(pts, float) - [self.x0, self.y0]) / self.res
        return np.round(g * 4).astype(np.int32)  # cv2 fixed point, shift=2

    def polygon(self, pts: list[tuple[float, float]]) -> np.ndarray:
        """Boolean mask of the cells inside a polygon (world metres)."""
        m = np.zeros(self.H.shape, np.uint8)
        cv2.fillPoly(m, [self._px(pts)], 1, lineType=cv2.LINE_8, shift=2)
        return m.astype(bool)

    def band(self, pts: np.ndarray, half_width: float) -> np.ndarray:
        """Boolean mask of the cells within ``half_width`` of a polyline."""
        m = np.zeros(self.H.shape, np.uint8)
        thickness = max(1, round(2 * half_width / self.res))
        cv2.polylines(m, [self._px(pts)], False, 1, thickness=thickness, shift=2)
        return m.astype(bool)

    def index(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of the cell nearest to world point (x, y), clamped to the grid."""
        ny, nx = self.H.shape
        return (min(ny - 1, max(0, round((y - self.y0) / self.res))),
                min(nx - 1, max(0, round((x - self.x0) / self.res))))

    def rect(self, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
        return (self.xg >= x0) & (self.xg < x1) & (self.yg >= y0) & (self.yg < y1)

    def window(self, cx: float, cy: float, r: float) -> tuple[slice, slice]:
        """Grid slices of a square of half-size ``r`` around (cx, cy): keeps blobs cheap."""
        ny, nx = self.H.shape
        i0 = max(0, int((cy - r - self.y0) / self.res))
        i1 = min(ny, int((cy + r - self.y0) / self.res) + 2)
        j0 = max(0, int((cx - r - self.x0) / self.res))
        j1 = min(nx, int((cx + r - self.x0) / self.res) + 2)
        return slice(i0, i1), slice(j0, j1)

    def blob(self, cx: float, cy: float, radius: float, height: float, cls: str,
             lumpiness: float, salt: int, exponent: float = 0.5) -> None:
        """A rounded mound (rock, bush) on top of the current surface.

        Its outline is distorted by noise (``lumpiness`` × radius) so no two look alike;
        ``exponent`` shapes the profile (0.5: dome with steep sides).
        """
        sy, sx = self.window(cx, cy, radius * (1 + lumpiness) + self.res)
        X, Y = self.xg[sy, sx], self.yg[sy, sx]
        n = fbm(X * (3 / radius), Y * (3 / radius), self.seed + salt, 1.0, 3)
        d = np.hypot(X - cx, Y - cy) / (radius * (1 + lumpiness * n))
        profile = np.clip(1 - d * d, 0, None) ** exponent
        inside = profile > 0
        if not inside.any():
            return
        base = self.H[sy, sx]
        # Rest the mound on the lowest ground under it, so it never floats on a slope.
        ground = float(base[inside].min())
        top = ground + height * profile * (1 + 0.15 * n)
        raise_ = inside & (top > base)
        self.H[sy, sx] = np.where(raise_, top, base)
        self.C[sy, sx] = np.where(raise_, CLS[cls], self.C[sy, sx])

    def trunk(self, cx: float, cy: float, radius: float, height: float) -> None:
        """A vertical tree trunk (cylinder) standing on the ground."""
        sy, sx = self.window(cx, cy, radius + self.res)
        inside = np.hypot(self.xg[sy, sx] - cx, self.yg[sy, sx] - cy) <= radius
        if inside.any():
            ground = float(self.H[sy, sx][inside].min())
            self.H[sy, sx] = np.where(inside, ground + height, self.H[sy, sx])
            self.C[sy, sx] = np.where(inside, CLS["tree"], self.C[sy, sx])

    def box(self, mask: np.ndarray, top: float | np.ndarray, cls: str) -> None:
        """Set a flat-topped block (wall, bench, parapet) to absolute height ``top``."""
        top_arr = np.broadcast_to(np.asarray(top, np.float32), self.H.shape)
        self.H[mask] = top_arr[mask]
        self.C[mask] = CLS[cls]


def _scatter(rng: np.random.Generator, n: int, x_range: tuple[float, float],
             y_range: tuple[float, float], keep: Callable[[float, float], bool],
             min_gap: float) -> list[tuple[float, float]]:
    """``n`` random points (or fewer) that pass ``keep`` and are ``min_gap`` apart."""
    pts: list[tuple[float, float]] = []
    for _ in range(n * 30):
        if len(pts) == n:
            break
        x, y = float(rng.uniform(*x_range)), float(rng.uniform(*y_range))
        if keep(x, y) and all((x - a) ** 2 + (y - b) ** 2 >= min_gap**2 for a, b in pts):
            pts.append((x, y))
    return pts


def _dist_to_polyline(x: float, y: float, pts: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    u = np.clip(((x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1])
                / np.maximum((ab**2).sum(1), 1e-9), 0, 1)
    px = a[:, 0] + u * ab[:, 0]
    py = a[:, 1] + u * ab[:, 1]
    return float(np.min(np.hypot(px - x, py - y)))


def _route_points(route: Route) -> np.ndarray:
    return np.concatenate([np.asarray(leg.points, float) for leg in route.legs])


# --------------------------------------------------------------------------------------
# stairs-plaza


def _stairs_plaza(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-6.0, 24.0), (-9.0, 11.0), "paved", seed)
    rng = np.random.default_rng([seed, 1])
    X, Y = cv.xg, cv.yg
    cv.H += 0.003 * cv.noise(1.0, 2, 1)  # a plaza is never perfectly flat

    # Grass strips left and right of the plaza, slightly raised (a 4 cm curb).
    grass = (Y < -5.0) | (Y > 7.5)
    cv.C[grass] = CLS["grass"]
    cv.H[grass] = 0.04 + 0.02 * cv.noise(0.7, 3, 2)[grass]

    # Terrace: 0.9 m up, reached by six 15 cm x 35 cm steps or by a 10° ramp.
    terrace_h = 0.9
    terrace = cv.rect(7.1, 20.0, -5.0, 7.5)
    cv.box(terrace, terrace_h + 0.003 * cv.noise(1.0, 2, 3), "paved")
    stairs_y = (-1.5, 1.5)
    for k in range(6):
        step = cv.rect(5.0 + 0.35 * k, 5.0 + 0.35 * (k + 1), *stairs_y)
        cv.box(step, 0.15 * (k + 1), "stairs")
    ramp_y = (3.2, 5.0)
    ramp = cv.rect(2.0, 7.1, *ramp_y)
    cv.box(ramp, terrace_h * (X - 2.0) / 5.1, "paved")
    # Low walls along both sides of the ramp (30 cm above it).
    for y0, y1 in ((3.0, ramp_y[0]), (ramp_y[1], 5.2)):
        curb = cv.rect(2.0, 7.1, y0, y1)
        cv.box(curb, terrace_h * np.clip(X - 2.0, 0, None) / 5.1 + 0.3, "wall")
    # Parapet (45 cm) along the terrace edge, open at the stairs and the ramp.
    edge = cv.rect(7.1, 7.3, -5.0, 7.5) & ~cv.rect(7.0, 7.4, *stairs_y) \
        & ~cv.rect(7.0, 7.4, 3.0, 5.2)
    edge |= cv.rect(7.1, 20.0, -5.0, -4.8) | cv.rect(7.1, 20.0, 7.3, 7.5)
    cv.box(edge, terrace_h + 0.45, "wall")
    # Building at the back of the terrace, with a random roofline.
    building = cv.rect(20.0, 24.0, -9.0, 11.0)
    cv.box(building, 4.5 + 1.5 * (cv.noise(0.15, 1, 4) > 0), "wall")
    # Benches (low wall-class blocks) and a lawn with bushes on the terrace.
    for bx, by, bz in ((2.6, -3.2, 0.0), (-1.5, -3.2, 0.0), (12.0, 5.8, terrace_h),
                       (15.5, -3.8, terrace_h)):
        cv.box(cv.rect(bx - 0.8, bx + 0.8, by - 0.22, by + 0.22), bz + 0.45, "wall")
    lawn = cv.rect(13.0, 18.0, 1.0, 5.5)
    cv.C[lawn] = CLS["grass"]
    cv.H[lawn] += 0.02 * cv.noise(0.8, 3, 5)[lawn]
    for i, (bx, by) in enumerate(((14.0, 4.6), (16.5, 2.0), (17.3, 4.8), (-3.0, -4.3))):
        cv.blob(bx, by, 0.7, 0.8, "bushes", 0.35, 100 + i, exponent=0.7)
    # Trees: rows on the grass strips and two on the terrace.
    trees = [(x + rng.uniform(-0.6, 0.6), y + rng.uniform(-0.5, 0.5))
             for x in np.arange(-5.0, 20.0, 3.5) for y in (-7.0, 9.2)]
    trees += [(10.5, -3.8), (18.5, 6.3)]
    for tx, ty in trees:
        cv.trunk(tx, ty, rng.uniform(0.15, 0.28), rng.uniform(5.0, 8.0))

    wheeled = Route(
        legs=(
            Leg(((0.0, 0.0), (1.6, 0.0)), pause_s=0.4),  # face the stairs, then...
            Leg(((1.6, 0.0), (0.9, 1.5), (0.9, 3.2), (1.9, 4.1), (7.1, 4.1), (9.2, 4.1)),
                fast_turn=True),  # ...turn away fast and take the ramp
        ),
        events=(Pedestrian(0.5, ahead_m=4.0), Exposure(7.0, 1.5, 1.9), Occlusion(10.0)),
    )
    legged = Route(
        legs=(
            Leg(((3.0, 0.0), (4.6, 0.0)), pause_s=0.3),
            Leg(((4.6, 0.0), (7.6, 0.0)), speed_mps=0.5),  # stair gait
            Leg(((7.6, 0.0), (7.9, -1.5), (8.5, -2.6)), fast_turn=True),
        ),
        events=(Pedestrian(0.3, ahead_m=4.0), Exposure(6.0, 1.5, 0.45), Occlusion(8.5)),
    )
    return cv, {"wheeled": wheeled, "legged": legged}, "pavement, stairs and ramp to a terrace"


# --------------------------------------------------------------------------------------
# forest-trail


def _trail_y(x: np.ndarray | float) -> np.ndarray | float:
    """Centre line of the forest trail (y as a function of x, metres)."""
    return 2.2 * np.sin(np.asarray(x) / 3.2)


def _forest_trail(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-6.0, 32.0), (-12.0, 12.0), "grass", seed)
    rng = np.random.default_rng([seed, 2])
    X = cv.xg
    # Rolling ground and a hill (0.8 m over 8 m, up to ~9°) the trail climbs.
    cv.H += 0.25 * cv.noise(0.07, 3, 1) + 0.03 * cv.noise(0.6, 3, 2)
    cv.H += 0.8 * np.clip((X - 9.0) / 8.0, 0, 1) ** 2 * (3 - 2 * np.clip((X - 9.0) / 8.0, 0, 1))

    xs = np.arange(-6.0, 32.01, 0.25)
    centre = np.stack([xs, _trail_y(xs)], 1)
    trail = cv.band(centre, 0.7) | (cv.band(centre, 0.95) & (cv.noise(1.5, 2, 3) > 0.1))
    cv.C[trail] = CLS["dirt"]
    # Worn 3 cm into the ground, with soft (blurred) edges rather than a cut.
    k = round(0.3 / cv.res) | 1
    cv.H -= 0.03 * cv2.blur(trail.astype(np.float32), (k, k))

    # Mud puddle on the trail's left half at x ~ 9.5.
    mx, my = 9.5, float(_trail_y(9.5)) + 0.35
    puddle = (np.hypot((X - mx) / 0.9, (cv.yg - my) / 0.55) < 1 + 0.15 * cv.noise(2.0, 2, 4))
    cv.C[puddle] = CLS["mud"]
    # Water settles flat at the puddle's lowest point.
    cv.H[puddle] = np.minimum(cv.H[puddle], float(cv.H[puddle].min()) + 0.005)

    # Roots: sharp 7 cm ridges across the right half of the trail (a step for small wheels).
    for rx in (4.2, 13.5):
        yc = float(_trail_y(rx))
        root = cv.band(np.array([[rx - 0.15, yc - 0.9], [rx + 0.1, yc + 0.05]]), 0.045)
        cv.H[root] += 0.07
        cv.C[root] = CLS["dirt"]

    wheeled_pts = []
    for x in np.arange(0.0, 12.5, 1.0):
        off = 0.0
        if 3.2 <= x <= 5.2 or 12.5 <= x <= 14.5:
            off = 0.45  # pass the roots on their free (left) side
        if 8.0 <= x <= 11.0:
            off = -0.6  # pass the puddle on the right
        wheeled_pts.append((float(x), float(_trail_y(x)) + off))
    wheeled = Route(
        legs=(
            # Start facing off the trail into the bushes, then swing onto the trail fast.
            Leg(((0.0, -0.6), (0.0, -0.1)), speed_mps=0.4, pause_s=0.3),
            Leg(((0.0, -0.1), *wheeled_pts[1:]), fast_turn=True, speed_mps=0.9),
        ),
        events=(Pedestrian(3.5), Exposure(7.5, 1.5, 0.45), Occlusion(10.0)),
    )
    # The legged robot cuts the bend straight across grass and rough ground.
    legged = Route(
        legs=(
            Leg(((0.0, -0.2), (3.0, -0.1), (5.6, 0.3)), pause_s=0.3),
            Leg(((5.6, 0.3), (6.4, float(_trail_y(6.4))), (8.0, float(_trail_y(8.0)))),
                fast_turn=True),
        ),
        events=(Pedestrian(0.8), Exposure(5.5, 1.5, 1.9), Occlusion(10.5)),
    )
    legged_line = _route_points(legged)
    for i, (rx, ry) in enumerate(((1.5, -0.35), (2.6, 0.25), (5.5, 0.55))):
        cv.blob(rx, ry, 0.22, 0.13, "rocks", 0.3, 200 + i)  # rough ground on the shortcut

    wheel_line = np.asarray(wheeled_pts)

    def free(x: float, y: float, clearance: float) -> bool:
        return (abs(y - float(_trail_y(x))) > 1.2 + clearance
                and _dist_to_polyline(x, y, legged_line) > 0.6 + clearance
                and _dist_to_polyline(x, y, wheel_line) > 0.6 + clearance)

    for i, (bx, by) in enumerate(_scatter(rng, 45, (-5, 31), (-11, 11),
                                          lambda x, y: free(x, y, 0.8), 1.3)):
        cv.blob(bx, by, rng.uniform(0.45, 1.0), rng.uniform(0.5, 1.2), "bushes", 0.35,
                300 + i, exponent=0.7)
    for i, (bx, by) in enumerate(_scatter(rng, 25, (-5, 31), (-11, 11),
                                          lambda x, y: free(x, y, 0.4), 1.0)):
        cv.blob(bx, by, rng.uniform(0.15, 0.6), rng.uniform(0.1, 0.5), "rocks", 0.3, 400 + i)
    for tx, ty in _scatter(rng, 70, (-5.5, 31.5), (-11.5, 11.5),
                           lambda x, y: free(x, y, 1.0), 1.6):
        cv.trunk(tx, ty, rng.uniform(0.12, 0.32), rng.uniform(6.0, 9.0))
    return cv, {"wheeled": wheeled, "legged": legged}, "dirt trail through a wood"


# --------------------------------------------------------------------------------------
# rocky-passage


def _passage_half_width(x: np.ndarray) -> np.ndarray:
    """Half-width (m) of the rocky corridor: 3 m, narrowing to 1.3 m between x = 4 and 13."""
    return np.interp(x, [-6, 4, 13, 19, 24, 30], [3.0, 3.0, 1.3, 1.3, 2.5, 2.5])


def _rocky_passage(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-6.0, 30.0), (-9.0, 9.0), "gravel", seed)
    rng = np.random.default_rng([seed, 3])
    X, Y = cv.xg, cv.yg
    cv.H += 0.02 * X + 0.12 * cv.noise(0.15, 3, 1) + 0.006 * cv.noise(6.0, 2, 2)
    floor = cv.H.copy()

    # Rock walls: rise steeply beyond the corridor edge, with a craggy, noisy face.
    edge = _passage_half_width(X) + 0.35 * cv.noise(0.5, 3, 3)
    beyond = np.abs(Y) - edge
    wall_h = np.clip(beyond / 0.25, 0, 1) * (2.6 + 1.2 * cv.noise(0.3, 3, 4)) \
        + 0.25 * cv.noise(2.0, 3, 5) * (beyond > 0)
    wall = beyond > 0
    cv.H[wall] = floor[wall] + np.maximum(wall_h[wall], 0.3)
    cv.C[wall] = CLS["rocks"]

    # Mud patch on the left-hand side of the narrowing, slightly sunk.
    mud = np.hypot((X - 7.2) / 1.7, (Y + 0.55) / 1.15) < 1 + 0.12 * cv.noise(1.5, 2, 6)
    mud &= ~wall
    cv.C[mud] = CLS["mud"]
    cv.H[mud] = floor[mud] - 0.03 + 0.002 * cv.noise(3.0, 1, 7)[mud]

    wheeled = Route(
        legs=(
            Leg(((-1.0, 0.0), (2.0, 0.1)), pause_s=0.4),  # stop: mud ahead
            Leg(((2.0, 0.1), (3.0, 1.0), (5.0, 1.3), (7.5, 1.35), (10.0, 0.6), (12.0, 0.2)),
                fast_turn=True),
        ),
        events=(Pedestrian(3.5, duration_s=3.0, speed_mps=1.0), Exposure(8.0, 1.5, 1.9),
                Occlusion(10.5)),
    )
    legged = Route(
        legs=(
            Leg(((1.0, -0.2), (4.0, -0.4), (7.4, -0.55)), pause_s=0.3),  # straight through mud
            Leg(((7.4, -0.55), (8.0, 0.6), (9.0, 0.8)), fast_turn=True),
        ),
        events=(Pedestrian(0.8, duration_s=3.0, speed_mps=1.0), Exposure(5.5, 1.5, 0.45),
                Occlusion(8.0)),
    )
    wheel_line = _route_points(wheeled)
    legged_line = _route_points(legged)
    for i, (rx, ry) in enumerate(((3.5, -0.2), (9.0, -0.35), (11.2, 0.1))):
        cv.blob(rx, ry, 0.2, 0.12, "rocks", 0.3, 500 + i)  # small stones to step over

    def keep(x: float, y: float) -> bool:
        return (abs(y) < float(_passage_half_width(np.array(x))) + 0.2
                and _dist_to_polyline(x, y, wheel_line) > 1.1
                and _dist_to_polyline(x, y, legged_line) > 0.9)

    for i, (bx, by) in enumerate(_scatter(rng, 16, (-5, 29), (-3.5, 3.5), keep, 1.0)):
        cv.blob(bx, by, rng.uniform(0.25, 0.7), rng.uniform(0.2, 0.7), "rocks", 0.35, 600 + i)
    # Pebbles scattered everywhere on the floor (a few cm: rough but drivable).
    for i, (bx, by) in enumerate(_scatter(rng, 60, (-5, 29), (-3, 3),
                                          lambda x, y: not mud[cv.index(x, y)], 0.4)):
        cv.blob(bx, by, rng.uniform(0.05, 0.1), rng.uniform(0.02, 0.035), "gravel", 0.2, 700 + i)
    return cv, {"wheeled": wheeled, "legged": legged}, "gravel corridor between rock walls"


# --------------------------------------------------------------------------------------
# flat (for tests and calibration; not bundled)


def _flat(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-5.0, 45.0), (-25.0, 25.0), "paved", seed)
    straight = Route(legs=(Leg(((0.0, 0.0), (10.0, 0.0))),))
    return cv, {"wheeled": straight, "legged": straight}, "an exactly flat paved plane at z = 0"


_BUILDERS: dict[str, Callable[[int], tuple[_Canvas, dict[str, Route], str]]] = {
    "stairs-plaza": _stairs_plaza,
    "forest-trail": _forest_trail,
    "rocky-passage": _rocky_passage,
}
_HIDDEN: dict[str, Callable[[int], tuple[_Canvas, dict[str, Route], str]]] = {"flat": _flat}
SCENE_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def _shade(H: np.ndarray, res: float) -> np.ndarray:
    """Sun visibility (0 in cast shadow, 1 lit) times ambient occlusion, per cell.

    The sun is fixed and the world static, so shadows are computed once per scene by
    marching from every cell towards the sun over the heightfield (whole-grid shifts).
    """
    ny, nx = H.shape
    lit = np.ones_like(H, dtype=np.float32)
    horiz = np.hypot(SUN_DIR[0], SUN_DIR[1])
    tan_elev = SUN_DIR[2] / horiz
    max_rise = float(H.max() - H.min())
    dist = 2 * res
    while dist * tan_elev < max_rise + 0.1:
        di = round(dist * SUN_DIR[1] / horiz / res)
        dj = round(dist * SUN_DIR[0] / horiz / res)
        if abs(di) >= ny or abs(dj) >= nx:
            break
        # shifted[i, j] = H[i + di, j + dj] (edge cells see no occluder beyond the grid).
        shifted = np.full_like(H, -np.inf)
        src_i = slice(max(di, 0), ny + min(di, 0))
        dst_i = slice(max(-di, 0), ny + min(-di, 0))
        src_j = slice(max(dj, 0), nx + min(dj, 0))
        dst_j = slice(max(-dj, 0), nx + min(-dj, 0))
        shifted[dst_i, dst_j] = H[src_i, src_j]
        lit = np.minimum(lit, np.clip((H + dist * tan_elev - shifted) / 0.05 + 0.5, 0, 1))
        dist += max(res, 0.04 * dist)
    # Ambient occlusion: cells below their surroundings (the foot of a wall) get darker.
    k = max(3, round(0.6 / res) | 1)
    around = cv2.blur(H, (k, k))
    ao = np.clip(1.0 - 0.8 * (around - H), 0.55, 1.0)
    return (lit * ao).astype(np.float32)


@functools.lru_cache(maxsize=4)
def build_scene(name: str, seed: int) -> Scene:
    """Build (and cache) scene ``name`` for ``seed``. Raises CatvizError for unknown names."""
    builder = _BUILDERS.get(name) or _HIDDEN.get(name)
    if builder is None:
        raise CatvizError(
            f"unknown catworld scene {name!r}; choose one of: {', '.join(SCENE_NAMES)}"
        )
    cv, routes, description = builder(seed)
    H = cv.H.astype(np.float32)
    return Scene(
        name=name,
        description=description,
        seed=seed,
        x0=cv.x0,
        y0=cv.y0,
        res=cv.res,
        height=H,
        classes=cv.C,
        routes=routes,
        shade=_shade(H, cv.res),
        max_height=float(H.max()),
    )
