"""Replay through the CAT model: every model entity for two profiles, one row per frame."""

from __future__ import annotations

import numpy as np
import pytest
from _rrd import rows_per_entity, static_values

from catviz.cat.presets import lite_preset, save_untrained
from catviz.catalog import DEFAULT_DEMO_RECORDING
from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.replay import ModelOptions, Sink, run_replay
from catviz.viz.colormaps import difference_rgb, traversability_rgb
from tests._flatworld import FlatWorld, write_flat_bag

N = 3
MODEL_ENTITIES = [
    "/semantic/classes",
    "/semantic/probabilities",
    "/compare/wheeled_vs_legged",
    *[
        f"/profiles/{p}/{e}"
        for p in ("wheeled", "legged")
        for e in (
            "rgb",
            "modulated",
            "traversability",
            "trajectory/path_visible",
            "trajectory/path_occluded",
        )
    ],
]

GROUND_TRUTH = [
    "/ground_truth/semantic",
    "/ground_truth/traversable/wheeled",
    "/ground_truth/traversable/legged",
]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_untrained(tmp_path_factory.mktemp("ckpt") / "cat-lite", lite_preset())


def test_replay_with_model_logs_every_entity_per_frame(tmp_path, checkpoint):
    """On a bundled catworld recording: the first N frames (10 Hz), two profiles."""
    out = tmp_path / "m.rrd"
    model = ModelOptions(checkpoint, ["wheeled", "legged"])
    stats = run_replay(
        DEFAULT_DEMO_RECORDING,
        ReplayConfig(),
        Sink("save", str(out)),
        end_s=(N - 0.5) / 10,
        show_progress=False,
        model=model,
    ).stats
    assert stats.frames_shown == N
    temporal, static = rows_per_entity(out)
    for entity in MODEL_ENTITIES + GROUND_TRUTH:
        assert temporal[entity] == N, (entity, temporal[entity])
    # once each, not per frame: the annotation context and the map's scale to the image
    assert static["/semantic/classes"] == 2
    # the maps are logged at the model's 224 x 224 with a static scale to the camera image
    w, h = camera_size(DEFAULT_DEMO_RECORDING)
    for entity in (
        "/profiles/wheeled/traversability",
        "/profiles/legged/modulated",
        "/compare/wheeled_vs_legged",
        "/semantic/classes",
    ):
        (scale,) = static_values(out, entity, "Transform3D:scale")[0]
        assert scale == pytest.approx([w / 224, h / 224, 1.0], rel=1e-5), entity


def camera_size(path) -> tuple[int, int]:
    from catviz.io.index import index_recording

    cam = index_recording(path, ReplayConfig()).camera
    return cam.width, cam.height


def test_unknown_profile_is_a_clear_error(tmp_path, checkpoint):
    bag = tmp_path / "run"
    write_flat_bag(bag, "mcap", n_frames=2, world=FlatWorld(width=64, height=48, fx=50.0))
    with pytest.raises(CatvizError, match="--profiles hovercraft: not in checkpoint"):
        run_replay(
            bag,
            ReplayConfig(),
            Sink("save", str(tmp_path / "x.rrd")),
            show_progress=False,
            model=ModelOptions(checkpoint, ["hovercraft"]),
        )


def test_colormaps_are_fixed_blue_traversable_red_obstacle():
    ramp = np.array([[0.0, 0.5, 1.0, 1.7, -3.0]])
    rgb = traversability_rgb(ramp)
    assert rgb[0, 0, 0] > rgb[0, 0, 2]  # 0 → red
    assert rgb[0, 2, 2] > rgb[0, 2, 0]  # 1 → blue
    np.testing.assert_array_equal(rgb[0, 3], rgb[0, 2])  # clipped, not rescaled
    np.testing.assert_array_equal(rgb[0, 4], rgb[0, 0])
    diff = difference_rgb(np.array([[-1.0, 0.0, 1.0]]))
    assert tuple(diff[0, 1]) == (255, 255, 255)  # centred on 0
    assert diff[0, 0, 0] > diff[0, 0, 2] and diff[0, 2, 2] > diff[0, 2, 0]
