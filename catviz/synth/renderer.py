"""Per-pixel ray casting of a catworld scene: colour, exact depth and semantic class.

Everything is vectorised numpy over all pixels of a small pinhole camera (320x240 by
default). A ray leaves the camera optical centre through each pixel; its parameter ``t``
is the *z-depth* in the optical frame (x right, y down, z forward), because the ray
direction is ``K^-1 [u, v, 1]`` with unit z. The ray marches over the scene heightfield
with steps that grow with range (so far pixels cost no more than near ones), and each hit
is refined by bisection and a final secant step, which is exact for planar ground.

:func:`render` returns the *clean* image and depth; :mod:`catviz.synth.sensor` adds the
camera and depth-sensor noise. The renderer knows nothing about robots or ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from catviz.errors import CatvizError
from catviz.synth.noise import fbm, value_noise
from catviz.synth.scenes import SUN_DIR, Scene
from catviz.terrain import GT_CLASSES, PERSON, SKY, TERRAIN_CLASSES

# Ray marching: step (in z-depth metres) = STEP_MIN + STEP_GROWTH * t, out to FAR_M.
STEP_MIN_M = 0.02
STEP_GROWTH = 0.012
NEAR_M = 0.05
FAR_M = 35.0
BISECTIONS = 7
FOG_M = 45.0  # distance at which the scene fades to 1/e into the haze


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera without distortion. Pixels, metres."""

    width: int = 320
    height: int = 240
    fx: float = 230.0  # ~70° horizontal field of view, like a RealSense D435 colour camera
    fy: float = 230.0
    cx: float = 159.5
    cy: float = 119.5

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def rays(self) -> np.ndarray:
        """(H*W, 3) ray directions in the optical frame with z = 1, row-major pixels."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
        return np.stack(
            [
                ((u - self.cx) / self.fx).ravel(),
                ((v - self.cy) / self.fy).ravel(),
                np.ones(u.size, np.float32),
            ],
            1,
        )


@dataclass(frozen=True)
class Person:
    """A standing or walking person: a vertical cylinder at (x, y) on the ground (metres)."""

    x: float
    y: float
    z_ground: float
    radius: float = 0.22
    height: float = 1.75


@dataclass
class RenderResult:
    """Clean render of one view. All arrays are (H, W[, 3]).

    ``rgb``: float32 colour in [0, 1] (display space, before sensor effects).
    ``depth``: float32 z-depth in metres in the optical frame, NaN where no surface was
    hit within ``FAR_M`` (sky). ``semantic``: uint8 class ids of :mod:`catviz.terrain`
    (terrain classes, ``SKY``, ``PERSON``). ``cell``: int32 flat index of the scene cell
    that was hit, -1 for sky and the person (for looking up per-cell ground truth).
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    cell: np.ndarray


# Per-class material: two albedo colours mixed by noise at three scales (coarse, medium,
# fine), plus class-specific structure in :func:`_albedo` and :func:`render`. Appearance
# follows the class as it does in the world, so an image can tell the classes apart:
# stairs are a warmer cut stone than the grey paving, with shaded risers and dark tread
# edges; mud is darker than dirt, wet and glossy, with puddles that mirror the sky;
# gravel is finely speckled; rocks are grey stones with dark cracks.
@dataclass(frozen=True)
class Material:
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    coarse: float
    medium: float
    fine: float
    fine_freq: float = 9.0


MATERIALS: dict[str, Material] = {
    "paved": Material((0.50, 0.50, 0.49), (0.60, 0.60, 0.58), 0.3, 0.3, 0.4),
    "dirt": Material((0.47, 0.35, 0.22), (0.60, 0.46, 0.30), 0.5, 0.5, 0.4),
    "grass": Material((0.22, 0.40, 0.12), (0.40, 0.55, 0.20), 0.5, 0.4, 0.6, 14.0),
    "gravel": Material((0.56, 0.53, 0.47), (0.74, 0.71, 0.63), 0.2, 0.2, 0.6, 16.0),
    "mud": Material((0.17, 0.12, 0.08), (0.27, 0.20, 0.13), 0.7, 0.3, 0.1),
    "stairs": Material((0.66, 0.57, 0.44), (0.76, 0.67, 0.52), 0.2, 0.3, 0.5, 12.0),
    "rocks": Material((0.36, 0.36, 0.38), (0.56, 0.55, 0.54), 0.3, 0.6, 0.5, 6.0),
    "bushes": Material((0.12, 0.28, 0.08), (0.30, 0.46, 0.15), 0.3, 0.8, 0.5, 6.0),
    "tree": Material((0.28, 0.20, 0.13), (0.42, 0.32, 0.22), 0.2, 0.6, 0.4, 5.0),
    "wall": Material((0.60, 0.36, 0.30), (0.72, 0.50, 0.42), 0.3, 0.3, 0.3),
}
_MAT_A = np.array([MATERIALS[c.name].a for c in TERRAIN_CLASSES], np.float32)
_MAT_B = np.array([MATERIALS[c.name].b for c in TERRAIN_CLASSES], np.float32)
_MAT_W = np.array(
    [
        [MATERIALS[c.name].coarse, MATERIALS[c.name].medium, MATERIALS[c.name].fine]
        for c in TERRAIN_CLASSES
    ],
    np.float32,
)
_MAT_FF = np.array([MATERIALS[c.name].fine_freq for c in TERRAIN_CLASSES], np.float32)
_CLS = {c.name: c.id for c in GT_CLASSES}

SKY_ZENITH = np.array([0.33, 0.52, 0.85], np.float32)
SKY_HORIZON = np.array([0.76, 0.83, 0.90], np.float32)
SUN_LIGHT = 0.85
AMBIENT = 0.42


class _Heightfield:
    """Flat views of a scene's heightfield plus max-height tiles for empty-space skipping.

    ``tiles`` holds, per level, the tile size in metres and the maximum surface height of
    each square tile of cells. A ray segment that stays above a tile's maximum cannot hit
    anything inside it, so the march jumps to the tile's exit instead of stepping finely.
    """

    LEVELS = (8, 64)  # tile sizes in cells (0.2 m and 1.6 m at 2.5 cm cells)

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.ny, self.nx = scene.shape
        self.flat = scene.height.ravel()
        self.tiles: list[tuple[float, int, np.ndarray]] = []
        for b in self.LEVELS:
            ty, tx = -(-self.ny // b), -(-self.nx // b)
            pad = np.full((ty * b, tx * b), -np.inf, np.float32)
            pad[: self.ny, : self.nx] = scene.height
            # A bilinear sample near a tile edge also reads the next cell: pad by one cell.
            tile_max = pad.reshape(ty, b, tx, b).max(axis=(1, 3))
            grown = tile_max.copy()
            grown[:, :-1] = np.maximum(grown[:, :-1], tile_max[:, 1:])
            grown[:-1, :] = np.maximum(grown[:-1, :], grown[1:, :])
            self.tiles.append((b * scene.res, tx, grown.ravel()))

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear height (m) at world points, like :meth:`Scene.height_at` but faster."""
        sc = self.scene
        gx = np.clip((x - sc.x0) * (1.0 / sc.res), 0, self.nx - 1.001)
        gy = np.clip((y - sc.y0) * (1.0 / sc.res), 0, self.ny - 1.001)
        ix = gx.astype(np.int32)
        iy = gy.astype(np.int32)
        fx = gx - ix
        fy = gy - iy
        i = iy * self.nx + ix
        f = self.flat
        h00 = f.take(i)
        h10 = f.take(i + 1)
        h01 = f.take(i + self.nx)
        h11 = f.take(i + self.nx + 1)
        a = h00 + fx * (h10 - h00)
        b = h01 + fx * (h11 - h01)
        return a + fy * (b - a)

    def skip(self, p: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Largest safe advance in t for each ray at point p (0 where none is safe)."""
        sc = self.scene
        best = np.zeros(len(p), np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_dx = np.where(np.abs(d[:, 0]) > 1e-9, 1.0 / d[:, 0], np.inf)
            inv_dy = np.where(np.abs(d[:, 1]) > 1e-9, 1.0 / d[:, 1], np.inf)
            for size, tx, tmax in self.tiles:
                gx = (p[:, 0] - sc.x0 + 0.5 * sc.res) / size
                gy = (p[:, 1] - sc.y0 + 0.5 * sc.res) / size
                ix = np.floor(gx)
                iy = np.floor(gy)
                ty = len(tmax) // tx
                inside = (ix >= 0) & (iy >= 0) & (ix < tx) & (iy < ty)
                k = (np.clip(iy, 0, ty - 1) * tx + np.clip(ix, 0, tx - 1)).astype(np.int32)
                top = np.where(inside, tmax.take(k), -np.inf)
                # t to the tile's exit along the ray (rays in the z-depth parametrisation).
                ex = np.abs((np.where(d[:, 0] > 0, ix + 1, ix) - gx) * size * inv_dx)
                ey = np.abs((np.where(d[:, 1] > 0, iy + 1, iy) - gy) * size * inv_dy)
                exit_t = np.minimum(ex, ey) + 1e-3
                z_exit = p[:, 2] + d[:, 2] * exit_t
                safe = (np.minimum(p[:, 2], z_exit) > top + 0.01) & np.isfinite(exit_t)
                best = np.where(safe & (exit_t > best), exit_t, best)
        return best


def _march(scene: Scene, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays with the heightfield.

    ``origin`` (3,) and ``dirs`` (N, 3, z-depth parametrised) are in the world frame.
    Returns ``t`` (N,) z-depth of the hit (inf = no hit) and the point just *inside* the
    surface (N, 3), used to pick the hit cell.
    """
    # The tiles are built once per scene object and kept on it.
    hf = scene.__dict__.get("_heightfield")
    if hf is None:
        hf = scene.__dict__["_heightfield"] = _Heightfield(scene)
    n = len(dirs)
    t_hit = np.full(n, np.inf, np.float32)
    lo = np.zeros(n, np.float32)
    hi = np.zeros(n, np.float32)
    hit_mask = np.zeros(n, bool)
    active = np.arange(n)
    d = dirs
    t = np.full(n, NEAR_M, np.float32)
    t_prev = t.copy()
    top = scene.max_height + 0.05
    while active.size:
        p = origin + d * t[:, None]
        below = p[:, 2] <= hf.height(p[:, 0], p[:, 1])
        if below.any():
            idx = active[below]
            lo[idx] = t_prev[below]
            hi[idx] = t[below]
            hit_mask[idx] = True
        # Give up on rays past the far limit or climbing above everything in the scene.
        gone = (t > FAR_M) | ((p[:, 2] > top) & (d[:, 2] >= 0))
        keep = ~(below | gone)
        active, d, t, p = active[keep], d[keep], t[keep], p[keep]
        t_prev = t
        step = np.maximum(STEP_MIN_M + STEP_GROWTH * t, hf.skip(p, d))
        t = t + step

    idx = np.flatnonzero(hit_mask)
    d = dirs[idx]
    a, b = lo[idx], hi[idx]
    for _ in range(BISECTIONS):
        m = 0.5 * (a + b)
        p = origin + d * m[:, None]
        under = p[:, 2] <= hf.height(p[:, 0], p[:, 1])
        b = np.where(under, m, b)
        a = np.where(under, a, m)
    # Secant step on f(t) = z(t) - h(t) within the final bracket (exact for a plane).
    pa = origin + d * a[:, None]
    pb = origin + d * b[:, None]
    fa = pa[:, 2] - hf.height(pa[:, 0], pa[:, 1])
    fb = pb[:, 2] - hf.height(pb[:, 0], pb[:, 1])
    denom = np.where(np.abs(fa - fb) > 1e-9, fa - fb, 1.0)
    t_hit[idx] = np.clip(a + (b - a) * fa / denom, a, b)
    inside = np.zeros((n, 3), np.float32)
    inside[idx] = pb
    return t_hit, inside


def _step_edges(scene: Scene) -> np.ndarray:
    """Per-cell bool: within a cell of a height jump over 4 cm (cached on the scene)."""
    edges = scene.__dict__.get("_step_edges")
    if edges is None:
        k3 = np.ones((3, 3), np.uint8)
        jump = cv2.dilate(scene.height, k3) - cv2.erode(scene.height, k3)
        edges = scene.__dict__["_step_edges"] = jump > 0.04
    return edges


def _hit_cell(scene: Scene, p: np.ndarray) -> np.ndarray:
    """Flat index of the cell that owns a surface point.

    Of the four cells around the point, the *highest* one: a wall face or stair riser
    belongs to the block it bounds, not to the ground cell in front of it.
    """
    ny, nx = scene.shape
    gx = np.clip((p[:, 0] - scene.x0) / scene.res, 0, nx - 1.001)
    gy = np.clip((p[:, 1] - scene.y0) / scene.res, 0, ny - 1.001)
    ix = gx.astype(np.int32)
    iy = gy.astype(np.int32)
    flat = iy * nx + ix
    cand = np.stack([flat, flat + 1, flat + nx, flat + nx + 1], 1)
    h = scene.height.ravel()[cand]
    return cand[np.arange(len(cand)), np.argmax(h, axis=1)]


def _normals(scene: Scene, p: np.ndarray) -> np.ndarray:
    """Unit surface normals of the bilinear heightfield patch at points p (N, 3)."""
    ny, nx = scene.shape
    gx = np.clip((p[:, 0] - scene.x0) / scene.res, 0, nx - 1.001)
    gy = np.clip((p[:, 1] - scene.y0) / scene.res, 0, ny - 1.001)
    ix = gx.astype(np.int32)
    iy = gy.astype(np.int32)
    fx = gx - ix
    fy = gy - iy
    H = scene.height
    h00, h10 = H[iy, ix], H[iy, ix + 1]
    h01, h11 = H[iy + 1, ix], H[iy + 1, ix + 1]
    dhdx = ((1 - fy) * (h10 - h00) + fy * (h11 - h01)) / scene.res
    dhdy = ((1 - fx) * (h01 - h00) + fx * (h11 - h10)) / scene.res
    n = np.stack([-dhdx, -dhdy, np.ones_like(dhdx)], 1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _albedo(cls: np.ndarray, p: np.ndarray, t: np.ndarray, seed: int) -> np.ndarray:
    """Procedural albedo (N, 3) of terrain classes ``cls`` at world points ``p``.

    Noise is evaluated at world coordinates, so textures stick to the surfaces. Vertical
    faces get texture from mixing z into both noise coordinates. Fine detail fades out with
    range, like a mip-map, so distant ground does not sparkle.
    """
    u = p[:, 0] + 0.7 * p[:, 2]
    v = p[:, 1] - 0.7 * p[:, 2]
    coarse = fbm(u, v, seed + 11, 0.35, 3)
    medium = fbm(u, v, seed + 23, 2.5, 3)
    ff = _MAT_FF[cls]
    fine = fbm(u * ff, v * ff, seed + 37, 1.0, 2)
    w = _MAT_W[cls]
    fade_fine = np.clip(1.5 - t / 6.0, 0, 1)
    fade_med = np.clip(1.5 - t / 25.0, 0, 1)
    mix = w[:, 0] * coarse + w[:, 1] * medium * fade_med + w[:, 2] * fine * fade_fine
    mix = np.clip(0.5 + 0.9 * mix, 0, 1)[:, None]
    rgb = _MAT_A[cls] * (1 - mix) + _MAT_B[cls] * mix

    # Class-specific structure: paving joints, brick courses, bark stripes, wet mud sheen.
    paved = cls == _CLS["paved"]
    if paved.any():
        gx = np.abs(((p[paved, 0] + 0.3) % 0.6) - 0.3)
        gy = np.abs(((p[paved, 1] + 0.3) % 0.6) - 0.3)
        joint = (np.maximum(gx, gy) > 0.285) & (t[paved] < 12)
        rgb[paved] *= np.where(joint, 0.75, 1.0)[:, None]
    wall = cls == _CLS["wall"]
    if wall.any():
        course = ((p[wall, 2] % 0.15) < 0.012) & (t[wall] < 15)
        rgb[wall] *= np.where(course, 0.7, 1.0)[:, None]
    tree = cls == _CLS["tree"]
    if tree.any():
        ang = np.arctan2(p[tree, 1], p[tree, 0])
        stripes = fbm(ang * 40.0, p[tree, 2] * 1.5, seed + 41, 1.0, 2)
        rgb[tree] *= (0.8 + 0.25 * stripes)[:, None]
    gravel = cls == _CLS["gravel"]
    if gravel.any():
        # Speckle: pebble-sized (~2 cm) light and dark grains, fading out with range.
        g = value_noise(p[gravel, 0] * 45.0, p[gravel, 1] * 45.0, seed + 43)
        h = value_noise(p[gravel, 0] * 45.0 + 7.7, p[gravel, 1] * 45.0 - 3.1, seed + 47)
        fade = np.clip(1.6 - t[gravel] / 7.0, 0.25, 1)
        grain = np.where(g > 0.35, 1.35, np.where(g < -0.35, 0.6, 1.0)) * (1 + 0.12 * h)
        rgb[gravel] *= (1 + (grain - 1) * fade)[:, None]
    rocks = cls == _CLS["rocks"]
    if rocks.any():
        # Stones: dark cracks and crevices between lighter faces.
        c = np.abs(fbm(u[rocks] * 3.0, v[rocks] * 3.0, seed + 59, 1.0, 3))
        rgb[rocks] *= np.where(c < 0.07, 0.55, 1.0)[:, None]
    mud = cls == _CLS["mud"]
    if mud.any():
        # Wet mud: water-filled hollows (low-frequency puddles) and tyre-like ruts.
        wet = fbm(p[mud, 0], p[mud, 1], seed + 61, 0.7, 2)
        rgb[mud] *= (0.85 + 0.2 * np.clip(wet, -1, 0) + 0.1 * (wet > 0.15))[:, None]
    return rgb


def _gloss(
    cls: np.ndarray, p: np.ndarray, n: np.ndarray, view: np.ndarray, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(wetness in [0, 1], sun glint) per hit: mud is wet, its puddles mirror the sky."""
    wet = np.zeros(len(cls), np.float32)
    mud = cls == _CLS["mud"]
    if mud.any():
        w = fbm(p[mud, 0], p[mud, 1], seed + 61, 0.7, 2)
        wet[mud] = 0.35 + 0.65 * np.clip((w - 0.0) / 0.25, 0, 1)
    glint = np.zeros(len(cls), np.float32)
    if mud.any():
        d = view[mud] / np.linalg.norm(view[mud], axis=1, keepdims=True)
        nn = n[mud]
        r = d - 2 * (d * nn).sum(1, keepdims=True) * nn
        glint[mud] = np.clip(r @ SUN_DIR.astype(np.float32), 0, 1) ** 24
    return wet, glint


def _sky(dirs: np.ndarray, seed: int) -> np.ndarray:
    """Sky colour (N, 3) of world ray directions: a gradient, a sun glow and soft clouds."""
    d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    elev = np.clip(d[:, 2], 0, 1)[:, None]
    rgb = SKY_HORIZON * (1 - elev) ** 2 + SKY_ZENITH * (1 - (1 - elev) ** 2)
    sun = np.clip(d @ SUN_DIR.astype(np.float32), 0, 1) ** 64
    rgb = rgb + 0.5 * sun[:, None]
    # Clouds on a virtual plane: project the direction to it.
    z = np.maximum(d[:, 2], 0.05)
    cloud = fbm(d[:, 0] / z * 0.6, d[:, 1] / z * 0.6, seed + 53, 1.0, 4)
    cover = np.clip((cloud - 0.05) * 2.0, 0, 0.8)[:, None]
    return rgb * (1 - cover) + 0.95 * cover


def _person_hit(person: Person, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """z-depth t at which rays hit a person's cylinder (inf = miss), vectorised."""
    ox, oy = origin[0] - person.x, origin[1] - person.y
    dx, dy = dirs[:, 0], dirs[:, 1]
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - person.radius**2
    disc = b * b - 4 * a * c
    ok = (disc >= 0) & (a > 1e-12)
    sq = np.sqrt(np.where(ok, disc, 0))
    t = np.where(ok, (-b - sq) / (2 * np.where(a > 1e-12, a, 1)), np.inf)
    z = origin[2] + dirs[:, 2] * t
    ok &= (t > NEAR_M) & (z >= person.z_ground) & (z <= person.z_ground + person.height)
    return np.where(ok, t, np.inf).astype(np.float32)


def _person_color(person: Person, p: np.ndarray) -> np.ndarray:
    """Clothes by height: dark trousers, a red jacket, a skin-coloured head."""
    rel = (p[:, 2] - person.z_ground) / person.height
    rgb = np.empty((len(p), 3), np.float32)
    rgb[:] = (0.15, 0.17, 0.28)
    rgb[rel > 0.5] = (0.75, 0.18, 0.12)
    rgb[rel > 0.86] = (0.80, 0.60, 0.48)
    return rgb


def render(
    scene: Scene, camera: CameraModel, T_world_cam: np.ndarray, persons: tuple[Person, ...] = ()
) -> RenderResult:
    """Render one clean view of ``scene``.

    ``T_world_cam`` is the 4x4 pose of the camera *optical* frame in the scene's world
    frame (``odom``). ``persons`` are extra moving obstacles.
    """
    R = T_world_cam[:3, :3].astype(np.float32)
    origin = T_world_cam[:3, 3].astype(np.float32)
    dirs = camera.rays() @ R.T  # world directions, z-depth parametrised
    n = len(dirs)
    t, inside = _march(scene, origin, dirs)
    hit = np.isfinite(t)
    cell = np.full(n, -1, np.int32)
    semantic = np.full(n, SKY.id, np.uint8)
    rgb = np.zeros((n, 3), np.float32)

    idx = np.flatnonzero(hit)
    p = origin + dirs[idx] * t[idx, None]
    cells = _hit_cell(scene, inside[idx])
    cls = scene.classes.ravel()[cells]
    cell[idx] = cells
    semantic[idx] = cls
    normal = _normals(scene, inside[idx])
    lambert = np.clip(normal @ SUN_DIR.astype(np.float32), 0, 1)
    if scene.shade is None:
        raise CatvizError(f"scene {scene.name!r} has no shade map; build it with build_scene")
    shade = scene.shade.ravel()[cells]
    light = AMBIENT * (0.6 + 0.4 * shade) + SUN_LIGHT * lambert * shade
    albedo = _albedo(cls, p, t[idx], scene.seed)
    stairs = cls == _CLS["stairs"]
    if stairs.any():
        # Risers (steep faces) sit in their own shadow; tread edges (nosings) are dark lines.
        riser = normal[stairs, 2] < 0.6
        nosing = _step_edges(scene).ravel()[cells[stairs]] & ~riser & (t[idx][stairs] < 15)
        albedo[stairs] *= np.where(riser, 0.62, np.where(nosing, 0.5, 1.0))[:, None]
    rgb[idx] = albedo * light[:, None]
    wet, glint = _gloss(cls, p, normal, dirs[idx], scene.seed)
    if wet.any():
        d = dirs[idx] / np.linalg.norm(dirs[idx], axis=1, keepdims=True)
        mirrored = d * np.array([1.0, 1.0, -1.0], np.float32)
        sky: np.ndarray = _sky(mirrored[wet > 0], scene.seed) * 0.55
        k = wet[wet > 0, None] * 0.45
        rgb[idx[wet > 0]] = (
            rgb[idx[wet > 0]] * (1 - k) + sky * k + (1.2 * glint[wet > 0] * shade[wet > 0])[:, None]
        )

    for person in persons:
        tp = _person_hit(person, origin, dirs)
        near = tp < t
        if near.any():
            j = np.flatnonzero(near)
            pp = origin + dirs[j] * tp[j, None]
            nrm = np.zeros((len(j), 3), np.float32)
            nrm[:, 0] = pp[:, 0] - person.x
            nrm[:, 1] = pp[:, 1] - person.y
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-6)
            lam = np.clip(nrm @ SUN_DIR.astype(np.float32), 0, 1)
            rgb[j] = _person_color(person, pp) * (AMBIENT + SUN_LIGHT * lam)[:, None]
            t[j] = tp[j]
            semantic[j] = PERSON.id
            cell[j] = -1

    # Haze towards the horizon colour with distance, and the sky where nothing was hit.
    hit = np.isfinite(t)
    sky = np.flatnonzero(~hit)
    rgb[sky] = _sky(dirs[sky], scene.seed)
    dist = t[hit] * np.linalg.norm(dirs[hit], axis=1)
    fog = (1 - np.exp(-dist / FOG_M))[:, None]
    rgb[hit] = rgb[hit] * (1 - fog) + SKY_HORIZON * fog

    h, w = camera.height, camera.width
    depth = np.where(hit, t, np.nan).astype(np.float32)
    return RenderResult(
        rgb=np.clip(rgb, 0, 1).reshape(h, w, 3),
        depth=depth.reshape(h, w),
        semantic=semantic.reshape(h, w),
        cell=cell.reshape(h, w),
    )
