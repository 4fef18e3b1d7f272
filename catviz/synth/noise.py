"""Deterministic, vectorised value noise for procedural textures and terrain relief.

Everything here is a pure function of ``(x, y, seed)``: a point of the world always gets
the same noise value, so textures stay glued to the ground while the camera moves, and
the same seed renders the same bytes. Coordinates are in metres (world frame ``odom``);
``frequency`` is in cycles per metre.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Lattice hash: a seeded permutation of 0..255 (doubled to avoid a modulo on the second
# lookup) and one random value in [-1, 1] per lattice cell.
_TABLE = 256


def _tables(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    perm = rng.permutation(_TABLE).astype(np.int32)
    values = rng.uniform(-1.0, 1.0, _TABLE).astype(np.float32)
    return np.concatenate([perm, perm]), values


_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def lattice_tables(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The lattice hash of ``seed``: permutation (512,) int32 and values (256,) float32,
    as :func:`value_noise` reads them (also the compiled renderer's, catviz.synth.raycast).
    """
    # Building the tables is cheap but noise is called once per octave per frame.
    if seed not in _CACHE:
        _CACHE[seed] = _tables(seed)
    return _CACHE[seed]


@njit(cache=True, inline="always")
def value_noise_at(perm, values, x, y):  # type: ignore[no-untyped-def]
    """Value noise at one point (float32 x, y) from :func:`lattice_tables`: the compiled
    kernel behind :func:`value_noise`, also called per pixel by the renderer's shading."""
    xf = np.float32(math.floor(x))
    yf = np.float32(math.floor(y))
    ix = np.int32(xf) & (_TABLE - 1)
    iy = np.int32(yf) & (_TABLE - 1)
    fx = x - xf
    fy = y - yf
    # Smoothstep weights give continuous first derivatives (no visible lattice creases).
    sx = fx * fx * (np.float32(3.0) - np.float32(2.0) * fx)
    sy = fy * fy * (np.float32(3.0) - np.float32(2.0) * fy)
    ix1 = (ix + 1) & (_TABLE - 1)
    iy1 = (iy + 1) & (_TABLE - 1)
    px0 = perm[ix]
    px1 = perm[ix1]
    v00 = values[perm[px0 + iy]]
    v10 = values[perm[px1 + iy]]
    v01 = values[perm[px0 + iy1]]
    v11 = values[perm[px1 + iy1]]
    a = v00 + sx * (v10 - v00)
    b = v01 + sx * (v11 - v01)
    return a + sy * (b - a)


@njit(cache=True)
def _value_noise_flat(perm, values, x, y, out):  # type: ignore[no-untyped-def]
    for i in range(x.size):
        out[i] = value_noise_at(perm, values, x[i], y[i])


def value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [-1, 1] at lattice spacing 1 (any array shape, float32 out)."""
    perm, values = lattice_tables(seed)
    xb, yb = np.broadcast_arrays(np.asarray(x, np.float32), np.asarray(y, np.float32))
    out = np.empty(xb.shape, np.float32)
    _value_noise_flat(perm, values, xb.ravel(), yb.ravel(), out.reshape(-1))
    return out


def fbm(
    x: np.ndarray,
    y: np.ndarray,
    seed: int,
    frequency: float = 1.0,
    octaves: int = 4,
    gain: float = 0.5,
) -> np.ndarray:
    """Fractal sum of ``octaves`` value-noise layers, normalised to roughly [-1, 1].

    Each octave doubles the frequency and multiplies the amplitude by ``gain``. Octaves use
    different seeds and a small rotation-free offset so their lattices do not line up.
    """
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    total = np.zeros(np.broadcast_shapes(x.shape, y.shape), dtype=np.float32)
    amplitude = 1.0
    norm = 0.0
    f = frequency
    for k in range(octaves):
        offset = 17.31 * (k + 1)
        total += amplitude * value_noise(x * f + offset, y * f - offset, seed + 101 * k)
        norm += amplitude
        amplitude *= gain
        f *= 2.0
    return total / norm
