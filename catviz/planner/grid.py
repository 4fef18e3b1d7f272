"""A local-grid navigation planner: what a field robot's navigation stack does with the
same traversability maps as the paper's greedy pursuit (:mod:`catviz.planner.pursuit`).

Frames: ``odom`` is the world frame of the drive (x, y metres, z up; REP 105); the base
frame is REP 103 (x forward, y left). Poses are ``(x, y, yaw)`` of the base in ``odom``,
yaw in radians from +x, positive to the left. Grid cells are (row, col) with row along
odom y and col along odom x.

Each perception update (:meth:`GridPlanner.observe`):

1. every cell of the profile's map (the model's square on the (T + 1) / 2 scale) is
   lifted to the ground with depth (:func:`catviz.planner.pursuit.ground_points`: the
   back-projected point dropped to the ground, the ground plane where depth is missing),
   out to the profile's horizon, and moved into ``odom`` with the robot's pose; with
   the **geometry layer** (``steps``), a cell whose share of the image holds a step or
   slope beyond the base's limits, from the same depth (a one-frame elevation grid,
   :mod:`catviz.geometry.elevation`), gets the map value 0 first (:func:`rough_cells`);
2. the points are binned into a **rolling grid** of :attr:`GridSettings.cell_m` cells
   centred on the robot (:class:`LocalGrid`): a cell's observation is the mean map value
   of the points in it, blended with what the cell held if it was seen within the
   memory, and stamped with the time;
3. cells not seen for :attr:`GridSettings.memory_s` are forgotten (unknown again): a
   short memory of the last seconds of maps and depth, enough to remember an obstacle
   the camera has turned away from, short enough that a wrong map value does not stay.

Each control step (:meth:`GridPlanner.command`), also between perception updates (the
grid carries the map; the pose comes from odometry):

4. cost: a cell whose map value is below the profile's threshold is masked; every cell
   within the body's circumscribed radius (half the diagonal of its footprint width x
   body length) of a masked cell is blocked (the body would overlap it at some heading,
   and it turns on the spot), cells within the safety buffer beyond that cost
   :attr:`GridSettings.buffer_cost` per metre, unknown cells
   :attr:`GridSettings.unknown_cost` per metre (an unseen cell might be free: the
   search may plan through it, but prefers ground it has seen), known free cells 1;
   blocked cells within :attr:`GridSettings.escape_m` of the robot cost
   :attr:`GridSettings.escape_cost` instead (masked ones :data:`MASKED_ESCAPE` times
   that), so a robot that stands too close to a masked cell, or on one its map got
   wrong, can back out instead of having no path; the cells on and next to the last
   plan's path cost :attr:`GridSettings.commit` less (**commitment**: the plan keeps its
   way round an obstacle until another is clearly cheaper, instead of flipping sides as
   each view shows more of the obstacle);
5. search: Dijkstra from the robot's cell over the 8-connected grid (no corner cutting)
   to the goal, a half-plane (``catviz drive``: x >= the goal line; a cell is in it when
   the whole cell is): the path ends at the cheapest goal cell in the window, or, where
   the goal lies beyond the window, at the edge cell with the least cost plus the
   unknown cost of the straight distance still left to the goal. No reachable goal or
   edge cell: no path;
6. control: the lookahead point is the first path point :attr:`GridSettings.lookahead_m`
   from the robot; when it lies more than :attr:`GridSettings.turn_in_place_deg` off the
   heading the robot **turns on the spot** at :attr:`GridSettings.turn_rate_dps`, else it
   drives the pure-pursuit arc to it at the profile's speed (curvature
   ``2 y / (x^2 + y^2)`` capped at ``1 / min_turn_radius_m``).

Departures from the paper's planner (Sec. IV), each one what a deployed stack has:
the memory (steps 1-3: the paper plans on the current image only), the turn on the spot
(step 6: the paper's pursuit only drives arcs), the search toward a goal over the
grid (steps 4-5: the paper aims at the furthest reachable pixel and drives the straight
line to it), the commitment to the last plan (step 4: the paper keeps no plan from
one image to the next) and the geometry layer (step 1: the paper's planner reads the
map alone; a deployed stack keeps an elevation layer beside the learned one, and a
step a few centimetres high along a dropped kerb's side is below what the map resolves,
docs/planner.md). The maps, their threshold and the footprint are the paper's.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from catviz.geometry.camera import CameraModel
from catviz.geometry.elevation import ElevationGrid, pixel_geometry
from catviz.geometry.trajectory import Footprint
from catviz.geometry.transforms import make_T, rpy_to_matrix
from catviz.planner.pursuit import camera_pixels, curvature_to, ground_points
from catviz.profiles import PlannerLimits, RobotProfile

EDGE_REL = 0.25  # depth edges: a 3 x 3 neighbourhood spanning this share of the depth
_K3 = np.ones((3, 3), np.uint8)
MASKED_ESCAPE = 10.0  # a masked cell near the robot costs this many times the escape cost


@dataclass(frozen=True)
class GridSettings:
    """The grid planner's settings, shared by every profile (metres, seconds, degrees);
    what differs per profile (threshold, speed, tightest turn, footprint, horizon) comes
    from the profile."""

    cell_m: float = 0.1  # grid resolution
    window_m: float = 20.0  # side of the square window centred on the robot
    memory_s: float = 8.0  # cells not seen for this long are unknown again
    blend: float = 0.5  # weight of a new observation on a cell seen within the memory
    unknown_cost: float = 1.5  # cost per metre over unseen cells (seen free ground: 1)
    buffer_cost: float = 4.0  # cost per metre within the safety buffer of masked cells
    escape_m: float = 0.5  # blocked cells this near the robot are costly, not blocked
    escape_cost: float = 30.0  # their cost per metre
    lookahead_m: float = 1.0  # the path point the controller steers to
    turn_in_place_deg: float = 45.0  # turn on the spot when that point is further off
    turn_rate_dps: float = 60.0  # yaw rate of a turn on the spot
    recentre_m: float = 2.0  # shift the window when the robot is this far off its centre
    # Cells on (or next to) the last plan's path cost this much less, so the plan keeps to
    # its way round an obstacle unless another is clearly cheaper: without it each new
    # view of a long obstacle's ends flipped the plan between its two sides, and the robot
    # turned on the spot back and forth until it gave up (forest-trail 3008's root ridge).
    commit: float = 0.25

    def __post_init__(self) -> None:
        if not 0 < self.cell_m < self.window_m / 4:
            raise ValueError(f"cell_m {self.cell_m} must be positive and << window_m")
        if not 0 < self.blend <= 1:
            raise ValueError(f"blend {self.blend} must be in (0, 1]")
        if min(self.unknown_cost, self.buffer_cost, self.escape_cost) < 1:
            raise ValueError("costs per metre are at least 1 (seen free ground)")
        if not 0 <= self.commit < 1:
            raise ValueError(f"commit {self.commit} must be in [0, 1)")


@dataclass(frozen=True)
class Command:
    """A velocity command in the base frame: forward speed (m/s) and yaw rate (rad/s,
    positive to the left); ``v = 0, omega != 0`` turns on the spot."""

    v_mps: float
    omega_rps: float


@dataclass
class GridPlan:
    """One control step's plan. ``path_odom`` (M, 2) from the robot's cell to the target
    (empty without a path, ``note`` then says why); ``lookahead_odom`` the point it
    steers to; ``crossing``: whether the path passes cells the map blocks (only where it
    backs out of them, step 4)."""

    command: Command
    path_odom: np.ndarray
    lookahead_odom: np.ndarray | None
    crossing: bool
    turning_in_place: bool = False
    note: str = ""

    @property
    def has_path(self) -> bool:
        return len(self.path_odom) > 0


@dataclass
class LocalGrid:
    """A rolling window of fused map values in ``odom``: ``value`` (n, n) float32 on the
    map's (T + 1) / 2 scale, NaN unknown; ``seen_s`` (n, n) when each cell was last seen
    (-inf never). Cell (r, c) is centred at ``(x0 + c * cell_m, y0 + r * cell_m)``."""

    cell_m: float
    n: int
    x0: float = 0.0
    y0: float = 0.0
    value: np.ndarray = field(init=False, repr=False)
    seen_s: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.value = np.full((self.n, self.n), np.nan, np.float32)
        self.seen_s = np.full((self.n, self.n), -np.inf)

    def centre_on(self, x: float, y: float) -> None:
        """Put (x, y) at the window's centre, shifting by whole cells (what falls out of
        the window is forgotten, what comes in is unknown)."""
        half = (self.n // 2) * self.cell_m
        dc = round((x - half - self.x0) / self.cell_m)
        dr = round((y - half - self.y0) / self.cell_m)
        if dc == 0 and dr == 0:
            return
        self.value = _shifted(self.value, dr, dc, np.nan)
        self.seen_s = _shifted(self.seen_s, dr, dc, -np.inf)
        self.x0 += dc * self.cell_m
        self.y0 += dr * self.cell_m

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of odom points (K, 2), unclipped (may lie outside the window)."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        cols = np.rint((xy[:, 0] - self.x0) / self.cell_m).astype(np.int64)
        rows = np.rint((xy[:, 1] - self.y0) / self.cell_m).astype(np.int64)
        return rows, cols

    def centres(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Odom (x, y) of cell centres, (K, 2)."""
        return np.stack([self.x0 + cols * self.cell_m, self.y0 + rows * self.cell_m], axis=-1)

    def forget(self, now_s: float, memory_s: float) -> None:
        """Cells last seen more than ``memory_s`` before ``now_s`` become unknown."""
        self.value[self.seen_s < now_s - memory_s] = np.nan

    def fuse(
        self, xy: np.ndarray, values: np.ndarray, now_s: float, memory_s: float, blend: float
    ) -> None:
        """Fuse one observation: odom points (K, 2) with map values (K,). Per cell the
        mean of its points; blended ``blend : 1 - blend`` with the cell's value when it
        was seen within ``memory_s``, else replacing it."""
        rows, cols = self.cell_of(xy)
        ok = (rows >= 0) & (rows < self.n) & (cols >= 0) & (cols < self.n) & np.isfinite(values)
        flat = rows[ok] * self.n + cols[ok]
        counts = np.bincount(flat, minlength=self.n * self.n).reshape(self.n, self.n)
        sums = np.bincount(flat, weights=values[ok], minlength=self.n * self.n)
        seen = counts > 0
        obs = sums.reshape(self.n, self.n)[seen] / counts[seen]
        recent = self.seen_s[seen] >= now_s - memory_s
        old = self.value[seen]
        keep = recent & np.isfinite(old)
        self.value[seen] = np.where(keep, (1 - blend) * old + blend * obs, obs)
        self.seen_s[seen] = now_s


def _shifted(a: np.ndarray, dr: int, dc: int, fill: float) -> np.ndarray:
    """``a`` moved so that old cell (r, c) lands on (r - dr, c - dc); ``fill`` elsewhere."""
    n_r, n_c = a.shape
    out = np.full_like(a, fill)
    src_r = slice(max(dr, 0), n_r + min(dr, 0))
    dst_r = slice(max(-dr, 0), n_r + min(-dr, 0))
    src_c = slice(max(dc, 0), n_c + min(dc, 0))
    dst_c = slice(max(-dc, 0), n_c + min(-dc, 0))
    if src_r.start < src_r.stop and src_c.start < src_c.stop:
        out[dst_r, dst_c] = a[src_r, src_c]
    return out


def depth_edges(depth: np.ndarray, rel: float = EDGE_REL) -> np.ndarray:
    """(H, W) bool: pixels whose 3 x 3 neighbourhood spans more than ``rel`` of their
    depth, or touches invalid depth (NaN). Their map value and their depth may come from
    the two sides of an edge (the map and the depth are sampled one pixel apart at most,
    and the sensor mixes the two at a silhouette), which would put an obstacle's value
    on the ground behind it, a streak along the ray. Flat ground spans ~14 % over 3 rows
    at 8 m from a camera 0.5 m up, so it stays."""
    valid = np.isfinite(depth)
    hi = cv2.dilate(np.where(valid, depth, np.float32(1e4)).astype(np.float32), _K3)
    lo = cv2.erode(np.where(valid, depth, np.float32(0.0)).astype(np.float32), _K3)
    with np.errstate(invalid="ignore"):
        return ~valid | (hi - lo > rel * np.where(valid, depth, 0.0))


def cell_samples(image: np.ndarray, camera: CameraModel, n: int) -> np.ndarray:
    """(n, n): ``image`` (H, W) at the pixel nearest each map cell's centre, the pixel
    :func:`catviz.planner.pursuit.ground_points` reads the depth at."""
    u, v = camera_pixels(camera, n)
    rows = np.clip(np.round(v).astype(int), 0, image.shape[0] - 1)
    cols = np.clip(np.round(u).astype(int), 0, image.shape[1] - 1)
    return image[rows, cols]


# The geometry layer's reach (m from the camera). Out to 8 m (the elevation grid's
# default) the sensor's depth noise made false steps that stopped the wheeled robot on
# the ground truth's own map (42/50 against 49/50 without the layer); within 4 m it
# still sees a kerb's side metres before it reaches it (docs/planner.md).
GEOMETRY_RANGE_M = 4.0


@dataclass(frozen=True)
class StepLimits:
    """What the base can climb, for the geometry layer (:func:`rough_cells`): the
    highest step (m) and the steepest slope (degrees) averaged over a square ``window_m``
    wide (the robot's width), catworld's ground-truth rules, judged out to ``range_m``."""

    max_step_m: float
    max_slope_deg: float
    window_m: float
    range_m: float = GEOMETRY_RANGE_M

    @classmethod
    def of(cls, profile: RobotProfile) -> StepLimits:
        return cls(profile.max_step_m, profile.max_slope_deg, profile.footprint_width_m)


def rough_cells(
    depth: np.ndarray,
    camera: CameraModel,
    T_odom_cam: np.ndarray,
    limits: StepLimits,
    n: int,
) -> np.ndarray:
    """(n, n) bool: the map cells whose share of the image holds a pixel whose step or
    slope, from this frame's depth (:func:`catviz.geometry.elevation.pixel_geometry`),
    exceeds ``limits``; pixels without a verdict (no depth, beyond its reach) count as
    no step. T_odom_cam: the optical frame's pose with z up (heights are only compared
    with each other, so the base's height may be left at 0). A step's riser is a band a
    few pixels wide: each cell takes the maximum over its block of the image, not the
    one pixel at its centre that :func:`cell_samples` reads."""
    reach = ElevationGrid(range_m=limits.range_m)
    geo = pixel_geometry(camera, depth, T_odom_cam, [limits.window_m], reach)
    rough = geo.exceeds(limits.max_step_m, limits.max_slope_deg, limits.window_m)
    h, w = rough.shape
    block = np.ones((math.ceil(h / n), math.ceil(w / n)), np.uint8)
    return cell_samples(cv2.dilate(rough.astype(np.uint8), block), camera, n) > 0


def _disk(radius_cells: float) -> np.ndarray:
    r = max(0, math.ceil(radius_cells - 1e-9))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return (np.hypot(yy, xx) <= radius_cells + 1e-9).astype(np.uint8)


def cost_grid(
    grid: LocalGrid,
    threshold: float,
    footprint: Footprint,
    body_length_m: float,
    settings: GridSettings,
    robot_cell: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """(cost per metre of each cell (n, n) float64, inf = blocked; blocked (n, n) bool
    before the escape rule), step 4 of the module docstring."""
    known = np.isfinite(grid.value)
    masked = (known & (grid.value < threshold)).astype(np.uint8)
    radius = math.hypot(footprint.width_m, body_length_m) / 2 / grid.cell_m
    buffered = radius + footprint.safety_buffer_m / grid.cell_m
    blocked = cv2.dilate(masked, _disk(radius)) > 0
    near = cv2.dilate(masked, _disk(buffered)) > 0
    cost = np.where(known, 1.0, settings.unknown_cost)
    cost[near] = settings.buffer_cost
    cost[blocked] = np.inf
    r0, c0 = robot_cell
    k = math.ceil(settings.escape_m / grid.cell_m)
    rs = slice(max(r0 - k, 0), min(r0 + k + 1, grid.n))
    cs = slice(max(c0 - k, 0), min(c0 + k + 1, grid.n))
    rr, cc = np.mgrid[rs, cs]
    close = np.hypot(rr - r0, cc - c0) * grid.cell_m <= settings.escape_m
    window = cost[rs, cs]
    window[close & blocked[rs, cs]] = settings.escape_cost
    window[close & (masked[rs, cs] > 0)] = MASKED_ESCAPE * settings.escape_cost
    return cost, blocked


def committed(
    cost: np.ndarray, grid: LocalGrid, path_odom: np.ndarray, commit: float
) -> np.ndarray:
    """``cost`` with the cells on and next to ``path_odom`` (M, 2, the last plan's path in
    odom) ``commit`` cheaper (a share: 0.25 costs them three quarters). Blocked cells
    stay blocked: a path now through an obstacle gets no pull."""
    rows, cols = grid.cell_of(path_odom)
    ok = (rows >= 0) & (rows < grid.n) & (cols >= 0) & (cols < grid.n)
    on = np.zeros(cost.shape, np.uint8)
    on[rows[ok], cols[ok]] = 1
    near = cv2.dilate(on, _K3) > 0
    out = cost.copy()
    out[near] *= 1.0 - commit
    return out


_DR = np.array([0, 0, 1, -1, 1, 1, -1, -1], np.int64)
_DC = np.array([1, -1, 0, 0, 1, -1, 1, -1], np.int64)
_STEP = np.array([1.0, 1.0, 1.0, 1.0, math.sqrt(2), math.sqrt(2), math.sqrt(2), math.sqrt(2)])


@njit(cache=True)
def _search(cost, cell_m, start, togo, unknown_cost):  # pragma: no cover - compiled
    """Dijkstra from ``start`` (a flat index) over cost per metre ``cost`` (n, m); each
    step costs its length times the mean of its two cells' costs. The targets are the
    cells in the goal (``togo`` 0) and on the window's edge (``togo`` > 0: metres still
    to go, at the unknown cost); the search stops once no cell left can beat the best
    target's ``dist + unknown_cost * togo``. Returns (the best target's flat index, -1
    when none is reachable, and the parent flat indices)."""
    n, m = cost.shape
    dist = np.full(n * m, np.inf)
    parent = np.full(n * m, -1, np.int64)
    done = np.zeros(n * m, np.bool_)
    flat_cost = cost.ravel()
    flat_togo = togo.ravel()
    dist[start] = 0.0
    heap = [(0.0, start)]
    best, best_score = -1, np.inf
    while len(heap) > 0:
        d, i = heapq.heappop(heap)
        if done[i]:
            continue
        if d >= best_score:
            break
        done[i] = True
        r, c = i // m, i % m
        edge = r == 0 or r == n - 1 or c == 0 or c == m - 1
        if flat_togo[i] <= 0.0 or edge:  # a target: in the goal, or where the window ends
            score = d + unknown_cost * flat_togo[i]
            if score < best_score:
                best, best_score = i, score
        for k in range(8):
            rr, cc = r + _DR[k], c + _DC[k]
            if rr < 0 or rr >= n or cc < 0 or cc >= m:
                continue
            j = rr * m + cc
            w = flat_cost[j]
            if done[j] or not np.isfinite(w):
                continue
            if k >= 4 and not (
                np.isfinite(flat_cost[r * m + cc]) and np.isfinite(flat_cost[rr * m + c])
            ):
                continue  # a diagonal step needs both side cells open
            nd = d + _STEP[k] * cell_m * 0.5 * (flat_cost[i] + w)
            if nd < dist[j]:
                dist[j] = nd
                parent[j] = i
                heapq.heappush(heap, (nd, j))
    return best, parent


def search_path(
    cost: np.ndarray,
    cell_m: float,
    start: tuple[int, int],
    togo_m: np.ndarray,
    unknown_cost: float,
) -> list[tuple[int, int]]:
    """The cells (row, col) from ``start`` to the best target (step 5), empty when the
    start is blocked; ``togo_m`` (n, n): metres each cell still has to the goal."""
    n, m = cost.shape
    r, c = start
    if not (0 <= r < n and 0 <= c < m) or not np.isfinite(cost[r, c]):
        return []
    best, parent = _search(
        np.ascontiguousarray(cost, np.float64),
        float(cell_m),
        np.int64(r * m + c),
        np.ascontiguousarray(togo_m, np.float64),
        float(unknown_cost),
    )
    cells = []
    i = int(best)
    while i >= 0:
        cells.append((i // m, i % m))
        i = int(parent[i])
    return cells[::-1]


def compile_search() -> None:
    """Compile the search now (a 3 x 3 grid): ~2 s the first time after an install, then
    loaded from numba's cache."""
    search_path(np.ones((3, 3)), 0.1, (1, 1), np.zeros((3, 3)), 1.5)


@dataclass
class Goal:
    """The goal region ``normal . (x, y) >= offset_m`` in ``odom`` (``catviz drive``:
    normal (1, 0), offset the goal line's x)."""

    normal: tuple[float, float]
    offset_m: float

    def togo_m(self, xy: np.ndarray) -> np.ndarray:
        """Straight distance (m) from odom points (..., 2) to the region, 0 inside."""
        nx, ny = self.normal
        return np.maximum(0.0, self.offset_m - (xy[..., 0] * nx + xy[..., 1] * ny))


class GridPlanner:
    """One profile's local grid and planner (see the module docstring). ``T_base_cam``:
    the optical frame's pose in the base frame; ``max_range_m``: the furthest ground
    point fused (the profile's horizon); ``body_length_m``: the base's length (default:
    as long as the footprint is wide); ``steps``: the base's step and slope limits for
    the geometry layer (None: the map alone decides)."""

    def __init__(
        self,
        camera: CameraModel,
        T_base_cam: np.ndarray,
        limits: PlannerLimits,
        footprint: Footprint,
        max_range_m: float,
        goal: Goal,
        settings: GridSettings | None = None,
        body_length_m: float | None = None,
        steps: StepLimits | None = None,
    ) -> None:
        self.camera = camera
        self.steps = steps
        self.body_length_m = footprint.width_m if body_length_m is None else body_length_m
        self.T_base_cam = T_base_cam
        self.limits = limits
        self.footprint = footprint
        self.max_range_m = max_range_m
        self.goal = goal
        self.settings = settings or GridSettings()
        n = round(self.settings.window_m / self.settings.cell_m) | 1  # odd: a centre cell
        self.grid = LocalGrid(self.settings.cell_m, n)
        self._centred = False
        self._last_path = np.zeros((0, 2))  # the last plan's path in odom (M, 2)

    def _follow(self, x: float, y: float) -> None:
        g, s = self.grid, self.settings
        half = (g.n // 2) * g.cell_m
        off = max(abs(x - (g.x0 + half)), abs(y - (g.y0 + half)))
        if not self._centred or off > s.recentre_m:
            g.centre_on(x, y)
            self._centred = True

    def observe(
        self,
        traversability: np.ndarray,
        depth: np.ndarray | None,
        pose: tuple[float, float, float],
        now_s: float,
    ) -> None:
        """Fuse one map (N, N) on the (T + 1) / 2 scale with its depth (H, W metres, NaN
        invalid, or None: the ground plane) seen from ``pose`` (x, y, yaw in odom) at
        ``now_s`` (steps 1-3; with ``steps``, the geometry layer first: a cell the depth
        shows too stepped or steep for the base gets map value 0)."""
        x, y, yaw = pose
        self._follow(x, y)
        n = traversability.shape[0]
        xy = ground_points(
            self.camera, self.T_base_cam, depth, n, -self.footprint.ground_offset_m
        ).reshape(-1, 2)
        values = np.asarray(traversability, np.float64).reshape(-1)
        if self.steps is not None and depth is not None:
            T_odom_base = make_T(rpy_to_matrix(0.0, 0.0, yaw), np.array([x, y, 0.0]))
            rough = rough_cells(depth, self.camera, T_odom_base @ self.T_base_cam, self.steps, n)
            values = np.where(rough.reshape(-1), 0.0, values)
        ok = np.isfinite(xy[:, 0]) & (np.hypot(xy[:, 0], xy[:, 1]) <= self.max_range_m)
        if depth is not None:
            ok &= ~cell_samples(depth_edges(depth), self.camera, n).reshape(-1)
        c, s = math.cos(yaw), math.sin(yaw)
        odom = np.stack(
            [x + c * xy[ok, 0] - s * xy[ok, 1], y + s * xy[ok, 0] + c * xy[ok, 1]], axis=1
        )
        self.grid.forget(now_s, self.settings.memory_s)
        self.grid.fuse(odom, values[ok], now_s, self.settings.memory_s, self.settings.blend)

    def command(self, pose: tuple[float, float, float], now_s: float) -> GridPlan:
        """Plan on the grid from ``pose`` and the velocity command toward the path
        (steps 4-6)."""
        x, y, yaw = pose
        g, s = self.grid, self.settings
        self._follow(x, y)
        g.forget(now_s, s.memory_s)
        rows, cols = g.cell_of(np.array([[x, y]]))
        start = (int(rows[0]), int(cols[0]))
        cost, blocked = cost_grid(
            g, self.limits.threshold, self.footprint, self.body_length_m, s, start
        )
        rr, cc = np.mgrid[0 : g.n, 0 : g.n]
        # A cell is in the goal only when all of it is (its centre a cell past the goal's
        # edge): with the centre alone, a robot a few cm short of the goal whose cell's
        # centre is past it had a one-cell path and stood still there (mud-field 3000).
        inner = Goal(self.goal.normal, self.goal.offset_m + g.cell_m)
        togo = inner.togo_m(g.centres(rr, cc))
        if s.commit > 0 and len(self._last_path):
            cost = committed(cost, g, self._last_path, s.commit)
        cells = search_path(cost, g.cell_m, start, togo, s.unknown_cost)
        if len(cells) < 2:  # no path, or the best cell is the robot's own
            self._last_path = np.zeros((0, 2))
            note = (
                "no path to the goal on the robot's map"
                if not cells
                else "the robot is at the goal"
            )
            return GridPlan(Command(0.0, 0.0), np.zeros((0, 2)), None, False, note=note)
        path_rc = np.array(cells)
        path = g.centres(path_rc[:, 0], path_rc[:, 1])
        path[0] = (x, y)
        self._last_path = path
        crossing = bool(blocked[path_rc[:, 0], path_rc[:, 1]].any())
        far = np.hypot(path[:, 0] - x, path[:, 1] - y) >= s.lookahead_m
        ahead = path[int(np.argmax(far))] if far.any() else path[-1]
        c, sn = math.cos(yaw), math.sin(yaw)
        dx, dy = ahead[0] - x, ahead[1] - y
        local = np.array([c * dx + sn * dy, -sn * dx + c * dy])  # base frame
        bearing = math.atan2(local[1], local[0])
        if abs(bearing) > math.radians(s.turn_in_place_deg):
            omega = math.copysign(math.radians(s.turn_rate_dps), bearing)
            return GridPlan(Command(0.0, omega), path, ahead, crossing, turning_in_place=True)
        speed = self.limits.speed_mps
        kappa = curvature_to(local, self.limits)
        return GridPlan(Command(speed, speed * kappa), path, ahead, crossing)
