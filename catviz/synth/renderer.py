"""Per-pixel ray casting of a catworld scene: colour, exact depth and semantic class.

Every pixel of a small pinhole camera (320x240 by default) is traced and shaded on its
own, in compiled loops (:mod:`catviz.synth.raycast`, numba, both cores); this module
holds the scene-facing API, the materials and the constants. A ray leaves the camera
optical centre through each pixel; its parameter ``t`` is the *z-depth* in the optical
frame (x right, y down, z forward), because the ray direction is ``K^-1 [u, v, 1]`` with
unit z. The ray marches over the scene heightfield with steps that grow with range (so
far pixels cost no more than near ones), and each hit is refined by bisection and a
final secant step, which is exact for planar ground.

:func:`render` returns the *clean* image and depth; :mod:`catviz.synth.sensor` adds the
camera and depth-sensor noise. The renderer knows nothing about robots or ROS.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from catviz.core.errors import CatvizError
from catviz.core.terrain import GT_CLASSES, PERSON, SKY, TERRAIN_CLASSES
from catviz.synth import raycast
from catviz.synth.scenes import SUN_DIR, Scene

# Ray marching: step (in z-depth metres) = STEP_MIN + STEP_GROWTH * t, out to FAR_M.
STEP_MIN_M = 0.02
STEP_GROWTH = 0.012
NEAR_M = 0.05
FAR_M = 35.0
BISECTIONS = 7
# Max-height tiles (fine, coarse) in cells: 0.2 m and 1.6 m at 2.5 cm cells. The coarse
# size is a multiple of the fine one, so every fine tile lies inside one coarse tile.
TILE_CELLS = (8, 64)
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
    hit within ``FAR_M`` (sky). ``semantic``: uint8 class ids of :mod:`catviz.core.terrain`
    (terrain classes, ``SKY``, ``PERSON``). ``cell``: int32 flat index of the scene cell
    that was hit, -1 for sky and the person (for looking up per-cell ground truth).
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    cell: np.ndarray


# Per-class material: two albedo colours mixed by noise at three scales (coarse, medium,
# fine), plus class-specific structure in :func:`catviz.synth.raycast.shade`. Appearance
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


def _tiles(scene: Scene) -> tuple[np.float32, np.ndarray, np.float32, np.ndarray]:
    """Max-height tiles of a scene for empty-space skipping (cached on the scene).

    (fine tile size in metres, fine tiles' maximum surface height (ty, tx), coarse size,
    coarse tiles' maximum), for the tile sizes of :data:`TILE_CELLS`. A ray segment that
    stays above a tile's maximum cannot hit anything inside it, so the march jumps to the
    tile's exit instead of stepping finely.
    """
    cached = scene.__dict__.get("_tiles")
    if cached is not None:
        return cached  # type: ignore[no-any-return]
    ny, nx = scene.shape
    levels = []
    for b in TILE_CELLS:
        ty, tx = -(-ny // b), -(-nx // b)
        pad = np.full((ty * b, tx * b), -np.inf, np.float32)
        pad[:ny, :nx] = scene.height
        # A bilinear sample near a tile edge also reads the next cell: pad by one cell.
        tile_max = pad.reshape(ty, b, tx, b).max(axis=(1, 3))
        grown = tile_max.copy()
        grown[:, :-1] = np.maximum(grown[:, :-1], tile_max[:, 1:])
        grown[:-1, :] = np.maximum(grown[:-1, :], grown[1:, :])
        levels.append((np.float32(b * scene.res), grown))
    tiles = (levels[0][0], levels[0][1], levels[1][0], levels[1][1])
    scene.__dict__["_tiles"] = tiles
    return tiles


def _step_edges(scene: Scene) -> np.ndarray:
    """Per-cell bool: within a cell of a height jump over 4 cm (cached on the scene)."""
    edges = scene.__dict__.get("_step_edges")
    if edges is None:
        k3 = np.ones((3, 3), np.uint8)
        jump = cv2.dilate(scene.height, k3) - cv2.erode(scene.height, k3)
        edges = scene.__dict__["_step_edges"] = jump > 0.04
    return edges  # type: ignore[no-any-return]


def _march(scene: Scene, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First intersection of rays with the heightfield.

    ``origin`` (3,) and ``dirs`` (N, 3, z-depth parametrised) are in the world frame.
    Returns ``t`` (N,) z-depth of the hit (inf = no hit) and the point just *inside* the
    surface (N, 3), used to pick the hit cell.
    """
    ny, nx = scene.shape
    return raycast.march(  # type: ignore[no-any-return]
        scene.height.ravel(), nx, ny, np.float32(scene.x0), np.float32(scene.y0), scene.res,
        _tiles(scene), np.float32(scene.max_height + 0.05), origin, dirs,
        np.float32(NEAR_M), np.float32(FAR_M), np.float32(STEP_MIN_M),
        np.float32(STEP_GROWTH), BISECTIONS,
    )  # fmt: skip


def _noise(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The shading's stacked noise tables for one scene seed (kept per seed)."""
    if seed not in _NOISE:
        _NOISE[seed] = raycast.noise_tables(seed)
    return _NOISE[seed]


_NOISE: dict[int, tuple[np.ndarray, np.ndarray]] = {}
_SHADED_IDS = np.array(
    [_CLS[c] for c in ("paved", "wall", "tree", "gravel", "rocks", "mud", "stairs")] + [SKY.id],
    np.int64,
)


def compile_renderer() -> None:
    """Compile the renderer's loops now (a tiny flat scene seen by a 4x3 camera): about
    30 s the first time after an install, then loaded from numba's cache in well under
    a second. Commands call it under a status line so the first frame does not look
    hung; :func:`render` would compile on its first call anyway."""
    flat = np.zeros((16, 16), np.float32)
    scene = Scene(
        "compile",
        "a flat square for compiling the renderer",
        0,
        -0.2,
        -0.2,
        0.025,
        flat,
        np.full(flat.shape, _CLS["paved"], np.uint8),
        {},
        shade=np.ones_like(flat),
    )
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # optical frame looking along +x
    T[2, 3] = 0.3
    render(scene, CameraModel(4, 3, 2.0, 2.0, 1.5, 1.0), T)


@functools.lru_cache(maxsize=8)
def _camera_rays(camera: CameraModel) -> np.ndarray:
    """The camera's pixel rays (:meth:`CameraModel.rays`), made once per camera."""
    return camera.rays()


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
    # World directions (z-depth parametrised), R @ ray written out: where numpy was
    # imported before catviz (whose __init__ keeps OpenBLAS to one thread), a matrix
    # product would wake BLAS's thread pool, whose spinning threads slow the march down.
    rays = _camera_rays(camera)
    dirs = rays[:, :1] * R[:, 0] + rays[:, 1:2] * R[:, 1] + R[:, 2]
    t, inside = _march(scene, origin, dirs)
    if scene.shade is None:
        raise CatvizError(f"scene {scene.name!r} has no shade map; build it with build_scene")
    rgb, semantic, cell = raycast.shade(
        t, inside, origin, dirs, scene.height, scene.classes, scene.shade,
        _step_edges(scene), np.float32(scene.res), np.float32(scene.x0),
        np.float32(scene.y0), *_noise(scene.seed), _MAT_A, _MAT_B, _MAT_W, _MAT_FF,
        _SHADED_IDS, SUN_DIR.astype(np.float32), SKY_ZENITH, SKY_HORIZON,
        np.float32(AMBIENT), np.float32(SUN_LIGHT), np.float32(FOG_M),
    )  # fmt: skip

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
            lam = np.clip((nrm * SUN_DIR.astype(np.float32)).sum(1), 0, 1)
            colour = _person_color(person, pp) * (AMBIENT + SUN_LIGHT * lam)[:, None]
            fog = (1 - np.exp(-tp[j] * np.linalg.norm(dirs[j], axis=1) / FOG_M))[:, None]
            rgb[j] = np.clip(colour * (1 - fog) + SKY_HORIZON * fog, 0, 1)
            t[j] = tp[j]
            semantic[j] = PERSON.id
            cell[j] = -1

    hit = np.isfinite(t)
    h, w = camera.height, camera.width
    depth = np.where(hit, t, np.nan).astype(np.float32)
    return RenderResult(
        rgb=rgb.reshape(h, w, 3),
        depth=depth.reshape(h, w),
        semantic=semantic.reshape(h, w),
        cell=cell.reshape(h, w),
    )
