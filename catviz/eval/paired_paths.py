"""Paired planned paths: an Embodiment AUROC that the camera's own route cannot fool.

On catworld a frame's own future route is always the camera's: it starts at the bottom
centre of the image and runs up its middle, so a constant map (the mean training
trajectory mask) ranks it above the other robot's route with AUROC up to 0.998. Here
neither path is the camera's. Per frame, each profile gets its optimal route to ONE
common goal, planned on that profile's ground-truth traversable mask:

1. Frame: the model's square frame (``N x N``, 224; masks squashed nearest, like the
   images the model saw). Pixel coordinates are (u, v) = (column, row); grid cells are
   (row, column).
2. Grid: the frame is cut into ``cell_px`` x ``cell_px`` cells (4 px: 56 x 56 cells); a
   cell is traversable for a profile when at least ``cell_min_frac`` of its pixels are
   in that profile's mask.
3. Start: the traversable cells in the bottom ``start_rows_frac`` of the grid rows
   (at least the bottom row) inside the central ``start_band_frac`` of the width, where
   the robot stands, all sources of one search (a profile may start anywhere there).
4. Search: Dijkstra, 8-connected, step cost 1 (side) or √2 (diagonal) in cells, no
   corner cutting (a diagonal step needs both side neighbours traversable).
5. Goal: among the cells reachable from the start under BOTH profiles, the highest one
   in the image (smallest row, i.e. farthest ahead), ties broken by the one nearest the
   image's centre column, then by the leftmost. It must lie ``min_goal_rise_frac`` of
   the grid height above the start row, else the frame has no common goal.
6. Footprint: each profile's cell path, as a polyline through the cell centres, is drawn
   with a width per point (pixels; :func:`footprint_widths_px` makes it the footprint
   seen at that point's depth) and clipped to that profile's mask (a footprint covers
   only ground the profile can traverse). Both profiles get the SAME metric width, so
   exclusive pixels come from where the routes differ, not from one robot being wider.

Embodiment AUROC (:func:`catviz.scoring.metrics.embodiment_auroc`) on these two masks is
:func:`embodiment_metrics`. Frames with no common goal are skipped and counted by the
caller; frames where the two routes coincide have no exclusive pixels and are counted as
undefined by :class:`catviz.scoring.metrics.FrameAverages`.

Limits, read before quoting a number:

- Lengths are in image pixels of the squashed frame, not metres: a pixel near the top
  of the image covers far more ground than one near the bottom, so "shortest" favours
  routes through the far field. The goal is where the image says, not a metric waypoint.
- The planner treats the robot as a point: it can pass gaps narrower than the footprint
  (the drawn footprint is clipped there instead).
- Only what the camera sees is planned on; ground behind an occluder is not in the mask,
  so a route that would go round it in the world cannot.
- Where the wheeled route to the common goal is also the legged one (open ground), both
  paths coincide and the frame adds nothing; only frames where a capability changes the
  route (stairs, rocks, mud, roots) carry the measurement. Read the frame counts.
- A map that knows nothing of the profiles can still score far from 0.5 on Emb-W or
  Emb-L alone: where the legged route goes straight up the middle and the wheeled one
  detours to the side, a centred prior (the constant map) "prefers" the legged pixels.
  Report it next to the model (the ``constant_map`` row), and read ``emb_mean``
  = (Emb-W + Emb-L) / 2 and ``contrast`` (:func:`embodiment_metrics`), which are
  exactly 0.5 for every profile-independent map.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from catviz.scoring.metrics import embodiment_auroc

CELL_PX = 4  # grid cell side, pixels of the square model frame (224 -> 56 cells)
CELL_MIN_FRAC = 0.5  # a cell is traversable when this share of its pixels is
START_BAND_FRAC = 0.3  # start cells: this central share of the width ...
START_ROWS_FRAC = 0.1  # ... in this bottom share of the grid rows (at least one row)
MIN_GOAL_RISE_FRAC = 0.25  # the goal lies at least this share of the grid height above
MIN_WIDTH_PX = 3.0  # narrowest drawn footprint, pixels (far away or no depth)
DIAGONAL_STEP = math.sqrt(2.0)
# 8-connected neighbourhood: (d_row, d_col, cost in cells)
_STEPS: tuple[tuple[int, int, float], ...] = (
    (-1, 0, 1.0),
    (1, 0, 1.0),
    (0, -1, 1.0),
    (0, 1, 1.0),
    (-1, -1, DIAGONAL_STEP),
    (-1, 1, DIAGONAL_STEP),
    (1, -1, DIAGONAL_STEP),
    (1, 1, DIAGONAL_STEP),
)

#: centreline points (K, 2) (u, v) pixels -> widths (K,) pixels
WidthFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class PlannerConfig:
    """The planner's knobs (see the module docstring); cells and shares, no metres."""

    cell_px: int = CELL_PX
    cell_min_frac: float = CELL_MIN_FRAC
    start_band_frac: float = START_BAND_FRAC
    start_rows_frac: float = START_ROWS_FRAC
    min_goal_rise_frac: float = MIN_GOAL_RISE_FRAC

    def __post_init__(self) -> None:
        if self.cell_px < 1:
            raise ValueError(f"cell_px {self.cell_px} must be >= 1")
        for name in ("cell_min_frac", "start_band_frac", "start_rows_frac", "min_goal_rise_frac"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} {getattr(self, name)} must lie in [0, 1]")


@dataclass
class PlannedPaths:
    """One frame's paired routes, all in the square model frame.

    goal: (row, col) grid cell both routes end in.
    cells: profile -> (K, 2) int (row, col) grid cells, start to goal.
    centrelines: profile -> (K, 2) float (u, v) pixel coordinates of the cell centres.
    lengths: profile -> route length in cells (1 per side step, √2 per diagonal).
    masks: profile -> (N, N) bool footprint mask, clipped to the profile's mask.
    """

    goal: tuple[int, int]
    cells: dict[str, np.ndarray] = field(default_factory=dict)
    centrelines: dict[str, np.ndarray] = field(default_factory=dict)
    lengths: dict[str, float] = field(default_factory=dict)
    masks: dict[str, np.ndarray] = field(default_factory=dict)


# ----------------------------------------------------------------------------- grid


def cell_grid(
    mask: np.ndarray, cell_px: int = CELL_PX, min_frac: float = CELL_MIN_FRAC
) -> np.ndarray:
    """(H, W) bool pixel mask -> (ceil(H / cell_px), ceil(W / cell_px)) bool cells,
    traversable where at least ``min_frac`` of the cell's pixels are (edge cells count
    only their pixels inside the image)."""
    m = np.asarray(mask, dtype=np.float64)
    h, w = m.shape
    rows, cols = -(-h // cell_px), -(-w // cell_px)
    padded = np.full((rows * cell_px, cols * cell_px), np.nan)
    padded[:h, :w] = m
    blocks = padded.reshape(rows, cell_px, cols, cell_px)
    share = np.nanmean(blocks, axis=(1, 3))
    return share >= min_frac - 1e-12


def start_cells(
    grid: np.ndarray, band_frac: float = START_BAND_FRAC, rows_frac: float = START_ROWS_FRAC
) -> np.ndarray:
    """(K, 2) (row, col) traversable cells of the bottom ``rows_frac`` of the rows (at
    least one) whose centres lie within the central ``band_frac`` of the width (at least
    the centre cell)."""
    rows, cols = grid.shape
    centres = np.arange(cols) + 0.5
    in_band = np.abs(centres - cols / 2.0) <= max(band_frac * cols / 2.0, 0.5)
    region = np.zeros_like(grid, dtype=bool)
    region[rows - max(1, math.ceil(rows_frac * rows)) :, in_band] = True
    return np.argwhere(region & grid).astype(np.int64)


def shortest_paths(grid: np.ndarray, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from all ``sources`` (K, 2) (row, col) at once over traversable cells.

    Returns dist (rows, cols) float in cells (inf = unreachable) and parent (rows, cols)
    int64 flat index of the previous cell (-1 at sources and unreached cells). Ties pop
    in (distance, row, col) order, so the result is deterministic.
    """
    rows, cols = grid.shape
    dist = np.full((rows, cols), np.inf)
    parent = np.full((rows, cols), -1, dtype=np.int64)
    heap: list[tuple[float, int, int]] = []
    for r, c in np.asarray(sources, dtype=np.int64).reshape(-1, 2):
        if grid[r, c] and dist[r, c] > 0.0:
            dist[r, c] = 0.0
            heap.append((0.0, int(r), int(c)))
    heapq.heapify(heap)
    done = np.zeros((rows, cols), bool)
    while heap:
        d, r, c = heapq.heappop(heap)
        if done[r, c]:
            continue
        done[r, c] = True
        for dr, dc, cost in _STEPS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < rows and 0 <= cc < cols) or not grid[rr, cc] or done[rr, cc]:
                continue
            if dr and dc and not (grid[r + dr, c] and grid[r, c + dc]):
                continue  # no corner cutting
            nd = d + cost
            if nd < dist[rr, cc] - 1e-12:
                dist[rr, cc] = nd
                parent[rr, cc] = r * cols + c
                heapq.heappush(heap, (nd, rr, cc))
    return dist, parent


def common_goal(dists: Sequence[np.ndarray], min_rise_rows: int) -> tuple[int, int] | None:
    """The highest cell reachable under every distance map (ties: nearest the centre
    column, then leftmost), at least ``min_rise_rows`` above the bottom row; else None."""
    reach = np.logical_and.reduce([np.isfinite(d) for d in dists])
    rows, cols = reach.shape
    for r in range(max(rows - min_rise_rows, 0)):
        c = np.flatnonzero(reach[r])
        if len(c):
            off = np.abs(c + 0.5 - cols / 2.0)
            return r, int(c[np.lexsort((c, off))[0]])
    return None


def trace_back(parent: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """(K, 2) (row, col) cells from the route's source to ``goal`` along ``parent``."""
    cols = parent.shape[1]
    out = [goal[0] * cols + goal[1]]
    while parent.flat[out[-1]] >= 0:
        out.append(int(parent.flat[out[-1]]))
    flat = np.array(out[::-1], dtype=np.int64)
    return np.stack([flat // cols, flat % cols], axis=1)


def route_length(cells: np.ndarray) -> float:
    """Length of a cell route in cells (1 per side step, √2 per diagonal)."""
    steps = np.abs(np.diff(np.asarray(cells), axis=0))
    return (
        float(np.sum(np.where(steps.sum(axis=1) == 2, DIAGONAL_STEP, 1.0))) if len(steps) else 0.0
    )


def cell_centres(cells: np.ndarray, cell_px: int) -> np.ndarray:
    """(K, 2) (row, col) cells -> (K, 2) float (u, v) pixel centres."""
    rc = (np.asarray(cells, dtype=np.float64) + 0.5) * cell_px - 0.5
    return rc[:, ::-1].copy()


# ----------------------------------------------------------------------------- footprint


def footprint_widths_px(
    points_uv: np.ndarray,
    depth: np.ndarray | None,
    fx_px: float,
    width_m: float,
    fallback_px: float,
) -> np.ndarray:
    """The footprint's width (pixels) at each centreline point: fx * width / z.

    depth: (N, N) float32 metres in the square frame (NaN invalid), fx_px: focal length
    in pixels of the square frame along u, width_m: the footprint width (metres).
    Points on invalid depth take the width interpolated along the path from their
    neighbours; with no valid depth at all every point gets ``fallback_px``. Clamped to
    [MIN_WIDTH_PX, N / 2].
    """
    pts = np.asarray(points_uv, dtype=np.float64).reshape(-1, 2)
    if depth is None or not len(pts):
        return np.full(len(pts), max(fallback_px, MIN_WIDTH_PX))
    n = depth.shape[0]
    u = np.clip(np.round(pts[:, 0]).astype(int), 0, depth.shape[1] - 1)
    v = np.clip(np.round(pts[:, 1]).astype(int), 0, n - 1)
    z = depth[v, u].astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    if not ok.any():
        return np.full(len(pts), max(fallback_px, MIN_WIDTH_PX))
    w = np.full(len(pts), np.nan)
    w[ok] = fx_px * width_m / z[ok]
    idx = np.arange(len(pts))
    w = np.interp(idx, idx[ok], w[ok])
    return np.clip(w, MIN_WIDTH_PX, n / 2.0)


def depth_width_fn(
    depth: np.ndarray | None, fx_px: float, width_m: float, fallback_px: float
) -> WidthFn:
    """:func:`footprint_widths_px` for one frame's square-frame depth (N, N) metres."""

    def widths(points_uv: np.ndarray) -> np.ndarray:
        return footprint_widths_px(points_uv, depth, fx_px, width_m, fallback_px)

    return widths


def footprint_mask(
    points_uv: np.ndarray,
    widths_px: np.ndarray | float,
    shape: tuple[int, int],
    clip: np.ndarray | None = None,
) -> np.ndarray:
    """A polyline (K, 2) (u, v) drawn with a width per point (pixels) -> (H, W) bool,
    ANDed with ``clip`` when given. Each segment takes the mean of its ends' widths."""
    pts = np.asarray(points_uv, dtype=np.float64).reshape(-1, 2)
    widths = np.broadcast_to(np.asarray(widths_px, dtype=np.float64), (len(pts),))
    canvas = np.zeros(shape, np.uint8)
    ij = np.round(pts).astype(np.int32)
    for k in range(len(ij)):
        radius = max(int(widths[k] / 2.0 + 0.5), 0)
        cv2.circle(canvas, (int(ij[k, 0]), int(ij[k, 1])), radius, 1, -1)
        if k:
            thick = max(int((widths[k] + widths[k - 1]) / 2.0 + 0.5), 1)
            cv2.line(
                canvas,
                (int(ij[k - 1, 0]), int(ij[k - 1, 1])),
                (int(ij[k, 0]), int(ij[k, 1])),
                1,
                thick,
            )
    mask = canvas.astype(bool)
    return mask & np.asarray(clip, bool) if clip is not None else mask


# ----------------------------------------------------------------------------- planning


def plan_paired_paths(
    traversable: Mapping[str, np.ndarray],
    widths: WidthFn | float = MIN_WIDTH_PX,
    config: PlannerConfig | None = None,
) -> PlannedPaths | str:
    """Each profile's shortest route to one common goal ahead (module docstring, 1-6).

    traversable: profile -> (N, M) bool ground-truth mask in the square frame.
    widths: the footprint width in pixels, or a function of the centreline points
    (:data:`WidthFn`); the same for every profile. Returns :class:`PlannedPaths`, or a
    str saying why this frame has no pair of routes.
    """
    cfg = config or PlannerConfig()
    if not traversable:
        return "no profiles"
    grids = {p: cell_grid(m, cfg.cell_px, cfg.cell_min_frac) for p, m in traversable.items()}
    searches = {}
    for p, grid in grids.items():
        sources = start_cells(grid, cfg.start_band_frac, cfg.start_rows_frac)
        if not len(sources):
            return f"no traversable start at the bottom centre for {p}"
        searches[p] = shortest_paths(grid, sources)
    rows = next(iter(grids.values())).shape[0]
    rise = max(1, math.ceil(cfg.min_goal_rise_frac * (rows - 1)))
    goal = common_goal([d for d, _ in searches.values()], rise)
    if goal is None:
        return "no common goal ahead reachable by every profile"
    out = PlannedPaths(goal=goal)
    for p, (_, parent) in searches.items():
        cells = trace_back(parent, goal)
        centre = cell_centres(cells, cfg.cell_px)
        w = widths(centre) if callable(widths) else float(widths)
        out.cells[p] = cells
        out.centrelines[p] = centre
        out.lengths[p] = route_length(cells)
        out.masks[p] = footprint_mask(centre, w, traversable[p].shape, clip=traversable[p])
    return out


def embodiment_metrics(
    maps: Mapping[str, Mapping[str, np.ndarray]],
    paths: Mapping[str, np.ndarray],
    prefix: str,
    pair: tuple[str, str] = ("wheeled", "legged"),
) -> dict[str, float]:
    """Emb-W, Emb-L, their mean and the contrast AUROC of every method in ``maps``
    (method -> profile -> (N, N) score) on two path masks (profile -> (N, N) bool):
    ``<prefix>/<method>/emb_w|emb_l|emb_mean|contrast``.

    Both summaries are exactly 0.5 for ANY map that is the same for both profiles,
    however its values sit in the image, so what they exceed 0.5 by is what the
    profiles' difference buys, free of where the paths lie:

    - ``emb_mean`` = (Emb-W + Emb-L) / 2 (for one map the two AUROCs rank the same
      pixels in opposite directions, ties counting 1/2, so they sum to 1);
    - ``contrast``: T_legged − T_wheeled ranks the legged path's exclusive pixels above
      the wheeled path's (a profile-blind map ties everywhere).
    """
    w_name, l_name = pair
    w, g = paths[w_name], paths[l_name]
    out: dict[str, float] = {}
    for method, per_profile in maps.items():
        t_w = np.asarray(per_profile[w_name], np.float64)
        t_l = np.asarray(per_profile[l_name], np.float64)
        ew = embodiment_auroc(t_w, w, g)
        el = embodiment_auroc(t_l, g, w)
        out[f"{prefix}/{method}/emb_w"] = ew
        out[f"{prefix}/{method}/emb_l"] = el
        out[f"{prefix}/{method}/emb_mean"] = (ew + el) / 2.0
        out[f"{prefix}/{method}/contrast"] = embodiment_auroc(t_l - t_w, g, w)
    return out
