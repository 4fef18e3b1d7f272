"""Contact sheet: one row per scene with RGB, depth, semantic GT and two GT masks.

``catviz synth --preview FILE.png`` writes it. Each row is one view from a bundled run
(the legged robot's camera at a chosen time), rendered with the same sensor models as the
recordings, so it shows what the data looks like. Depth uses one fixed colour range
(0 to the sensor's maximum range, black = invalid); masks are white = traversable.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from catviz.core.errors import CatvizError
from catviz.core.terrain import GT_CLASSES
from catviz.profiles import load_profiles
from catviz.synth.groundtruth import traversable_mask
from catviz.synth.renderer import CameraModel, render
from catviz.synth.scenes import SCENE_NAMES, build_scene
from catviz.synth.sensor import ColorModel, DepthModel, noisy_depth, sensor_rgb
from catviz.synth.trajectories import plan_trajectory, route_key

# Which camera shows each scene best: (robot, time in s along its route).
# Every route starts facing its first legged-only obstacle, whatever the seed's layout.
PREVIEW_VIEWS: dict[str, tuple[str, float]] = {
    "stairs-plaza": ("wheeled", 1.2),
    "forest-trail": ("legged", 1.5),
    "rocky-passage": ("legged", 1.5),
    "street-kerb": ("wheeled", 1.0),
    "mud-field": ("legged", 1.5),
}
COLUMNS = ("RGB", "depth", "semantic GT", "wheeled GT", "legged GT")
_PALETTE = np.array([c.color for c in GT_CLASSES], np.uint8)


def depth_to_color(depth_mm: np.ndarray, max_range_m: float) -> np.ndarray:
    """Turbo-coloured depth (RGB uint8) on the fixed range [0, max_range_m]; 0 → black."""
    z = depth_mm.astype(np.float32) / 1000.0
    u8 = (np.clip(z / max_range_m, 0, 1) * 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1].copy()
    rgb[depth_mm == 0] = 0
    return rgb


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    # A 1-pixel dark shadow under white text: readable on any tile. (A thicker outline
    # would change OpenCV's glyph advance and misalign the two layers.)
    cv2.putText(out, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(out, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def _legend(width: int) -> np.ndarray:
    """A strip with every ground-truth class colour and name."""
    per_row = 6
    cell_w = width // per_row
    rows = -(-len(GT_CLASSES) // per_row)
    img = np.full((rows * 22 + 6, width, 3), 255, np.uint8)
    for i, c in enumerate(GT_CLASSES):
        x, y = (i % per_row) * cell_w + 6, (i // per_row) * 22 + 6
        cv2.rectangle(img, (x, y), (x + 16, y + 16), c.color, -1)
        cv2.putText(
            img,
            f"{c.id} {c.name}",
            (x + 22, y + 13),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.42,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    return img


def preview_row(scene_name: str, seed: int, camera: CameraModel | None = None) -> np.ndarray:
    """One contact-sheet row (RGB uint8) for a scene."""
    camera = camera or CameraModel()
    profiles = load_profiles()
    robot, t = PREVIEW_VIEWS[scene_name]
    scene = build_scene(scene_name, seed)
    profile = profiles[robot]
    traj = plan_trajectory(
        scene, scene.routes[route_key(robot)], robot, profile.footprint_width_m, t + 1.0
    )
    clean = render(scene, camera, traj.pose(t) @ profile.T_base_cam)
    rng = np.random.default_rng([seed, SCENE_NAMES.index(scene_name), 1000])
    depth_model = DepthModel()
    rgb = sensor_rgb(clean.rgb, 1.0, ColorModel(), rng)
    depth = depth_to_color(
        noisy_depth(clean.depth, camera.fx, depth_model, rng), depth_model.max_range_m
    )
    tiles = [rgb, depth, _PALETTE[clean.semantic]]
    for name in ("wheeled", "legged"):
        mask = traversable_mask(scene, profiles[name], clean.cell)
        tiles.append(np.repeat(mask[..., None], 3, axis=2))
    tiles = [
        _label(tile, f"{scene_name}: {col}" if i == 0 else col)
        for i, (tile, col) in enumerate(zip(tiles, COLUMNS, strict=True))
    ]
    gap = np.full((camera.height, 4, 3), 255, np.uint8)
    parts: list[np.ndarray] = []
    for tile in tiles:
        parts += [tile, gap]
    return np.hstack(parts[:-1])


def write_preview(
    path: Path,
    seed: int,
    scenes: tuple[str, ...] = SCENE_NAMES,
    on_row: Callable[[str], None] | None = None,
) -> Path:
    """Render the contact sheet for ``scenes`` and write it as a PNG (atomically)."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise CatvizError(f"--preview {path}: the contact sheet is a PNG; name it *.png")
    rows: list[np.ndarray] = []
    for name in scenes:
        rows.append(preview_row(name, seed))
        rows.append(np.full((4, rows[-1].shape[1], 3), 255, np.uint8))
        if on_row is not None:
            on_row(name)
    sheet = np.vstack([*rows, _legend(rows[0].shape[1])])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")
    if not cv2.imwrite(str(tmp), sheet[..., ::-1]):
        raise CatvizError(f"could not write {path}")
    os.replace(tmp, path)
    return path
