"""Ground-truth regions, the capability table (ΔT and its decomposition) and the
constant-map baseline, on constructed cases with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from catviz.cat.model import CATModel, CATOutput
from catviz.catalog import RECORDINGS_DIR
from catviz.core.errors import CatvizError
from catviz.core.topics import GT_TRAVERSABLE_PREFIX as GT_TRAVERSABLE
from catviz.eval.capability import (
    ConstantMap,
    DecoderCapture,
    capability_metrics,
    capability_ratio,
    decompose,
    decompose_output,
    ground_truth_pair,
    load_constant_map,
    region_masks,
    save_constant_map,
    trajectory_prior,
)
from catviz.eval.evaluate import DatasetResult
from catviz.eval.tables import capability_table, planned_path_table
from catviz.profiles import load_profiles

# 2 x 4 frame: legged-only (0,0) (1,0); wheeled-only (0,3); shared (0,1) (0,2) (1,1);
# neither (1,2) (1,3)
LEGGED = np.array([[1, 1, 1, 0], [1, 1, 0, 0]], bool)
WHEELED = np.array([[0, 1, 1, 1], [0, 1, 0, 0]], bool)
T_LEGGED = np.array([[0.9, 0.8, 0.6, 0.2], [0.7, 0.5, 0.1, 0.3]])
T_WHEELED = np.array([[0.1, 0.6, 0.6, 0.8], [0.3, 0.5, 0.3, 0.1]])
# ΔT = [[0.8, 0.2, 0.0, -0.6], [0.4, 0.0, -0.2, 0.2]]
WANT = {
    "legged_only": (0.8 + 0.4) / 2,
    "wheeled_only": -0.6,
    "shared": (0.2 + 0 + 0) / 3,
    "neither": (-0.2 + 0.2) / 2,
}


def test_regions_partition_the_frame():
    r = region_masks(LEGGED, WHEELED)
    assert sum(m.astype(int) for m in r.values()).tolist() == [[1] * 4, [1] * 4]
    assert np.argwhere(r["legged_only"]).tolist() == [[0, 0], [1, 0]]
    assert np.argwhere(r["wheeled_only"]).tolist() == [[0, 3]]
    assert np.argwhere(r["shared"]).tolist() == [[0, 1], [0, 2], [1, 1]]
    assert np.argwhere(r["neither"]).tolist() == [[1, 2], [1, 3]]


def test_ground_truth_pair_squashes_both_masks_or_none():
    img = np.zeros((6, 8), np.uint8)
    img[3:, :4] = 255
    gt = {GT_TRAVERSABLE + "legged": img, GT_TRAVERSABLE + "wheeled": 255 - img}
    pair = ground_truth_pair(gt, 4)
    assert pair is not None and pair["legged"].shape == (4, 4)
    assert pair["legged"][3, 0] and not pair["legged"][0, 0]
    assert np.array_equal(pair["wheeled"], ~pair["legged"])
    assert ground_truth_pair({GT_TRAVERSABLE + "legged": img}, 4) is None


def test_capability_metrics_and_ratio_by_hand():
    maps = {
        "cat": {"legged": T_LEGGED, "wheeled": T_WHEELED},
        "constant_map": {"legged": T_LEGGED, "wheeled": T_LEGGED},
    }
    m = capability_metrics(maps, region_masks(LEGGED, WHEELED))
    for region, want in WANT.items():
        assert m[f"cap/cat/{region}"] == pytest.approx(want)
        assert m[f"cap/constant_map/{region}"] == 0.0
    assert [m[f"cap/share/{r}"] for r in WANT] == [2 / 8, 1 / 8, 3 / 8, 2 / 8]
    assert capability_ratio(m, "cat") == pytest.approx(0.6 / (0.2 / 3))  # 9
    assert math.isnan(capability_ratio(m, "constant_map"))  # 0 / 0
    empty = capability_metrics(maps, region_masks(LEGGED, LEGGED))
    assert math.isnan(empty["cap/cat/legged_only"])  # no legged-only pixel


def test_capability_table_pooled_and_per_recording_rows():
    res = DatasetResult("held-out", "p", "own")
    regions = region_masks(LEGGED, WHEELED)
    for run, scale in (("a", 1.0), ("b", 0.5)):
        maps = {
            "cat": {"legged": T_LEGGED * scale, "wheeled": T_WHEELED * scale},
            "uniform_capability": {"legged": T_LEGGED, "wheeled": T_LEGGED},
        }
        for k, v in capability_metrics(maps, regions).items():
            res.add(run, k, v)
    t = capability_table(res)
    by = {(r[0], r[1]): r[2:] for r in t.rows}
    assert by[("all", "CAT")] == pytest.approx(
        [0.75 * WANT[r] for r in WANT] + [9.0]
    )  # the mean of scale 1 and 0.5
    assert by[("a", "CAT")] == pytest.approx([WANT[r] for r in WANT] + [9.0])
    assert by[("b", "CAT")][0] == pytest.approx(0.3)
    uniform = by[("all", "Uniform capability (v_r = 1)")]
    assert uniform[:4] == [0.0] * 4 and math.isnan(uniform[4])
    assert "2 frames with both profiles' ground truth" in t.notes[0]
    assert "legged-only 25.0 %" in t.notes[4]
    assert "| all | CAT | 0.450 |" in t.markdown()
    assert t.csv().splitlines()[0].startswith("Frames,Method,ΔT legged-only")


# ----------------------------------------------------------------------------- decomposition


def _tiny_model(**kw) -> CATModel:
    from catviz.cat.model import CATConfig

    cfg = CATConfig(
        enc_dim=8,
        fused_dim=8,
        feat_dim=4,
        grid=1,
        decoder_channels=(8, 8, 4, 4),
        spade_hidden=4,
        **kw,
    ).with_profiles(load_profiles())
    return CATModel(cfg).eval()


def _inputs(model: CATModel, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    c = model.config
    f_vis = torch.randn(1, c.grid, c.grid, 2 * c.enc_dim, generator=g)
    s = torch.softmax(
        3 * torch.randn(1, c.out_size, c.out_size, c.num_classes, generator=g), dim=-1
    )
    return f_vis, s


def test_decomposition_on_hand_set_features_and_prototypes():
    """u_l = e0, u_w = e1 at every pixel; z_l = e0, z_w = (e0 + e1) / √2."""
    model = _tiny_model()
    n, d = 3, model.config.feat_dim
    e = torch.eye(d)
    idx = model.profile_index(["wheeled", "atv", "legged"])  # order and extras do not matter
    u = torch.zeros(1, 3, d, n, n)
    u[0, 0] = e[1][:, None, None]
    u[0, 1] = e[2][:, None, None]
    u[0, 2] = e[0][:, None, None]
    with torch.no_grad():
        model.prototypes[model.profile_index(["legged"])[0], 0] = e[0]
        model.prototypes[model.profile_index(["wheeled"])[0], 0] = (e[0] + e[1]) / math.sqrt(2)
    out = CATOutput(modulated=torch.zeros(1), features=u, scores=model.score(u, idx))
    dec = decompose_output(model, idx, out)
    h = (1 + 1 / math.sqrt(2)) / 2  # (z_wᵀ u + 1) / 2 with z_wᵀ u = 1 / √2
    want = {"cat": (1.0, h), "vector_only": (h, h), "prototype_only": (0.5, h)}
    for variant, (t_l, t_w) in want.items():
        np.testing.assert_allclose(dec.maps[variant]["legged"], t_l, atol=1e-6)
        np.testing.assert_allclose(dec.maps[variant]["wheeled"], t_w, atol=1e-6)
    np.testing.assert_allclose(dec.u_cos_distance, 1.0, atol=1e-6)  # e0 ⟂ e1


def _delta(dec, variant: str) -> np.ndarray:
    return dec.maps[variant]["legged"] - dec.maps[variant]["wheeled"]


def test_holding_a_factor_fixed_removes_exactly_its_share():
    model = _tiny_model()
    f_vis, s = _inputs(model)
    li, wi = (int(i) for i in model.profile_index(["legged", "wheeled"]))
    with DecoderCapture(model) as cap, torch.no_grad():
        full = model(f_vis, s, model.profile_index(["legged", "wheeled"])).scores
    dec = cap.decomposition()
    np.testing.assert_allclose(dec.maps["cat"]["legged"], (full[0, 0].numpy() + 1) / 2, atol=1e-6)
    assert np.abs(_delta(dec, "vector_only")).max() > 1e-4  # the two vectors differ
    assert np.abs(_delta(dec, "prototype_only")).max() > 1e-4  # the two prototypes differ

    same_z = _tiny_model()
    with torch.no_grad():
        same_z.prototypes[li] = same_z.prototypes[wi]
    with DecoderCapture(same_z) as cap, torch.no_grad():
        same_z(f_vis, s, same_z.profile_index(["legged", "wheeled"]))
    dz = cap.decomposition()
    assert np.abs(_delta(dz, "prototype_only")).max() == 0.0
    np.testing.assert_allclose(_delta(dz, "vector_only"), _delta(dz, "cat"), atol=1e-6)

    same_v = _tiny_model()
    with torch.no_grad():
        same_v.traversability[li] = same_v.traversability[wi]
    with DecoderCapture(same_v) as cap, torch.no_grad():
        same_v(f_vis, s, same_v.profile_index(["legged", "wheeled"]))
    dv = cap.decomposition()
    assert np.abs(_delta(dv, "vector_only")).max() < 1e-6
    np.testing.assert_allclose(_delta(dv, "prototype_only"), _delta(dv, "cat"), atol=1e-6)
    assert np.abs(dv.u_cos_distance).max() < 1e-5


def test_shared_prototype_has_no_prototype_share_and_capture_checks_its_pass():
    model = _tiny_model(prototype="shared")
    f_vis, s = _inputs(model, seed=1)
    with DecoderCapture(model) as cap, torch.no_grad():
        model(f_vis, s, model.profile_index(["legged", "wheeled", "atv"]))
    assert np.abs(_delta(cap.decomposition(), "prototype_only")).max() == 0.0
    assert not model._forward_hooks  # removed on exit
    with DecoderCapture(model) as cap:
        pass
    with pytest.raises(CatvizError, match="expected one CAT decoder pass"):
        cap.decomposition()
    with DecoderCapture(model) as cap, torch.no_grad():
        model(f_vis, s, model.profile_index(["wheeled"]))
    with pytest.raises(CatvizError, match="both legged and wheeled"):
        cap.decomposition()


def test_decompose_through_the_runner_gives_the_runner_maps():
    from catviz.cat.inference import CATRunner
    from catviz.core.assets import CATWORLD_CHECKPOINT

    runner = CATRunner.from_checkpoint(CATWORLD_CHECKPOINT)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 8.0, (48, 64)).astype(np.float32)
    dec = decompose(runner, rgb, depth)
    maps = runner(rgb, depth, ["wheeled", "legged"])
    for p in ("wheeled", "legged"):
        np.testing.assert_allclose(dec.maps["cat"][p], (maps.traversability[p] + 1) / 2, atol=1e-5)


# ----------------------------------------------------------------------------- constant map


def test_constant_map_from_training_trajectories_and_from_an_array(tmp_path):
    profiles = load_profiles()
    cmap = trajectory_prior([RECORDINGS_DIR / "stairs-plaza_wheeled"], profiles, 32, every=40)
    assert cmap.values.shape == (32, 32)
    assert cmap.values.min() >= 0.0 and cmap.values.max() <= 1.0
    assert cmap.values[-4:, 12:20].mean() > cmap.values[:4].mean()  # bottom centre, not sky
    assert "3 frames" in cmap.source and "stairs-plaza_wheeled" in cmap.source
    save_constant_map(ConstantMap(np.arange(16.0).reshape(4, 4), "x"), tmp_path / "c.npy")
    back = load_constant_map(tmp_path / "c.npy", 2, profiles)
    np.testing.assert_allclose(back.values, [[2.5, 4.5], [10.5, 12.5]])  # area means
    (tmp_path / "bad.npy").write_bytes(b"not numpy")
    with pytest.raises(CatvizError, match="cannot read it"):
        load_constant_map(tmp_path / "bad.npy", 4, profiles)
    with pytest.raises(CatvizError, match="not found"):
        load_constant_map(tmp_path / "nope", 4, profiles)


def test_evaluate_reports_capability_and_planned_paths_on_catworld():
    from catviz.cat.inference import CATRunner
    from catviz.core.assets import CATWORLD_CHECKPOINT
    from catviz.eval.evaluate import evaluate_recordings

    runner = CATRunner.from_checkpoint(CATWORLD_CHECKPOINT)
    n = runner.out_size
    prior = ConstantMap(np.linspace(0, 1, n * n).reshape(n, n), "a ramp")
    res = evaluate_recordings(
        runner,
        [RECORDINGS_DIR / "rocky-passage_legged"],
        load_profiles(),
        every=40,
        baselines=False,
        constant_map=prior,
    )
    means, counts = res.averages.means(), res.averages.counts()
    assert counts["cap/cat/shared"] == res.frames == 3
    for r in WANT:  # one map for both profiles: no difference anywhere
        v = means[f"cap/constant_map/{r}"]
        assert math.isnan(v) or v == 0.0
    planned = counts["pp/exclusive_share/legged"]
    assert (
        planned + sum(v for k, v in res.skipped_frames.items() if k.startswith("planned paths"))
        == res.frames
    )
    if counts["pp/constant_map/emb_mean"]:  # a profile-blind map: exactly 0.5
        assert means["pp/constant_map/emb_mean"] == pytest.approx(0.5)
    assert "constant map: a ramp" in res.notes
    cap = capability_table(res)
    assert [r[1] for r in cap.rows if r[0] == "all"] == [
        "CAT",
        "CAT, prototype fixed (z_wheeled): vector only",
        "CAT, vector fixed (v_wheeled): prototype only",
        "Constant map (mean training trajectory mask)",
        "Ground-truth masks as maps (oracle)",
    ]
    # the oracle: exactly 1 on legged-only ground, 0 on shared ground
    assert means["cap/ground_truth/legged_only"] == 1.0
    assert means["cap/ground_truth/shared"] == 0.0
    pp = planned_path_table(res)
    assert pp.header[1:4] == [
        "Emb-W ↑ (own routes)",
        "Emb-L ↑ (own routes)",
        "(Emb-W + Emb-L) / 2 ↑ (own routes)",
    ]
    assert f"{planned} frames with planned paths" in pp.notes[0]
