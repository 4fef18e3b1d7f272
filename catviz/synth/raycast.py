"""The renderer's per-pixel loops, compiled with numba: the heightfield march and shading.

:mod:`catviz.synth.renderer` owns the scene-facing API and the constants; this module is
what runs per pixel. Each pixel is an independent scalar loop (``prange`` over blocks of
pixels, on every core), so a ray stops as soon as it hits instead of waiting for the
slowest ray of a vectorised batch, and the shading of a pixel touches only its own
class's texture. Results do not depend on the thread count.

Arithmetic is float32 throughout, in the order the vectorised numpy version of this code
used, so a frame renders the same as the recordings already bundled (classes equal,
depth to float rounding, colour within 1/255: tests/synth/test_renderer_reference.py).
Units: metres; ``t`` is the z-depth along a ray whose direction has unit z in the
optical frame (see :mod:`catviz.synth.renderer`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from catviz.synth.noise import lattice_tables, value_noise_at

f32 = np.float32

# Noise tables: one seeded permutation (doubled) and value table per (texture, octave).
# A texture is named by its seed offset from the scene seed, as in the numpy version.
NOISE_OFFSETS = (11, 23, 37, 41, 43, 47, 53, 59, 61)
MAX_OCTAVES = 4
_COARSE, _MEDIUM, _FINE, _BARK, _GRAIN_A, _GRAIN_B, _CLOUD, _CRACK, _WET = range(9)
BLOCK = 64  # pixels per parallel work item
BLOCK_STRIDE = 7919  # a prime: scatters the blocks over the image


# --- heightfield ---------------------------------------------------------------------


@njit(cache=True, inline="always")
def _height(hf, nx, ny, x0, y0, inv_res, x, y):  # type: ignore[no-untyped-def]
    """Bilinear height (m) at a world point (float32), clamped to the grid."""
    gx = min(max((x - x0) * inv_res, f32(0.0)), f32(nx - 1.001))
    gy = min(max((y - y0) * inv_res, f32(0.0)), f32(ny - 1.001))
    ix = np.int32(gx)
    iy = np.int32(gy)
    fx = gx - f32(ix)
    fy = gy - f32(iy)
    i = iy * nx + ix
    h00 = hf[i]
    h10 = hf[i + 1]
    h01 = hf[i + nx]
    h11 = hf[i + nx + 1]
    a = h00 + fx * (h10 - h00)
    b = h01 + fx * (h11 - h01)
    return a + fy * (b - a)


@njit(cache=True, inline="always")
def _tile_exit(size, tops, x0, y0, half_res, px, py, pz, dx, dy, dz, inv_dx, inv_dy):  # type: ignore[no-untyped-def]
    """t to the exit of the ray's tile (``tops``: max height per tile, ``size`` m) if the
    ray stays above the tile's maximum until then; 0 where it does not (or where the
    ray runs exactly along a tile border)."""
    ty, tx = tops.shape
    gx = (px - x0 + half_res) / size
    gy = (py - y0 + half_res) / size
    ix = math.floor(gx)
    iy = math.floor(gy)
    top = tops[iy, ix] if ix >= 0 and iy >= 0 and ix < tx and iy < ty else f32(-np.inf)
    bx = f32(ix + 1) if dx > 0 else f32(ix)
    by = f32(iy + 1) if dy > 0 else f32(iy)
    ex = abs((bx - gx) * size * inv_dx)
    ey = abs((by - gy) * size * inv_dy)
    if ex != ex or ey != ey:  # 0 * inf
        return f32(0.0)
    exit_t = min(ex, ey) + f32(1e-3)
    z_exit = pz + dz * exit_t
    if min(pz, z_exit) > top + f32(0.01) and math.isfinite(exit_t):
        return exit_t
    return f32(0.0)


@njit(cache=True, inline="always")
def _skip(tiles, x0, y0, half_res, px, py, pz, dx, dy, dz, inv_dx, inv_dy):  # type: ignore[no-untyped-def]
    """Largest safe advance in t from (px, py, pz) along d over the max-height tiles
    ``tiles`` = (fine size, fine tops, coarse size, coarse tops).

    A coarse tile contains the fine one, is at least as high and ends no earlier: where
    the fine tile is not safe the coarse one is not either, and where the coarse one is
    safe its exit is the further.
    """
    fine = _tile_exit(tiles[0], tiles[1], x0, y0, half_res, px, py, pz, dx, dy, dz,
                      inv_dx, inv_dy)  # fmt: skip
    if fine == 0:
        return fine
    coarse = _tile_exit(tiles[2], tiles[3], x0, y0, half_res, px, py, pz, dx, dy, dz,
                        inv_dx, inv_dy)  # fmt: skip
    return max(fine, coarse)


@njit(cache=True, inline="always")
def _trace(  # type: ignore[no-untyped-def]
    hf, nx, ny, x0, y0, inv_res, half_res, tiles, top,
    ox, oy, oz, dx, dy, dz, near, far, step_min, step_growth, bisections, out,
):  # fmt: skip
    """One ray's first hit: march, bisect, one secant step. Writes ``out`` = (t, inside
    point x, y, z); leaves it untouched where the ray hits nothing."""
    inv_dx = f32(1.0) / dx if abs(dx) > 1e-9 else f32(np.inf)
    inv_dy = f32(1.0) / dy if abs(dy) > 1e-9 else f32(np.inf)
    t = near
    t_prev = t
    while True:
        px = ox + dx * t
        py = oy + dy * t
        pz = oz + dz * t
        if pz <= _height(hf, nx, ny, x0, y0, inv_res, px, py):
            break
        # Give up past the far limit or climbing above everything in the scene.
        if t > far or (pz > top and dz >= 0):
            return
        t_prev = t
        step = max(
            step_min + step_growth * t,
            _skip(tiles, x0, y0, half_res,
                  px, py, pz, dx, dy, dz, inv_dx, inv_dy),
        )  # fmt: skip
        t = t + step
    a, b = t_prev, t
    for _ in range(bisections):
        m = f32(0.5) * (a + b)
        if oz + dz * m <= _height(hf, nx, ny, x0, y0, inv_res, ox + dx * m, oy + dy * m):
            b = m
        else:
            a = m
    # Secant on f(t) = z(t) - h(t) within the final bracket (exact for a plane).
    fa = (oz + dz * a) - _height(hf, nx, ny, x0, y0, inv_res, ox + dx * a, oy + dy * a)
    bx, by, bz = ox + dx * b, oy + dy * b, oz + dz * b
    fb = bz - _height(hf, nx, ny, x0, y0, inv_res, bx, by)
    denom = fa - fb if abs(fa - fb) > 1e-9 else f32(1.0)
    out[0] = min(max(a + (b - a) * fa / denom, a), b)
    out[1], out[2], out[3] = bx, by, bz


@njit(cache=True, inline="always")
def _block(j, n_blocks):  # type: ignore[no-untyped-def]
    """The pixel block that parallel work item ``j`` renders.

    numba splits a ``prange`` into one contiguous range per thread; rays near the horizon
    march far longer than those at the robot's feet, so blocks are scattered over the
    image (a stride coprime with the block count) to give every thread the same mix.
    """
    stride = BLOCK_STRIDE if n_blocks % BLOCK_STRIDE else 1
    return (j * stride) % n_blocks


@njit(cache=True, parallel=True)
def march(  # type: ignore[no-untyped-def]
    hf, nx, ny, x0, y0, res, tiles, top,
    origin, dirs, near, far, step_min, step_growth, bisections,
):  # fmt: skip
    """First hit of every ray with the heightfield (world frame, z-depth parametrised).

    Returns ``t`` (N,) z-depth of the hit (inf = no hit) and the point just inside the
    surface (N, 3), which picks the hit cell.
    """
    n = dirs.shape[0]
    t_hit = np.full(n, np.inf, np.float32)
    inside = np.zeros((n, 3), np.float32)
    inv_res = f32(1.0 / res)
    half_res = f32(0.5 * res)
    n_blocks = (n + BLOCK - 1) // BLOCK
    for j in prange(n_blocks):
        out = np.empty(4, np.float32)
        b = _block(j, n_blocks)
        for r in range(b * BLOCK, min(n, (b + 1) * BLOCK)):
            out[0] = np.inf
            _trace(hf, nx, ny, x0, y0, inv_res, half_res, tiles, top, origin[0], origin[1],
                   origin[2], dirs[r, 0], dirs[r, 1], dirs[r, 2], near, far, step_min,
                   step_growth, bisections, out)  # fmt: skip
            if math.isfinite(out[0]):
                t_hit[r] = out[0]
                inside[r, 0], inside[r, 1], inside[r, 2] = out[1], out[2], out[3]
    return t_hit, inside


# --- noise ---------------------------------------------------------------------------


def noise_tables(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Stacked tables of every texture and octave the shading uses, for one scene seed:
    perms (T*MAX_OCTAVES, 512) int32 and values (T*MAX_OCTAVES, 256) float32, where
    octave k of texture j is row ``j * MAX_OCTAVES + k`` with seed
    ``seed + NOISE_OFFSETS[j] + 101 * k`` (as :func:`catviz.synth.noise.fbm` seeds them)."""
    perms, values = [], []
    for offset in NOISE_OFFSETS:
        for k in range(MAX_OCTAVES):
            p, v = lattice_tables(seed + offset + 101 * k)
            perms.append(p)
            values.append(v)
    return np.stack(perms), np.stack(values)


@njit(cache=True, inline="always")
def _fbm(perms, values, texture, x, y, frequency, octaves):  # type: ignore[no-untyped-def]
    """Fractal sum of value noise, normalised to roughly [-1, 1] (gain 0.5)."""
    total = f32(0.0)
    amplitude = 1.0
    norm = 0.0
    f = frequency
    for k in range(octaves):
        offset = f32(17.31 * (k + 1))
        row = texture * MAX_OCTAVES + k
        xs = x * f32(f) + offset
        ys = y * f32(f) - offset
        total += f32(amplitude) * value_noise_at(perms[row], values[row], xs, ys)
        norm += amplitude
        amplitude *= 0.5
        f *= 2.0
    return total / f32(norm)


# --- shading -------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _clip01(x):  # type: ignore[no-untyped-def]
    return min(max(x, f32(0.0)), f32(1.0))


@njit(cache=True)
def _sky(perms, values, dx, dy, dz, sun, zenith, horizon, out):  # type: ignore[no-untyped-def]
    """Sky colour of a world direction into ``out`` (3,): gradient, sun glow, clouds."""
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    dx, dy, dz = f32(dx / norm), f32(dy / norm), f32(dz / norm)
    elev = _clip01(dz)
    lo = (f32(1.0) - elev) * (f32(1.0) - elev)
    sun_glow = f32(_clip01(dx * sun[0] + dy * sun[1] + dz * sun[2]) ** 64)
    z = max(dz, f32(0.05))
    cloud = _fbm(perms, values, _CLOUD, dx / z * f32(0.6), dy / z * f32(0.6), 1.0, 4)
    cover = min(max((cloud - f32(0.05)) * f32(2.0), f32(0.0)), f32(0.8))
    for c in range(3):
        rgb = horizon[c] * lo + zenith[c] * (f32(1.0) - lo) + f32(0.5) * sun_glow
        out[c] = rgb * (f32(1.0) - cover) + f32(0.95) * cover


@njit(cache=True, parallel=True)
def shade(  # type: ignore[no-untyped-def]
    t, inside, origin, dirs, height, classes, shade_map, step_edges, res, x0, y0,
    perms, values, mat_a, mat_b, mat_w, mat_ff, cls_ids, sun, zenith, horizon,
    ambient, sun_light, fog_m,
):  # fmt: skip
    """Colour, class and cell of every pixel: hazed terrain or the sky, clipped to [0, 1].

    ``t``/``inside`` come from :func:`march`; misses get the sky. ``cls_ids`` holds the
    ids of paved, wall, tree, gravel, rocks, mud, stairs (in that order) and the sky id.
    Returns rgb (N, 3) float32, semantic (N,) uint8 and cell (N,) int32 (-1 = sky).
    """
    n = t.shape[0]
    ny, nx = height.shape
    rgb = np.zeros((n, 3), np.float32)
    semantic = np.empty(n, np.uint8)
    cell = np.full(n, -1, np.int32)
    paved, wall, tree, gravel, rocks, mud, stairs, sky_id = (
        cls_ids[0], cls_ids[1], cls_ids[2], cls_ids[3], cls_ids[4], cls_ids[5],
        cls_ids[6], cls_ids[7],
    )  # fmt: skip
    n_blocks = (n + BLOCK - 1) // BLOCK
    for j in prange(n_blocks):
        sky = np.empty(3, np.float32)
        blk = _block(j, n_blocks)
        for r in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
            dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
            if not math.isfinite(t[r]):
                _sky(perms, values, dx, dy, dz, sun, zenith, horizon, sky)
                for ch in range(3):
                    rgb[r, ch] = _clip01(sky[ch])
                semantic[r] = sky_id
                continue
            tr = t[r]
            px, py, pz = origin[0] + dx * tr, origin[1] + dy * tr, origin[2] + dz * tr
            # The hit cell: of the four around the inside point, the highest (a wall face or
            # stair riser belongs to the block it bounds, not to the ground in front of it).
            gx = min(max((inside[r, 0] - x0) / res, f32(0.0)), f32(nx - 1.001))
            gy = min(max((inside[r, 1] - y0) / res, f32(0.0)), f32(ny - 1.001))
            ix, iy = np.int32(gx), np.int32(gy)
            best = iy * nx + ix
            for jy in range(2):
                for jx in range(2):
                    if height[iy + jy, ix + jx] > height[best // nx, best % nx]:
                        best = (iy + jy) * nx + ix + jx
            k = classes.ravel()[best]
            cell[r] = best
            semantic[r] = k
            # Normal of the bilinear patch.
            fx, fy = gx - f32(ix), gy - f32(iy)
            h00, h10 = height[iy, ix], height[iy, ix + 1]
            h01, h11 = height[iy + 1, ix], height[iy + 1, ix + 1]
            dhdx = ((f32(1.0) - fy) * (h10 - h00) + fy * (h11 - h01)) / res
            dhdy = ((f32(1.0) - fx) * (h01 - h00) + fx * (h11 - h10)) / res
            nn = math.sqrt(dhdx * dhdx + dhdy * dhdy + f32(1.0))
            nxv, nyv, nzv = f32(-dhdx / nn), f32(-dhdy / nn), f32(1.0 / nn)
            lambert = _clip01(nxv * sun[0] + nyv * sun[1] + nzv * sun[2])
            sh = shade_map.ravel()[best]
            light = ambient * (f32(0.6) + f32(0.4) * sh) + sun_light * lambert * sh

            # Albedo: two colours mixed by noise at three scales; fine detail fades with range.
            u = px + f32(0.7) * pz
            v = py - f32(0.7) * pz
            coarse = _fbm(perms, values, _COARSE, u, v, 0.35, 3)
            medium = _fbm(perms, values, _MEDIUM, u, v, 2.5, 3)
            ff = mat_ff[k]
            fine = _fbm(perms, values, _FINE, u * ff, v * ff, 1.0, 2)
            fade_fine = _clip01(f32(1.5) - tr / f32(6.0))
            fade_med = _clip01(f32(1.5) - tr / f32(25.0))
            mix = mat_w[k, 0] * coarse + mat_w[k, 1] * medium * fade_med
            mix = _clip01(f32(0.5) + f32(0.9) * (mix + mat_w[k, 2] * fine * fade_fine))
            gain = f32(1.0)
            if k == paved:
                jx_ = abs(((px + f32(0.3)) % f32(0.6)) - f32(0.3))
                jy_ = abs(((py + f32(0.3)) % f32(0.6)) - f32(0.3))
                if max(jx_, jy_) > f32(0.285) and tr < 12:
                    gain = f32(0.75)
            elif k == wall:
                if (pz % f32(0.15)) < f32(0.012) and tr < 15:
                    gain = f32(0.7)
            elif k == tree:
                ang = f32(math.atan2(py, px))
                gain = f32(0.8) + f32(0.25) * _fbm(
                    perms, values, _BARK, ang * f32(40.0), pz * f32(1.5), 1.0, 2
                )
            elif k == gravel:
                # Speckle: pebble-sized (~2 cm) light and dark grains, fading out with range.
                g = value_noise_at(perms[_GRAIN_A * MAX_OCTAVES], values[_GRAIN_A * MAX_OCTAVES],
                                 px * f32(45.0), py * f32(45.0))  # fmt: skip
                h = value_noise_at(perms[_GRAIN_B * MAX_OCTAVES], values[_GRAIN_B * MAX_OCTAVES],
                                 px * f32(45.0) + f32(7.7), py * f32(45.0) - f32(3.1))  # fmt: skip
                fade = min(max(f32(1.6) - tr / f32(7.0), f32(0.25)), f32(1.0))
                grain = f32(1.35) if g > 0.35 else (f32(0.6) if g < -0.35 else f32(1.0))
                grain = grain * (f32(1.0) + f32(0.12) * h)
                gain = f32(1.0) + (grain - f32(1.0)) * fade
            elif k == rocks:
                c = abs(_fbm(perms, values, _CRACK, u * f32(3.0), v * f32(3.0), 1.0, 3))
                if c < 0.07:
                    gain = f32(0.55)
            elif k == mud:
                w = _fbm(perms, values, _WET, px, py, 0.7, 2)
                gain = f32(0.85) + f32(0.2) * min(max(w, f32(-1.0)), f32(0.0))
                gain += f32(0.1) if w > 0.15 else f32(0.0)
            elif k == stairs:
                # Risers (steep faces) sit in their own shadow; tread edges are dark lines.
                if nzv < 0.6:
                    gain = f32(0.62)
                elif step_edges.ravel()[best] and tr < 15:
                    gain = f32(0.5)
            for ch in range(3):
                albedo = mat_a[k, ch] * (f32(1.0) - mix) + mat_b[k, ch] * mix
                rgb[r, ch] = albedo * gain * light
            if k == mud:
                # Wet mud: puddles mirror the sky, and the sun glints off them.
                w = _fbm(perms, values, _WET, px, py, 0.7, 2)
                wet = f32(0.35) + f32(0.65) * _clip01(w / f32(0.25))
                dn = math.sqrt(dx * dx + dy * dy + dz * dz)
                ux, uy, uz = f32(dx / dn), f32(dy / dn), f32(dz / dn)
                dot = ux * nxv + uy * nyv + uz * nzv
                two = f32(2.0)
                rx, ry, rz = ux - two * dot * nxv, uy - two * dot * nyv, uz - two * dot * nzv
                glint = f32(_clip01(rx * sun[0] + ry * sun[1] + rz * sun[2]) ** 24)
                _sky(perms, values, ux, uy, -uz, sun, zenith, horizon, sky)
                kk = wet * f32(0.45)
                for ch in range(3):
                    rgb[r, ch] = (
                        rgb[r, ch] * (f32(1.0) - kk)
                        + sky[ch] * f32(0.55) * kk
                        + f32(1.2) * glint * sh
                    )
            # Haze towards the horizon colour with distance.
            dist = tr * f32(math.sqrt(dx * dx + dy * dy + dz * dz))
            fog = f32(1.0) - f32(math.exp(-dist / fog_m))
            for ch in range(3):
                rgb[r, ch] = _clip01(rgb[r, ch] * (f32(1.0) - fog) + horizon[ch] * fog)
    return rgb, semantic, cell
