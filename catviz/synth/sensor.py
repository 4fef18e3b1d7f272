"""Camera and depth-sensor models applied to a clean render.

Depth follows an active-stereo (RealSense-like) model: the true z-depth is converted to
disparity ``d = f * B / z`` (pixels), Gaussian disparity noise is added and the result is
quantised to a fraction of a pixel, then converted back. Most of the noise is spatially
correlated (smooth blotches, like the matching-window errors of a real stereo sensor),
the rest is per pixel. The depth error therefore grows
with the square of the range (σ_z = z² σ_d / (f B): ~3.5 mm at 1 m, ~9 cm at 5 m
for the default 320x240 camera), and the
quantisation makes flat surfaces come out in depth bands, as on real sensors (it also
keeps the 16-bit images compressible). Invalid pixels are written as 0 (16UC1 mm):
sky, beyond :attr:`DepthModel.max_range_m`, closer than ``min_range_m``, a random fraction
of pixels on depth edges (stereo matching fails at occlusion boundaries), sparse dropouts,
and everything while the lens is covered.

Colour: exposure gain (events), vignetting, Gaussian read noise, 8-bit quantisation; the
recorder then JPEG-encodes it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DepthModel:
    """Parameters of the depth sensor. Metres, pixels."""

    baseline_m: float = 0.05
    disparity_sigma_px: float = 0.04
    disparity_step_px: float = 1.0 / 12.0
    noise_correlation: float = 0.85  # share (in amplitude) of smooth, correlated noise
    noise_cell_px: int = 8  # size of the correlated noise blotches
    min_range_m: float = 0.2
    max_range_m: float = 12.0
    edge_jump_rel: float = 0.05  # relative second difference of depth counted as an edge
    edge_drop_prob: float = 0.5
    dropout_prob: float = 0.002

    def sigma_m(self, z: np.ndarray | float, fx: float) -> np.ndarray | float:
        """Standard deviation of the depth error (m) at z-depth ``z`` for focal length ``fx``."""
        return np.asarray(z) ** 2 * self.disparity_sigma_px / (fx * self.baseline_m)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ColorModel:
    """Parameters of the colour camera (values in [0, 1] image units)."""

    read_noise: float = 0.006
    vignetting: float = 0.18  # brightness loss at the image corners
    jpeg_quality: int = 85

    def to_dict(self) -> dict:
        return asdict(self)


def noisy_depth(
    depth_m: np.ndarray, fx: float, model: DepthModel, rng: np.random.Generator
) -> np.ndarray:
    """Sensor depth as uint16 millimetres (0 = invalid) from a clean z-depth (NaN = no hit)."""
    valid = np.isfinite(depth_m) & (depth_m >= model.min_range_m) & (depth_m <= model.max_range_m)
    z = np.where(valid, depth_m, 1.0).astype(np.float64)
    fb = fx * model.baseline_m
    h, w = z.shape
    cells = rng.normal(0.0, 1.0, (-(-h // model.noise_cell_px), -(-w // model.noise_cell_px)))
    smooth: np.ndarray = cv2.resize(
        cells.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR
    )
    smooth /= max(float(smooth.std()), 1e-6)  # interpolation shrinks the variance back to 1
    c = model.noise_correlation
    unit = c * smooth + np.sqrt(1 - c * c) * rng.normal(0.0, 1.0, z.shape)
    disparity = fb / z + model.disparity_sigma_px * unit
    disparity = np.round(disparity / model.disparity_step_px) * model.disparity_step_px
    disparity = np.maximum(disparity, model.disparity_step_px)
    z_meas = fb / disparity

    # Depth edges: a large relative *second* difference along rows or columns (a jump in
    # depth, not a steady gradient: ground seen at a grazing angle is not an edge).
    zc = np.where(np.isfinite(depth_m), depth_m, 1e3)
    jump = np.zeros(z.shape, bool)
    d2x = np.abs(zc[:, :-2] - 2 * zc[:, 1:-1] + zc[:, 2:]) / zc[:, 1:-1]
    d2y = np.abs(zc[:-2, :] - 2 * zc[1:-1, :] + zc[2:, :]) / zc[1:-1, :]
    jump[:, 1:-1] |= d2x > model.edge_jump_rel
    jump[1:-1, :] |= d2y > model.edge_jump_rel
    u = rng.random(z.shape)
    drop = (jump & (u < model.edge_drop_prob)) | (rng.random(z.shape) < model.dropout_prob)
    valid &= ~drop & (z_meas <= model.max_range_m)
    mm = np.where(valid, np.round(z_meas * 1000.0), 0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def vignette(height: int, width: int, strength: float) -> np.ndarray:
    """(H, W) brightness factor: 1 at the centre, 1 - strength at the corners."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((u - (width - 1) / 2) / (width / 2)) ** 2 + ((v - (height - 1) / 2) / (height / 2)) ** 2
    return 1.0 - strength * r2 / 2.0


def sensor_rgb(
    rgb: np.ndarray, gain: float, model: ColorModel, rng: np.random.Generator
) -> np.ndarray:
    """8-bit colour image (H, W, 3 RGB) from a clean render in [0, 1]."""
    h, w = rgb.shape[:2]
    img = rgb * (gain * vignette(h, w, model.vignetting))[..., None]
    img = img + rng.normal(0.0, model.read_noise, img.shape)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def covered_lens(
    height: int, width: int, model: ColorModel, rng: np.random.Generator
) -> np.ndarray:
    """What the camera sees through a hand over the lens: dark, warm, almost uniform."""
    base = np.array([0.07, 0.05, 0.04])
    img = np.broadcast_to(base, (height, width, 3)) * vignette(height, width, 0.5)[..., None]
    img = img + rng.normal(0.0, model.read_noise, img.shape)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
