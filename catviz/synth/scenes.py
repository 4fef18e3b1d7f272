"""catworld scenes: small outdoor worlds as a 2.5-D heightfield with a class per cell.

A :class:`Scene` is a regular grid over the world frame ``odom`` (x, y in metres, z up):
``height[iy, ix]`` is the surface height (m) and ``classes[iy, ix]`` the terrain class id
of :mod:`catviz.core.terrain` at cell centre ``(x0 + ix * res, y0 + iy * res)``. Geometry is
real: stairs are steps in the heightfield, rocks, bushes, walls and tree trunks stick up.
A heightfield cannot overhang, so trees are trunks without canopies.

Each scene also carries its routes (one for wheeled robots, one for the legged robot,
see :mod:`catviz.synth.trajectories`) and the events of those runs, because both depend
on the layout. A scene is a pure function of its name and the seed: both runs of a scene
see the same world, and every seed builds a different layout (obstacle positions, depths
and sides, sizes, counts, scenery, event times).

Every scene is a course from the common start (0, 0) along +x with two legged-only
obstacle bands (:class:`Obstacle`; classes stairs, rocks or mud) next to shared ground
(paved, dirt, grass, gravel). The legged robot walks straight through both; the wheeled
robot approaches each one facing it, waits, turns away fast and detours through a bypass
lane of shared terrain (see "courses" below). ``rocks`` are crossable stones (5-19 cm);
impassable rock faces and boulders are ``wall``.

The scenes (see recordings/README.md for pictures):

- ``stairs-plaza``: paved plaza; a podium of 2-3 steps up and down across it; a rock
  garden in a gravel bed; grass strips with trees and bushes, benches, a building.
- ``forest-trail``: a dirt trail over a gentle hill through a wood; a mud band (bypassed
  on a gravel patch) and a stony stretch across it; a 7 cm root ridge behind the start.
- ``rocky-passage``: a gravel corridor between rock walls (class wall) with boulders
  (wall), pebbles, a band of stones and a mud patch. The scene type held out of training.
- ``street-kerb``: a street, a 12-18 cm kerb (class stairs: a one-step stair) with a
  dropped-kerb ramp, the pavement, a grass verge with mud and a gravel path, a facade.
- ``mud-field``: a grass field with a dirt track, a wide mud band (bypassed on a gravel
  track) and a patch of small boulders, hedges and trees.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from catviz.catalog import SCENE_NAMES
from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_CLASSES
from catviz.synth.events import Exposure, Occlusion, Pedestrian
from catviz.synth.noise import fbm
from catviz.synth.routes import Leg, Route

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
    # (ny, nx) float32 sun visibility * AO; build_scene always sets it
    shade: np.ndarray | None = field(default=None, repr=False)
    max_height: float = 0.0
    obstacles: tuple = ()  # the course's Obstacle bands, in the order the routes meet them

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape  # type: ignore[return-value]

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest cell indices (iy, ix) of world points, clamped to the grid."""
        ny, nx = self.shape
        ix = np.clip(np.rint((np.asarray(x) - self.x0) / self.res), 0, nx - 1).astype(np.int32)
        iy = np.clip(np.rint((np.asarray(y) - self.y0) / self.res), 0, ny - 1).astype(np.int32)
        return iy, ix

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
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

    def __init__(
        self, x_range: tuple[float, float], y_range: tuple[float, float], fill: str, seed: int
    ) -> None:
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
        self.obstacles: tuple = ()

    def noise(self, frequency: float, octaves: int, salt: int) -> np.ndarray:
        return fbm(self.xg, self.yg, self.seed + salt, frequency, octaves)

    def _px(self, pts: np.ndarray | list[tuple[float, float]]) -> np.ndarray:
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
        return (
            min(ny - 1, max(0, round((y - self.y0) / self.res))),
            min(nx - 1, max(0, round((x - self.x0) / self.res))),
        )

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

    def blob(
        self,
        cx: float,
        cy: float,
        radius: float,
        height: float,
        cls: str,
        lumpiness: float,
        salt: int,
        exponent: float = 0.5,
    ) -> None:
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


def _scatter(
    rng: np.random.Generator,
    n: int,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    keep: Callable[[float, float], bool],
    min_gap: float,
) -> list[tuple[float, float]]:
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
    u = np.clip(
        ((x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1]) / np.maximum((ab**2).sum(1), 1e-9),
        0,
        1,
    )
    px = a[:, 0] + u * ab[:, 0]
    py = a[:, 1] + u * ab[:, 1]
    return float(np.min(np.hypot(px - x, py - y)))


def _route_points(route: Route) -> np.ndarray:
    return np.concatenate([np.asarray(leg.points, float) for leg in route.legs])


# --------------------------------------------------------------------------------------
# courses: the layout every scene shares
#
# Every scene is a course along +x from the common start (0, 0): both robots start there,
# facing +x (paired runs). Two legged-only obstacle bands (see :class:`Obstacle`) lie
# across the course, each leaving a bypass lane of shared terrain on alternating sides.
# The legged robot walks straight through both; the wheeled robot approaches each one
# slowly, facing it, waits in front of it, then turns away fast and detours through the
# lane. Positions, depths, sides, sizes, counts and the scenery differ with the seed.

STOP_M = 0.8  # the wheeled robot stops this far before an obstacle (kerb: further)
LANE_MARGIN_M = 0.7  # bypass lane centre beyond the obstacle's inner edge
EDGE_JITTER_M = 0.15  # obstacle outlines are lumpy, but only ever shrink inwards
WHEELED_APPROACH_MPS = 0.85
LEGGED_MPS = 0.9
PAUSE_S = 0.6  # the wheeled robot waits this long in front of each obstacle


@dataclass(frozen=True)
class Obstacle:
    """A legged-only band across the course, as the route planner sees it (metres).

    It covers x in [x0, x1] and, across the course, every y on the side away from
    ``side`` up to ``inner`` (``side`` = +1: y <= inner; -1: y >= -inner). The wheeled
    bypass lane runs along y = :attr:`lane_y`. ``cls`` names its terrain class.
    """

    cls: str
    x0: float
    x1: float
    side: int
    inner: float
    stop_m: float = STOP_M

    @property
    def lane_y(self) -> float:
        return self.side * (self.inner + LANE_MARGIN_M)

    def y_range(self, outer: float) -> tuple[float, float]:
        """(y_lo, y_hi) of the band when the course is ``outer`` metres half-wide."""
        return (-outer, self.inner) if self.side > 0 else (-self.inner, outer)


def _layout(
    rng: np.random.Generator,
    kinds: list[tuple[str, float, float]],
    first_x: tuple[float, float] = (1.6, 2.1),
    gap: tuple[float, float] = (1.2, 1.7),
    inner: tuple[float, float] = (0.55, 0.8),
) -> list[Obstacle]:
    """Obstacles ``(class, depth, stop_m)`` one after the other along +x, sides alternating."""
    side = int(rng.choice([-1, 1]))
    x = float(rng.uniform(*first_x))
    out = []
    for cls, depth, stop in kinds:
        x0 = x + stop - STOP_M  # a kerb's longer stop keeps its approach as long
        out.append(Obstacle(cls, x0, x0 + depth, side, float(rng.uniform(*inner)), stop))
        x = x0 + depth + float(rng.uniform(*gap))
        side = -side
    return out


def _local_corners(points: list[tuple[float, float]], r: float = 0.4) -> tuple:
    """The polyline with extra points ``r`` either side of each corner, so the planner's
    corner cutting stays within ``r`` of the corner (it never cuts into an obstacle)."""
    p = [np.asarray(q, float) for q in points]
    out = [p[0]]
    for a, v, b in zip(p[:-2], p[1:-1], p[2:], strict=True):
        la, lb = np.linalg.norm(v - a), np.linalg.norm(b - v)
        rr = min(r, 0.3 * la, 0.3 * lb)
        out += [v - rr * (v - a) / la, v, v + rr * (b - v) / lb]
    out.append(p[-1])
    return tuple((float(q[0]), float(q[1])) for q in out)


def _course_routes(rng: np.random.Generator, obstacles: list[Obstacle]) -> dict[str, Route]:
    """Paired routes from (0, 0) over a course of obstacles (see the section comment)."""
    legs = []
    pos = (0.0, 0.0)
    for k, ob in enumerate(obstacles):
        stop = (ob.x0 - ob.stop_m, pos[1])
        nxt = obstacles[k + 1] if k + 1 < len(obstacles) else None
        if k == 0:  # face the first obstacle from the start and drive up to it slowly
            legs.append(Leg((pos, stop), speed_mps=WHEELED_APPROACH_MPS, pause_s=PAUSE_S))
        entry = (stop[0] + 0.5, ob.lane_y)
        exit_ = (ob.x1 + 0.4, ob.lane_y)
        if nxt is not None:  # the lane leads straight at the next obstacle: stop before it
            end = (nxt.x0 - nxt.stop_m, ob.lane_y)
            pts = [stop, entry, exit_, end] if end[0] > exit_[0] + 0.3 else [stop, entry, end]
            legs.append(
                Leg(
                    _local_corners(pts),
                    speed_mps=WHEELED_APPROACH_MPS + 0.1,
                    pause_s=PAUSE_S,
                    fast_turn=True,
                )
            )
            pos = end
        else:
            end = (ob.x1 + 1.5, ob.lane_y)
            legs.append(Leg(_local_corners([stop, entry, exit_, end]), fast_turn=True))
    wheeled = Route(legs=tuple(legs), events=_events(rng, 0.0))
    last = obstacles[-1]
    away = float(rng.choice([-1, 1]))
    legged = Route(
        legs=(
            Leg(((0.0, 0.0), (last.x1 + 0.6, 0.0)), speed_mps=LEGGED_MPS, pause_s=0.2),
            Leg(((last.x1 + 0.6, 0.0), (last.x1 + 1.0, away * 1.2)), fast_turn=True),
        ),
        events=_events(rng, 0.5),
    )
    return {"wheeled": wheeled, "legged": legged}


def _events(rng: np.random.Generator, shift: float) -> tuple:
    return (
        Pedestrian(
            float(rng.uniform(0.3, 1.2)) + shift,
            ahead_m=float(rng.uniform(3.5, 5.0)),
            direction=int(rng.choice([-1, 1])),
        ),
        Exposure(float(rng.uniform(5.0, 7.0)), 1.5, float(rng.choice([1.9, 0.45]))),
        Occlusion(float(rng.uniform(8.0, 9.5))),
    )


def _band(cv: _Canvas, ob: Obstacle, y_lo: float, y_hi: float, salt: int) -> np.ndarray:
    """Cells of an obstacle band with a lumpy outline that only ever shrinks inwards."""
    a = 0.5 + 0.5 * cv.noise(1.2, 2, salt)
    b = 0.5 + 0.5 * cv.noise(1.2, 2, salt + 1)
    j = EDGE_JITTER_M
    gx, gy = cv.xg, cv.yg
    return (gx > ob.x0 + j * a) & (gx < ob.x1 - j * b) & (gy > y_lo + j * b) & (gy < y_hi - j * a)


def _paint_mud(cv: _Canvas, ob: Obstacle, y_lo: float, y_hi: float, salt: int) -> np.ndarray:
    """A mud band, sunk 3 cm with soft edges, with flat puddles in it."""
    mud = _band(cv, ob, y_lo, y_hi, salt)
    cv.C[mud] = CLS["mud"]
    k = round(0.2 / cv.res) | 1
    cv.H -= 0.03 * cv2.blur(mud.astype(np.float32), (k, k))
    return mud


def _paint_rocks(
    cv: _Canvas,
    rng: np.random.Generator,
    ob: Obstacle,
    y_lo: float,
    y_hi: float,
    salt: int,
    max_h: float = 0.16,
) -> np.ndarray:
    """A patch of crossable stones (5-19 cm: a step for wheels, not for legs)."""
    patch = _band(cv, ob, y_lo, y_hi, salt)
    cv.C[patch] = CLS["rocks"]
    area = (ob.x1 - ob.x0) * (y_hi - y_lo)
    pts = _scatter(
        rng,
        int(area / 0.22),
        (ob.x0 + 0.15, ob.x1 - 0.15),
        (y_lo + 0.2, y_hi - 0.2),
        lambda x, y: bool(patch[cv.index(x, y)]),
        0.28,
    )
    for i, (x, y) in enumerate(pts):
        cv.blob(
            x,
            y,
            float(rng.uniform(0.1, 0.2)),
            float(rng.uniform(0.05, max_h)),
            "rocks",
            0.3,
            salt + 10 + i,
        )
    return patch


def _paint_stairs(
    cv: _Canvas, ob: Obstacle, y_lo: float, y_hi: float, steps: int, rise: float, tread: float
) -> None:
    """A podium across the course: ``steps`` steps up, a paved landing, steps down."""
    base = float(cv.H[cv.rect(ob.x0 - 0.3, ob.x1 + 0.3, y_lo, y_hi)].mean())
    for k in range(steps):
        for x0 in (ob.x0 + k * tread, ob.x1 - (k + 1) * tread):
            cv.box(cv.rect(x0, x0 + tread, y_lo, y_hi), base + rise * (k + 1), "stairs")
    landing = cv.rect(ob.x0 + steps * tread, ob.x1 - steps * tread, y_lo, y_hi)
    cv.box(landing, base + rise * steps, "paved")


def _clear_of(lines: list[np.ndarray], clearance: float) -> Callable[[float, float], bool]:
    def keep(x: float, y: float) -> bool:
        return all(_dist_to_polyline(x, y, ln) > clearance for ln in lines)

    return keep


def _route_lines(routes: dict[str, Route]) -> list[np.ndarray]:
    return [_route_points(r) for r in routes.values()]


def _obstacle_kinds(
    rng: np.random.Generator, options: list[tuple[str, float, float]]
) -> list[tuple[str, float, float]]:
    """The scene's two obstacles in a seed-dependent order."""
    return [options[i] for i in rng.permutation(len(options))]


# --------------------------------------------------------------------------------------
# stairs-plaza


def _stairs_plaza(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-4.0, 22.0), (-8.0, 8.0), "paved", seed)
    rng = np.random.default_rng([seed, 1])
    gy = cv.yg
    cv.H += 0.003 * cv.noise(1.0, 2, 1)  # a plaza is never perfectly flat
    half = float(rng.uniform(3.2, 4.2))  # half-width of the plaza
    steps, rise = int(rng.integers(2, 4)), float(rng.uniform(0.12, 0.17))
    tread = float(rng.uniform(0.28, 0.35))
    stairs_depth = 2 * steps * tread + float(rng.uniform(0.3, 0.7))
    A, B = _layout(
        rng, [("stairs", stairs_depth, STOP_M), ("rocks", float(rng.uniform(1.0, 1.6)), STOP_M)]
    )
    routes = _course_routes(rng, [A, B])
    cv.obstacles = tuple([A, B])

    # Grass strips beyond the plaza, raised by a 4 cm curb.
    grass = np.abs(gy) > half
    cv.C[grass] = CLS["grass"]
    cv.H[grass] = 0.04 + 0.02 * cv.noise(0.7, 3, 2)[grass]
    _paint_stairs(cv, A, *A.y_range(half), steps, rise, tread)
    # A rock garden in a gravel bed: the gravel (shared) also covers the bypass lane.
    g_lo, g_hi = B.y_range(half)
    lane_edge = B.lane_y + 0.8 * B.side
    bed = cv.rect(B.x0 - 0.5, B.x1 + 0.5, min(g_lo, lane_edge), max(g_hi, lane_edge)) & ~grass
    cv.C[bed] = CLS["gravel"]
    _paint_rocks(cv, rng, B, *B.y_range(half), salt=50)

    lines = _route_lines(routes)
    keep = _clear_of(lines, 1.2)
    # Building at the back with a random roofline and depth.
    back = float(rng.uniform(16.0, 19.0))
    cv.box(cv.rect(back, 22.0, -8.0, 8.0), 4.0 + 2.0 * (cv.noise(0.15, 1, 4) > 0), "wall")
    # Benches (low wall-class blocks) on the plaza, off the routes.
    for bx, by in _scatter(
        rng, int(rng.integers(2, 5)), (-2.0, back - 1.0), (-half + 0.5, half - 0.5), keep, 2.0
    ):
        if not (A.x0 - 0.5 < bx < A.x1 + 0.5):
            cv.box(cv.rect(bx - 0.8, bx + 0.8, by - 0.22, by + 0.22), 0.45, "wall")
    for i, (bx, by) in enumerate(
        _scatter(
            rng,
            int(rng.integers(3, 7)),
            (-3.0, back - 0.5),
            (-7.5, 7.5),
            lambda x, y: abs(y) > half + 0.6,
            1.5,
        )
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.5, 0.8)),
            float(rng.uniform(0.6, 1.0)),
            "bushes",
            0.35,
            100 + i,
            exponent=0.7,
        )
    for tx, ty in _scatter(
        rng,
        int(rng.integers(8, 14)),
        (-3.5, back - 0.5),
        (-7.8, 7.8),
        lambda x, y: abs(y) > half + 0.8,
        2.5,
    ):
        cv.trunk(tx, ty, float(rng.uniform(0.15, 0.28)), float(rng.uniform(5.0, 8.0)))
    return cv, routes, f"plaza with a {steps}-step podium and a rock garden in gravel"


# --------------------------------------------------------------------------------------
# forest-trail


def _forest_trail(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-4.0, 22.0), (-9.0, 9.0), "grass", seed)
    rng = np.random.default_rng([seed, 2])
    gx, gy = cv.xg, cv.yg
    # Rolling ground and a gentle hill (up to ~7 degrees) the trail climbs.
    hill_x, hill_h = float(rng.uniform(4.0, 10.0)), float(rng.uniform(0.2, 0.7))
    u = np.clip((gx - hill_x) / 8.0, 0, 1)
    cv.H += 0.2 * cv.noise(0.07, 3, 1) + 0.03 * cv.noise(0.6, 3, 2) + hill_h * u * u * (3 - 2 * u)
    half = float(rng.uniform(2.4, 3.0))
    # Lumpy, slowly wandering trail edges (the course itself stays on the trail).
    phase, period = float(rng.uniform(0, 6)), float(rng.uniform(2.5, 4.0))
    wobble = float(rng.uniform(0.2, 0.5)) * np.sin(gx / period + phase)
    trail = np.abs(gy - wobble) < half - 0.3 + 0.25 * cv.noise(0.8, 2, 3)
    cv.C[trail] = CLS["dirt"]
    k = round(0.3 / cv.res) | 1
    cv.H -= 0.03 * cv2.blur(trail.astype(np.float32), (k, k))

    kinds = _obstacle_kinds(
        rng,
        [
            ("mud", float(rng.uniform(1.0, 1.6)), STOP_M),
            ("rocks", float(rng.uniform(0.9, 1.4)), STOP_M),
        ],
    )
    obs = _layout(rng, kinds)
    routes = _course_routes(rng, obs)
    cv.obstacles = tuple(obs)
    for i, ob in enumerate(obs):
        if ob.cls == "mud":
            # The trail was patched with gravel where it bypasses the mud.
            lane = (np.abs(gy - ob.lane_y) < 0.75) & (gx > ob.x0 - 1.0) & (gx < ob.x1 + 1.0)
            cv.C[lane] = CLS["gravel"]
            _paint_mud(cv, ob, *ob.y_range(half), salt=60 + 10 * i)
        else:
            _paint_rocks(cv, rng, ob, *ob.y_range(half), salt=60 + 10 * i)

    lines = _route_lines(routes)
    # Roots: a 7 cm ridge (dirt: blocks small wheels by its step alone) beside the routes.
    rx = float(rng.uniform(-3.0, -1.0))
    root = cv.band(np.array([[rx, -half], [rx + 0.3, half]]), 0.045)
    cv.H[root] += 0.07
    cv.C[root] = np.where(cv.C[root] == CLS["grass"], CLS["dirt"], cv.C[root])
    keep_bush = _clear_of(lines, 1.6)
    for i, (bx, by) in enumerate(
        _scatter(rng, int(rng.integers(25, 45)), (-3.5, 21.5), (-8.5, 8.5), keep_bush, 1.3)
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.45, 1.0)),
            float(rng.uniform(0.5, 1.2)),
            "bushes",
            0.35,
            300 + i,
            exponent=0.7,
        )
    for tx, ty in _scatter(
        rng, int(rng.integers(40, 70)), (-3.8, 21.8), (-8.8, 8.8), _clear_of(lines, 2.0), 1.6
    ):
        cv.trunk(tx, ty, float(rng.uniform(0.12, 0.32)), float(rng.uniform(6.0, 9.0)))
    return cv, routes, "dirt trail through a wood, with a mud band and a stony stretch"


# --------------------------------------------------------------------------------------
# rocky-passage (the scene type held out of training)


def _rocky_passage(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-4.0, 22.0), (-7.0, 7.0), "gravel", seed)
    rng = np.random.default_rng([seed, 3])
    gx, gy = cv.xg, cv.yg
    cv.H += 0.015 * gx + 0.1 * cv.noise(0.15, 3, 1) + 0.006 * cv.noise(6.0, 2, 2)
    kinds = _obstacle_kinds(
        rng,
        [
            ("mud", float(rng.uniform(1.0, 1.8)), STOP_M),
            ("rocks", float(rng.uniform(0.9, 1.5)), STOP_M),
        ],
    )
    obs = _layout(rng, kinds)
    routes = _course_routes(rng, obs)
    cv.obstacles = tuple(obs)
    # Rock walls (class wall: impassable) beyond the corridor, craggy and noisy.
    half = max(abs(ob.lane_y) for ob in obs) + float(rng.uniform(0.9, 1.5))
    floor = cv.H.copy()
    beyond = np.abs(gy) - (half + 0.3 * (0.5 + 0.5 * cv.noise(0.5, 3, 3)))
    wall = beyond > 0
    wall_h = np.clip(beyond / 0.25, 0, 1) * (2.6 + 1.2 * cv.noise(0.3, 3, 4)) + 0.25 * cv.noise(
        2.0, 3, 5
    )
    cv.H[wall] = floor[wall] + np.maximum(wall_h[wall], 0.3)
    cv.C[wall] = CLS["wall"]
    for i, ob in enumerate(obs):
        if ob.cls == "mud":
            _paint_mud(cv, ob, *ob.y_range(half), salt=70 + 10 * i)
        else:
            _paint_rocks(cv, rng, ob, *ob.y_range(half), salt=70 + 10 * i)
    lines = _route_lines(routes)
    keep = _clear_of(lines, 1.0)
    # Boulders (too tall for anyone: class wall) and pebbles (gravel, a few cm) elsewhere.
    for i, (bx, by) in enumerate(
        _scatter(rng, int(rng.integers(6, 14)), (-3.5, 21.5), (-half, half), keep, 1.2)
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.3, 0.7)),
            float(rng.uniform(0.4, 0.8)),
            "wall",
            0.35,
            600 + i,
        )
    free = np.isin(cv.C, [CLS["gravel"]])
    for i, (bx, by) in enumerate(
        _scatter(
            rng,
            50,
            (-3.5, 21.5),
            (-half, half),
            lambda x, y: bool(free[cv.index(x, y)]) and _clear_of(lines, 0.5)(x, y),
            0.4,
        )
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.05, 0.1)),
            float(rng.uniform(0.02, 0.035)),
            "gravel",
            0.2,
            700 + i,
        )
    return cv, routes, "gravel corridor between rock walls, with stones and mud"


# --------------------------------------------------------------------------------------
# street-kerb


def _street_kerb(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-4.0, 22.0), (-8.0, 8.0), "paved", seed)
    rng = np.random.default_rng([seed, 4])
    gx, gy = cv.xg, cv.yg
    cv.H += 0.003 * cv.noise(1.0, 2, 1)
    kerb_h, kerb_w = float(rng.uniform(0.12, 0.18)), float(rng.uniform(0.15, 0.2))
    ramp_len = 0.9
    A, B = _layout(
        rng, [("stairs", kerb_w, ramp_len + 0.6), ("mud", float(rng.uniform(1.0, 1.6)), STOP_M)]
    )
    routes = _course_routes(rng, [A, B])
    cv.obstacles = tuple([A, B])
    # The kerb (a one-step stair) up to the pavement, with a dropped kerb (a paved ramp in
    # the street) in the wheeled robot's lane.
    walk = gx >= A.x0
    cv.H[walk] += kerb_h
    cv.C[(gx >= A.x0) & (gx < A.x1)] = CLS["stairs"]
    lane_side = A.side * gy > A.inner
    ramp = lane_side & (gx >= A.x0 - ramp_len) & (gx < A.x1)
    cv.H[ramp] = (cv.H - kerb_h * walk)[ramp] + kerb_h * np.clip(
        (gx[ramp] - A.x0 + ramp_len) / ramp_len, 0, 1
    )
    cv.C[ramp] = CLS["paved"]
    # A grass verge across the pavement, a mud patch in it and a gravel path through it.
    v0, v1 = B.x0 - float(rng.uniform(0.3, 0.8)), B.x1 + float(rng.uniform(0.3, 0.8))
    verge = (gx >= v0) & (gx < v1)
    cv.C[verge] = CLS["grass"]
    cv.H[verge] += 0.01 * cv.noise(0.8, 3, 5)[verge]
    path = verge & (np.abs(gy - B.lane_y) < 0.75)
    cv.C[path] = CLS["gravel"]
    _paint_mud(cv, B, *B.y_range(8.0), salt=80)
    lines = _route_lines(routes)
    # Trees in the verge, a building facade with a random roofline at the back, parked
    # cars (boxes) along the street.
    for tx, ty in _scatter(
        rng, int(rng.integers(2, 5)), (v0 + 0.3, v1 - 0.3), (-7.5, 7.5), _clear_of(lines, 1.5), 2.5
    ):
        cv.trunk(tx, ty, float(rng.uniform(0.15, 0.25)), float(rng.uniform(5.0, 8.0)))
    back = float(rng.uniform(max(14.0, v1 + 3.0), 19.0))
    cv.box(cv.rect(back, 22.0, -8.0, 8.0), kerb_h + 5.0 + 2.0 * (cv.noise(0.2, 1, 6) > 0), "wall")
    for bx, by in _scatter(
        rng, int(rng.integers(2, 5)), (-3.5, A.x0 - 2.5), (-7.5, 7.5), _clear_of(lines, 2.2), 4.5
    ):
        cv.box(cv.rect(bx - 2.0, bx + 2.0, by - 0.85, by + 0.85), 1.4, "wall")
    for i, (bx, by) in enumerate(
        _scatter(
            rng,
            int(rng.integers(2, 6)),
            (v1 + 0.5, back - 0.5),
            (-7.5, 7.5),
            _clear_of(lines, 1.5),
            1.5,
        )
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.4, 0.7)),
            float(rng.uniform(0.5, 0.9)),
            "bushes",
            0.35,
            400 + i,
            exponent=0.7,
        )
    return cv, routes, f"street with a {kerb_h * 100:.0f} cm kerb and a muddy grass verge"


# --------------------------------------------------------------------------------------
# mud-field


def _mud_field(seed: int) -> tuple[_Canvas, dict[str, Route], str]:
    cv = _Canvas((-4.0, 22.0), (-9.0, 9.0), "grass", seed)
    rng = np.random.default_rng([seed, 5])
    gx, gy = cv.xg, cv.yg
    cv.H += 0.15 * cv.noise(0.08, 3, 1) + 0.02 * cv.noise(0.8, 3, 2)
    half = float(rng.uniform(3.0, 4.0))
    kinds = _obstacle_kinds(
        rng,
        [
            ("mud", float(rng.uniform(1.4, 2.2)), STOP_M),
            ("rocks", float(rng.uniform(1.0, 1.5)), STOP_M),
        ],
    )
    obs = _layout(rng, kinds)
    routes = _course_routes(rng, obs)
    cv.obstacles = tuple(obs)
    # A dirt farm track along the course; gravel where it skirts the mud.
    track = np.abs(gy) < 1.1 + 0.2 * cv.noise(0.6, 2, 3)
    cv.C[track] = CLS["dirt"]
    for i, ob in enumerate(obs):
        if ob.cls == "mud":
            lane = (np.abs(gy - ob.lane_y) < 0.8) & (gx > ob.x0 - 1.5) & (gx < ob.x1 + 1.5)
            cv.C[lane] = CLS["gravel"]
            _paint_mud(cv, ob, *ob.y_range(half + 1.0), salt=90 + 10 * i)
        else:
            _paint_rocks(cv, rng, ob, *ob.y_range(half), salt=90 + 10 * i, max_h=0.18)
    lines = _route_lines(routes)
    # Hedges of bushes along the field's sides, trees beyond them.
    for i, (bx, by) in enumerate(
        _scatter(
            rng,
            int(rng.integers(14, 24)),
            (-3.5, 21.5),
            (-8.5, 8.5),
            lambda x, y: abs(y) > half + 0.8 and _clear_of(lines, 1.5)(x, y),
            1.0,
        )
    ):
        cv.blob(
            bx,
            by,
            float(rng.uniform(0.5, 0.9)),
            float(rng.uniform(0.6, 1.1)),
            "bushes",
            0.35,
            500 + i,
            exponent=0.7,
        )
    for tx, ty in _scatter(
        rng,
        int(rng.integers(6, 14)),
        (-3.5, 21.5),
        (-8.8, 8.8),
        lambda x, y: abs(y) > half + 2.0,
        3.0,
    ):
        cv.trunk(tx, ty, float(rng.uniform(0.15, 0.3)), float(rng.uniform(6.0, 9.0)))
    return cv, routes, "field track with a mud band and a patch of small boulders"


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
    "street-kerb": _street_kerb,
    "mud-field": _mud_field,
}
_HIDDEN: dict[str, Callable[[int], tuple[_Canvas, dict[str, Route], str]]] = {"flat": _flat}
if tuple(_BUILDERS) != SCENE_NAMES:  # catviz.synth names them for the command line
    raise RuntimeError(
        f"catviz.catalog.SCENE_NAMES {SCENE_NAMES} != the builders {tuple(_BUILDERS)}"
    )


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


def check_scene_name(name: str) -> None:
    """A CatvizError naming the scenes there are, unless ``name`` is one."""
    if name not in _BUILDERS and name not in _HIDDEN:
        raise CatvizError(
            f"unknown catworld scene {name!r}; choose one of: {', '.join(SCENE_NAMES)}"
        )


@functools.lru_cache(maxsize=12)
def build_scene(name: str, seed: int) -> Scene:
    """Build (and cache) scene ``name`` for ``seed``. Raises CatvizError for unknown names."""
    check_scene_name(name)
    builder = _BUILDERS.get(name) or _HIDDEN[name]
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
        obstacles=cv.obstacles,
    )
