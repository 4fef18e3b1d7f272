"""The compiled renderer draws what the vectorised numpy renderer drew.

``data/render_reference.npz`` holds three small views (128x96) rendered by the numpy
renderer of commit e549446, the one that rendered every bundled recording: a street with a
person, the stairs plaza and the mud field; and that renderer's value noise and fbm at
500 points. The compiled renderer
(:mod:`catviz.synth.raycast`) replaced it for speed; training data, the bundled runs and
new renders must stay one world, so the same views must come out the same.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from catviz.synth.renderer import CameraModel, Person, render
from catviz.synth.scenes import build_scene

REFERENCE = Path(__file__).parent / "data" / "render_reference.npz"
CAMERA = CameraModel(width=128, height=96, fx=92.0, fy=92.0, cx=63.5, cy=47.5)
CASES = ("street-kerb", "stairs-plaza", "mud-field")  # layout seed 3000, in file order


@pytest.mark.parametrize("i", range(len(CASES)))
def test_compiled_renderer_matches_the_numpy_renderer_of_the_recordings(i: int) -> None:
    ref = np.load(REFERENCE)
    scene = build_scene(CASES[i], 3000)
    T = ref[f"T_world_cam_{i}"]
    # The street view has a person 3 m ahead of the base (x = 1 m), as the reference.
    persons = (Person(4.0, 0.3, float(scene.height_at(4.0, 0.3))),) if i == 0 else ()
    got = render(scene, CAMERA, T, persons)

    assert np.array_equal(got.semantic, ref[f"semantic_{i}"])
    want = ref[f"depth_{i}"].astype(np.float32)
    assert np.array_equal(np.isnan(got.depth), np.isnan(want))
    hit = ~np.isnan(want)
    # float16 storage: relative rounding 2^-11
    np.testing.assert_allclose(got.depth[hit], want[hit], rtol=1e-3)
    rgb = np.round(got.rgb * 255).astype(np.int16)
    diff = np.abs(rgb - ref[f"rgb_{i}"].astype(np.int16))
    assert diff.max() <= 1
    assert (diff > 0).mean() < 1e-3


def test_compile_renderer_compiles_the_loops_render_runs():
    # The commands compile under a status line; a real render must then find the same
    # compiled loops (the same argument types), not compile a second time.
    from catviz.synth import raycast
    from catviz.synth.renderer import compile_renderer

    compile_renderer()
    before = len(raycast.march.signatures), len(raycast.shade.signatures)
    ref = np.load(REFERENCE)
    render(build_scene(CASES[1], 3000), CAMERA, ref["T_world_cam_1"])
    assert (len(raycast.march.signatures), len(raycast.shade.signatures)) == before == (1, 1)


def test_the_compiled_noise_gives_the_numpy_noise_of_the_recordings():
    # value_noise (scene relief, shading) is one compiled kernel now; the reference file
    # holds what the vectorised numpy value_noise and fbm gave at 500 points.
    from catviz.synth.noise import fbm, value_noise

    ref = np.load(REFERENCE)
    x, y = ref["noise_xy"]
    np.testing.assert_array_equal(value_noise(x, y, 1234), ref["noise_value"])
    np.testing.assert_array_equal(fbm(x, y, 77, 0.35, 4), ref["noise_fbm"])
    grid = value_noise(x[:6].reshape(2, 3), np.float32(1.5), 1234)  # shapes broadcast
    assert grid.shape == (2, 3) and grid.dtype == np.float32
