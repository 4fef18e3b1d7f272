"""The real-recording pieces: ground/obstacle masks from depth, the within-row AUROC, the
route hold-out, the segmenter's set labels and the log depth scale; on the analytic flat
world, whose geometry is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.terrain import GROUND_SURFACE_IDS, NUM_TERRAIN_CLASSES, OBSTACLE_STRUCTURE_IDS
from catviz.geometry.camera import CameraModel
from catviz.geometry.ground import GroundRule, ground_masks
from catviz.io.holdout import role_filter, route_holdout
from catviz.io.index import index_recording
from catviz.io.sync import FrameSource
from catviz.perception.encoders import EncoderConfig, normalize_depth
from catviz.profiles import get_profile
from catviz.scoring.metrics import within_row_auroc
from catviz.train.pretrain import GROUND_SET, IGNORE, OBSTACLE_SET, head_loss, set_label_loss
from tests._flatworld import FlatWorld, write_flat_bag


def test_within_row_auroc_is_each_rows_auroc_averaged_and_a_row_prior_scores_half():
    from sklearn.metrics import roc_auc_score  # a second to import: only here

    rng = np.random.default_rng(0)
    scores = rng.random((6, 40))
    pos = rng.random((6, 40)) < 0.4
    neg = ~pos & (rng.random((6, 40)) < 0.7)
    pos[5, :] = False  # a row without positives does not count
    value, rows = within_row_auroc(scores, pos, neg, min_pixels=1)
    expected = [
        roc_auc_score(pos[r][pos[r] | neg[r]], scores[r][pos[r] | neg[r]]) for r in range(5)
    ]
    assert rows == 5 and value == pytest.approx(np.mean(expected))
    # a map that knows only the row (ground low in the image) cancels out: 0.5 exactly
    row_prior = np.repeat(np.linspace(0, 1, 6)[:, None], 40, axis=1)
    assert within_row_auroc(row_prior, pos, neg, min_pixels=1) == (0.5, 5)
    assert math.isnan(within_row_auroc(scores, pos, neg, min_pixels=100)[0])


def test_ground_masks_find_the_floor_and_the_wall_above_it():
    w = FlatWorld()  # camera 0.5 m above the floor, looking level
    cam = CameraModel(w.K, np.zeros(5), w.width, w.height, "plumb_bob", "cam")
    cy, fy = w.height / 2, w.fx
    v = np.arange(w.height, dtype=np.float32)[:, None]
    with np.errstate(divide="ignore"):
        floor = np.where(v > cy, fy * w.camera_height_m / (v - cy), np.nan)
    depth = np.broadcast_to(floor, (w.height, w.width)).astype(np.float32).copy()
    depth[:, : w.width // 2] = np.fmin(depth[:, : w.width // 2], 4.0)  # a wall 4 m ahead
    masks = ground_masks(cam, depth, w.T_base_cam)
    # the fit's band narrows, so the wall's foot does not tilt the floor
    assert masks.plane == pytest.approx((0.0, 0.0, 0.0), abs=5e-3)
    right = np.s_[:, w.width // 2 :]
    assert (masks.ground[right] == np.isfinite(depth[right])).all()
    assert not masks.obstacle[right].any()
    # the wall is 0.6 m above the floor from row cy - fy * (0.6 - 0.5) / 4 up; its lowest
    # 0.25 m (down to the foot, row cy + fy * 0.5 / 4) and the floor before it are ground
    top = cy - fy * 0.1 / 4.0
    assert (masks.obstacle[:, 0] == (v[:, 0] <= top)).all()
    ground_from = cy + fy * (0.5 - 0.25) / 4.0
    assert masks.ground[int(ground_from) + 1 :, 0].all()
    assert not masks.ground[: int(ground_from) - 1, 0].any()
    with pytest.raises(CatvizError, match="above ground_band_m"):
        GroundRule(ground_band_m=0.5, obstacle_min_m=0.4)


def test_route_holdout_keeps_the_end_of_the_route_and_a_gap_before_it(tmp_path):
    bag = tmp_path / "street"
    write_flat_bag(bag, n_frames=100, world=FlatWorld(width=64, height=48, fx=50.0))
    index = index_recording(bag, ReplayConfig())
    split = route_holdout(index, fraction=0.25, gap_m=2.0)
    # 1 m/s for the 10 s of images (the poses run 8 s longer: not part of the route)
    assert split.route_m == pytest.approx(9.9, abs=0.15)
    assert split.heldout_m == pytest.approx(0.25 * split.route_m, abs=0.15)
    roles = [
        split.role(f.stamp_ns, f.T_world_base)
        for f in FrameSource(bag, ReplayConfig(), get_profile("wheeled").mount)
    ]
    assert roles.count("heldout") == pytest.approx(25, abs=2)
    assert roles.count("gap") == pytest.approx(20, abs=2)  # 2 m before it at 1 m/s, 10 Hz
    first_held = roles.index("heldout")
    assert set(roles[first_held:]) == {"heldout"} and set(roles[: first_held - 21]) == {"train"}
    keep = role_filter(split, "train")
    assert keep.tag == "-train-h25-g2"
    with pytest.raises(CatvizError, match="must be in"):
        route_holdout(index, fraction=1.0)


def test_set_labels_accept_any_class_of_their_set():
    logits = torch.full((1, NUM_TERRAIN_CLASSES, 1, 2), -10.0)
    logits[0, GROUND_SURFACE_IDS[-1], 0, 0] = 10.0  # a ground surface (mud)...
    logits[0, GROUND_SURFACE_IDS[0], 0, 1] = 10.0  # ...and paved: both right for "ground"
    sem = torch.full((1, 1, 2), GROUND_SET)
    assert set_label_loss(logits, sem) < 1e-6
    wrong = torch.full((1, 1, 2), OBSTACLE_SET)
    assert set_label_loss(logits, wrong) > 15
    logits[0, OBSTACLE_STRUCTURE_IDS[0], 0, 1] = 20.0
    # one pixel is a structure now (loss ~0), the other still mud (20 - log 3: three
    # structures at -10 against mud at 10)
    assert float(set_label_loss(logits, wrong)) == pytest.approx((20 - math.log(3)) / 2, abs=1e-3)
    # only set labels and ignored pixels: the class cross-entropy adds nothing (no NaN)
    only_sets = torch.tensor([[[GROUND_SET, IGNORE]]])
    assert torch.isfinite(head_loss(logits, only_sets, torch.ones(NUM_TERRAIN_CLASSES)))


def test_log_depth_scale_resolves_near_and_far_where_linear_saturates():
    d = np.array([[0.5, 1.0, 10.0, 80.0, np.nan]], np.float32)
    log = normalize_depth(d, 0.5, 80.0, "log")
    assert log[0, :4].tolist() == pytest.approx(
        [0.0, math.log(2) / math.log(160), math.log(20) / math.log(160), 1.0], abs=1e-6
    )
    assert log[0, 4] == 0.0  # invalid stays black
    lin = normalize_depth(d, 0.0, 10.0)
    assert lin[0, 2] == lin[0, 3] == 1.0  # 10 m and 80 m look the same
    with pytest.raises(CatvizError, match="depth_min_m > 0"):
        EncoderConfig(depth_scale="log", depth_min_m=0.0)
    with pytest.raises(CatvizError, match="depth_scale 'cubic'"):
        EncoderConfig(depth_scale="cubic")  # type: ignore[arg-type]


def test_eval_real_scores_the_held_out_end_beside_its_baselines(tmp_path):
    import json

    from catviz.core.assets import CATWORLD_CHECKPOINT
    from tests._cli import catviz

    bag = tmp_path / "street"
    # a car's camera height: the wall stands 0.6 m above the floor in rows that also see
    # the floor beside it
    world = FlatWorld(width=96, height=64, fx=75.0, wall_distance_m=4.0, camera_height_m=1.65)
    write_flat_bag(bag, n_frames=40, world=world)
    out = tmp_path / "results"
    proc = catviz(
        "eval",
        "--real",
        str(bag),
        "--real-robot",
        "wheeled",
        "--hold-out-gap",
        "0.5",
        "--checkpoint",
        str(CATWORLD_CHECKPOINT),
        "--baseline-checkpoint",
        str(CATWORLD_CHECKPOINT),
        "--out",
        str(out),
        "--no-progress",
    )
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "real.json").read_text())
    assert res["frames"] == pytest.approx(10, abs=1) and res["train_frames"] >= 20
    maps = res["maps"]
    assert {"CAT wheeled", "catworld-only wheeled", "position prior"} <= set(maps)
    for m in maps.values():
        assert 0.0 <= m["means"]["within_row_auroc"] <= 1.0
    # the wall stands nearer than the floor in every row it shares with it: depth ranks
    # each row perfectly; the static world's ground mask is the same in every frame, so
    # the training frames' mean (the prior) does too
    assert maps["log depth (the labels' own source)"]["means"]["within_row_auroc"] == 1.0
    assert maps["position prior"]["means"]["within_row_auroc"] == 1.0
    assert "Within-row AUROC" in proc.stdout and "segmenter vs depth geometry" in proc.stdout
    assert (out / "real.md").is_file() and (out / "real_segmenter.csv").is_file()
    # wheeled and legged both scored: where their maps differ, per region
    assert set(res["difference"]["means"]) == {"route", "ground_off_route", "obstacle"}
    assert (out / "real_difference.md").is_file()


def test_differences_are_region_means_and_a_region_without_pixels_is_left_out():
    from types import SimpleNamespace

    from catviz.eval.real import add_differences
    from catviz.scoring.metrics import FrameAverages

    ground = np.zeros((4, 4), bool)
    ground[2:] = True
    obstacle = ~ground
    route = np.zeros((4, 4), bool)
    route[3, 1:3] = True
    diff = np.where(route, 0.5, np.where(ground, 0.1, -0.2)).astype(np.float32)
    avg = FrameAverages()
    add_differences(avg, diff, SimpleNamespace(ground=ground, obstacle=obstacle), route)
    add_differences(avg, diff, SimpleNamespace(ground=ground, obstacle=obstacle), None)
    m, c = avg.means(), avg.counts()
    assert m["route"] == pytest.approx(0.5) and c["route"] == 1  # no path: left out
    assert m["obstacle"] == pytest.approx(-0.2)
    # off the route: 6 pixels of 0.1 in the first frame, all 8 ground pixels in the second
    assert m["ground_off_route"] == pytest.approx((0.1 + (6 * 0.1 + 2 * 0.5) / 8) / 2)


def test_the_real_recipe_reads_log_depth_and_trains_the_cars_profile_on_its_route(tmp_path):
    """``reproduce --real BAG``: the untrained model reads depth on a log scale and the
    run takes the real bag with the recipe's defaults (own labels, sure background);
    without --real nothing changes."""
    from catviz.train.settings import REAL_CATWORLD_LABELS, REAL_NEGATIVES, REAL_SHARED_LABELS
    from experiments.reproduce import REAL_DEPTH_RANGE_M, parser, v2_preset, v2_run_config

    splits = {s: tmp_path / s for s in ("train", "val", "test")}

    def recipe(*argv: str):
        args = parser().parse_args([*argv, "--work", str(tmp_path)])
        run = v2_run_config(
            args, splits, seed=0, out=tmp_path / "o", init=tmp_path / "i",
            run_dir=tmp_path / "r", pretrain=True, cat_overrides={},
        )  # fmt: skip
        return v2_preset(args).encoder, run

    enc, cfg = recipe("--real", str(tmp_path / "street"))
    assert (enc.depth_scale, enc.depth_min_m, enc.depth_max_m) == ("log", *REAL_DEPTH_RANGE_M)
    assert cfg.real is not None and cfg.real.robot == "car" and cfg.labels == tmp_path / "labels"
    assert (cfg.real.negatives, cfg.real.shared_labels) == (REAL_NEGATIVES, REAL_SHARED_LABELS)
    assert cfg.train_config.catworld_labels_real_robots == REAL_CATWORLD_LABELS
    _, cfg = recipe("--real", str(tmp_path / "street"), "--no-real-catworld-labels")
    assert not cfg.train_config.catworld_labels_real_robots
    enc, cfg = recipe("--real-catworld-labels")  # nothing real: nothing to label
    assert enc.depth_scale == "linear" and cfg.real is None
    assert not cfg.train_config.catworld_labels_real_robots
    # geometric demotion: on by default, --no-geometric-demotion for class demotion alone
    assert cfg.train_config.geometric_demotion
    _, cfg = recipe("--no-geometric-demotion")
    assert not cfg.train_config.geometric_demotion
