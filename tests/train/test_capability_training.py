"""What makes training capability-aware: dense masks grown over terrain segments,
perturbed vectors with the labels of every route, the vector override of the decoder,
and the validation's capability gap, each on a constructed case with a known answer."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from catviz.cat.model import CATModel
from catviz.train.dataset import FrameRef, PairedMasks, RecordingData
from catviz.train.densify import densify, segment_mask
from catviz.train.loop import TrainData as _TrainData
from catviz.train.loop import (
    capability_gaps,
    perturbed_vectors,
    plan_batch,
    route_union_masks,
)
from catviz.train.losses import LossConfig, suitability
from tests.train.test_train_loop import VECTORS, tiny_config


def test_segment_mask_takes_whole_segments_the_route_covers_and_nothing_else():
    classes = np.zeros((6, 6), int)
    classes[:, 3:] = 1  # class 1 on the right half
    classes[0, :3] = 2  # a strip of class 2 splits class 0 ...
    classes[1, :] = 2
    classes[0, 0] = 0  # ... leaving a lone class-0 cell not connected below
    seed = np.zeros((6, 6), bool)
    seed[4:, 1:3] = True  # 4 cells of the lower class-0 block
    out = segment_mask(seed, classes, min_cells=3)
    expected = np.zeros((6, 6), bool)
    expected[2:, :3] = True  # the whole lower class-0 block
    assert np.array_equal(out, expected)
    # a route touching class 1 with fewer cells than min_cells does not add it
    seed[5, 3:5] = True
    assert np.array_equal(segment_mask(seed, classes, min_cells=3), expected)
    seed[4, 3] = True  # now 3 cells of class 1
    assert segment_mask(seed, classes, min_cells=3)[:, 3:][2:].all()
    assert not segment_mask(np.zeros_like(seed), classes).any()


def test_densify_works_across_resolutions_and_keeps_the_route():
    sem = torch.zeros(1, 10, 4, 4)
    sem[0, 0, 2:] = 1.0  # paved: bottom half of the 4 x 4 class map
    sem[0, 9, :2] = 1.0  # wall: top half
    route = torch.zeros(1, 16, 16, dtype=torch.bool)
    route[0, 8:, 6:10] = True  # covers 2 x 2 cells of the bottom half
    route[0, 7, 7] = True  # one wall cell: under min_cells, not grown
    dense = densify(route, sem, min_cells=3)
    assert dense[0, 8:].all()  # the whole paved half
    assert dense[0, 7, 7]  # the route itself is always kept
    assert int(dense[0, :8].sum()) == 1


def test_perturbed_vectors_are_seeded_clear_of_the_thresholds_and_optional():
    base = torch.tensor(list(VECTORS.values()))
    same, none = perturbed_vectors(base, 0.0, seed=1, epoch=0, step=0)
    assert torch.equal(same, base) and none == []
    v, chosen = perturbed_vectors(base, 1.0, seed=1, epoch=0, step=3)
    assert chosen == [0, 1, 2]
    assert bool(((v < 0.3) | ((v >= 0.6) & (v <= 1.0))).all())
    again, _ = perturbed_vectors(base, 1.0, seed=1, epoch=0, step=3)
    assert torch.equal(v, again)
    other, _ = perturbed_vectors(base, 1.0, seed=1, epoch=0, step=4)
    assert not torch.equal(v, other)
    # with p = 0.5 some steps perturb some profiles and keep the others' own vectors
    picks = [perturbed_vectors(base, 0.5, 1, 0, s)[1] for s in range(40)]
    assert 0.3 < sum(map(len, picks)) / (3 * 40) < 0.7


def _tiny_model_and_inputs(seed: int):
    """A tiny eval-mode CAT model, 2 frames of F_vis and S, and all 3 profiles' indices."""
    torch.manual_seed(seed)
    model = CATModel(tiny_config()).eval()
    f_vis = torch.randn(2, 2, 2, 16)
    sem = torch.softmax(torch.randn(2, 8, 8, 10), dim=-1)
    return model, f_vis, sem, torch.arange(3)


def test_decoder_reads_an_override_vector_and_the_own_vector_is_the_default():
    model, f_vis, sem, idx = _tiny_model_and_inputs(0)
    own = model(f_vis, sem, idx)
    same = model(f_vis, sem, idx, model.traversability.clone())
    assert torch.equal(own.scores, same.scores)
    flipped = model(f_vis, sem, idx, 1.0 - model.traversability)
    assert not torch.allclose(own.scores, flipped.scores)
    # the override changes the modulation, not which prototype scores it
    assert torch.allclose(
        flipped.modulated[:, 0],
        sem.permute(0, 3, 1, 2) * (1.0 - model.traversability[0])[None, :, None, None],
    )


def _two_route_recording() -> RecordingData:
    """One legged frame: legged crosses mud (left), the paired wheeled route is paved
    (right). Ground truth: legged may go everywhere below, wheeled only on the right."""
    n, s = 1, 8
    sem = torch.zeros(n, 10, s, s)
    sem[:, 4, 4:, :4] = 1.0  # mud lower left
    sem[:, 0, 4:, 4:] = 1.0  # paved lower right
    sem[:, 9, :4] = 1.0  # wall above
    own = torch.zeros(n, s, s, dtype=torch.bool)
    own[:, 5:, 1:3] = True
    other = torch.zeros_like(own)
    other[:, 5:, 5:7] = True
    ground = torch.zeros_like(own)
    ground[:, 4:] = True
    wheeled = ground.clone()
    wheeled[:, :, :4] = False
    return RecordingData(
        name="x_legged",
        path=Path("x_legged"),
        robot="legged",
        frame_index=np.arange(n),
        stamp_ns=np.arange(n),
        f_vis=torch.zeros(n, 2, 2, 16),
        semantic=sem,
        traj=own,
        buffered=own.clone(),
        dense=own.clone(),
        gt_traversable={"legged": ground, "wheeled": wheeled},
        paired={
            "wheeled": PairedMasks(
                "x_wheeled", other, other.clone(), torch.ones(n, dtype=torch.bool)
            )
        },
    )


def test_a_perturbed_profile_learns_every_route_minus_what_its_vector_demotes():
    rec = _two_route_recording()
    union = route_union_masks(rec, 0)
    assert torch.equal(union.traj, rec.traj[0] | rec.paired["wheeled"].traj[0])
    data = _TrainData([rec], [FrameRef(0, 0, 0)], [])
    names = ("wheeled", "legged")
    cfg = LossConfig(traj_positives=64, traj_negatives=64, mask_positives=8, mask_negatives=8)
    no_mud = torch.ones(2, 10)
    no_mud[:, 4] = 0.0  # a vector that cannot cross mud, for both profiles
    suit = suitability(rec.semantic, no_mud)
    own = plan_batch(data, data.train, suit, names, cfg, 0, 0, 1, perturbed=())
    pert = plan_batch(data, data.train, suit, names, cfg, 0, 0, 1, perturbed=(1,))
    cols = lambda pix: set((pix % 8).tolist())  # noqa: E731
    # unperturbed legged: its own mud route, all demoted -> no positives at all
    assert len(own[(1, "traj")].pos_pix) == 0
    # perturbed legged: every route, the mud part demoted, the paved route kept
    assert cols(pert[(1, "traj")].pos_pix) == {5, 6}
    assert {1, 2} <= cols(pert[(1, "traj")].neg_pix)


def test_a_profile_without_recordings_demotes_route_pixels_too_rough_for_it():
    rec = _two_route_recording()
    rough = torch.zeros(1, 8, 8, dtype=torch.bool)
    rough[:, 5:, 6] = True  # column 6 of the paved route: a kerb, say
    own_rough = torch.zeros_like(rough)
    own_rough[:, 5:, 1] = True  # and column 1 of the legged robot's own route
    rec.too_rough = {"differential": rough, "legged": own_rough}
    data = _TrainData([rec], [FrameRef(0, 0, 0)], [])
    names = ("wheeled", "legged", "differential")
    cfg = LossConfig(traj_positives=64, traj_negatives=64, mask_positives=8, mask_negatives=8)
    suit = torch.ones(1, 3, 8, 8)  # every class suits every profile: geometry alone decides
    cols = lambda pix: set((pix % 8).tolist())  # noqa: E731

    def traj(drawn, r: int):
        return drawn[(r, "traj")]

    off = plan_batch(data, data.train, suit, names, cfg, 0, 0, 1)
    on = plan_batch(data, data.train, suit, names, cfg, 0, 0, 1, geometric_demotion=True)
    # the differential borrows both routes: without geometry all of them are positives
    assert cols(traj(off, 2).pos_pix) == {1, 2, 5, 6} and traj(off, 2).demoted == 0
    # with it the kerb column is demoted (a hard negative), the rest stays
    assert cols(traj(on, 2).pos_pix) == {1, 2, 5}
    assert traj(on, 2).demoted == int(rough.sum()) and 6 in cols(traj(on, 2).neg_pix)
    # the legged robot drove its route itself: its own geometry is no news to it
    assert torch.equal(traj(on, 1).pos_pix, traj(off, 1).pos_pix) and traj(on, 1).demoted == 0
    # a perturbed vector learns what its vector says, not the profile's limits
    pert = plan_batch(
        data, data.train, suit, names, cfg, 0, 0, 1, perturbed=(2,), geometric_demotion=True
    )
    assert 6 in cols(traj(pert, 2).pos_pix)


def test_capability_gap_per_region_on_a_known_map():
    rec = _two_route_recording()
    scores = np.zeros((2, 8, 8))
    scores[1, :, :4] = 0.9  # legged high on the mud (legged-only)
    scores[1, :, 4:] = 0.6  # legged on paved (shared)
    scores[0, :, 4:] = 0.5  # wheeled on paved
    gaps = capability_gaps(rec, 0, ("wheeled", "legged"), scores)
    assert gaps["legged_only"] == np.float64(0.9)
    assert abs(gaps["shared"] - 0.1) < 1e-9
    assert capability_gaps(rec, 0, ("wheeled", "atv"), scores) == {}


def test_sparse_head_features_equal_the_full_map_at_the_sampled_pixels():
    model, f_vis, sem, idx = _tiny_model_and_inputs(1)
    full = model(f_vis, sem, idx)
    sparse = model(f_vis, sem, idx, sparse=True)
    assert sparse.scores is None
    size = full.features.shape[-1]
    g = torch.Generator().manual_seed(0)
    b = torch.randint(2, (50,), generator=g)
    r = torch.randint(3, (50,), generator=g)
    pix = torch.randint(size * size, (50,), generator=g)
    pix[:4] = torch.tensor([0, size - 1, size * size - 1, size * (size - 1)])  # corners
    want = full.features[b, r, :, pix // size, pix % size]
    assert torch.allclose(sparse.features.at(b, r, pix), want, atol=1e-6)
    assert torch.allclose(sparse.features.full(), full.features, atol=1e-6)
    assert sparse.features.at(b[:0], r[:0], pix[:0]).shape == (0, model.config.feat_dim)


def test_cosine_learning_rate_decays_to_zero_and_constant_stays():
    from catviz.train.loop import TrainConfig, learning_rate

    cos = TrainConfig(lr=1e-3)
    assert learning_rate(cos, 0, 100) == 1e-3
    assert abs(learning_rate(cos, 50, 100) - 5e-4) < 1e-12
    assert learning_rate(cos, 100, 100) < 1e-12
    assert learning_rate(TrainConfig(lr=1e-3, lr_schedule="constant"), 99, 100) == 1e-3


def test_seed_summary_mean_and_sample_sd():
    from experiments.reproduce import seed_summary, summary_markdown

    per = {0: {"a": 1.0, "b": 0.5}, 1: {"a": 2.0, "b": 0.5}, 2: {"a": 3.0, "b": 0.5}}
    s = seed_summary(per)
    assert s["a"] == {"mean": 2.0, "sd": 1.0} and s["b"] == {"mean": 0.5, "sd": 0.0}
    assert seed_summary({0: {"a": 1.0}})["a"]["sd"] == 0.0
    md = summary_markdown(per, s, {"total": 12.0})
    assert "| a | 1.000 | 2.000 | 3.000 | 2.000 ± 1.000 |" in md


def test_the_uniform_ablation_is_never_trained_on_perturbed_vectors():

    from catviz.train.loop import train
    from tests.train.test_train_loop import tiny_data, tiny_train_config

    def trained(p: float) -> dict[str, torch.Tensor]:
        torch.manual_seed(0)
        model = CATModel(replace(tiny_config(), conditioning="uniform"))
        assert not model.reads_vectors
        out = train(
            model,
            tiny_data(),
            tiny_train_config(epochs=1, perturb_vectors=p),
            None,
            progress=False,
            log=lambda s: None,
        )
        return {k: v.clone() for k, v in out.model.state_dict().items()}

    with_p, without = trained(0.9), trained(0.0)
    assert all(torch.equal(with_p[k], without[k]) for k in without)


def test_a_real_run_labels_every_profile_and_draws_negatives_from_its_sure_background():

    real = replace(_two_route_recording(), robot="car", paired={}, shared_labels=True)
    background = torch.zeros_like(real.traj)
    background[:, :3] = True  # the wall rows: the labeler's sure background
    real.background = background
    # a wheeled catworld run trains too, so "wheeled" has recordings of its own
    catworld = replace(_two_route_recording(), robot="wheeled", paired={})
    data = _TrainData([real, catworld], [FrameRef(0, 0, 0), FrameRef(1, 0, 1)], [])
    names = ("wheeled", "car")
    cfg = LossConfig(traj_positives=32, traj_negatives=64, mask_positives=8, mask_negatives=8)
    suit = torch.ones(2, 2, 8, 8)

    def real_frame(drawn, r: int) -> tuple[torch.Tensor, torch.Tensor]:
        s = drawn[(r, "traj")]
        return s.pos_pix[s.pos_b == 0], s.neg_pix[s.neg_b == 0]

    drawn = plan_batch(data, [data.train[0]], suit[:1], names, cfg, 0, 0, 1)
    for r in range(2):  # wheeled learns from the car's route too
        pos, neg = real_frame(drawn, r)
        assert len(pos) > 0
        assert set((neg // 8).tolist()) <= {0, 1, 2}  # only from the sure background
    # without shared labels the car's frame says nothing to the wheeled profile; without
    # a background every pixel off the positives is a negative (the paper's sampler)
    plain = replace(real, shared_labels=False, background=None)
    data.recordings[0] = plain
    drawn = plan_batch(data, [data.train[0]], suit[:1], names, cfg, 0, 0, 1)
    assert len(real_frame(drawn, 0)[0]) == 0
    assert set((real_frame(drawn, 1)[1] // 8).tolist()) - {0, 1, 2}


def test_catworld_frames_label_a_profile_that_drove_only_real_runs_when_asked():
    # a car drove the real run, a wheeled robot the catworld one: no paired car run
    real = replace(_two_route_recording(), robot="car", paired={}, gt_traversable={})
    catworld = replace(_two_route_recording(), robot="wheeled", paired={})
    data = _TrainData([real, catworld], [FrameRef(0, 0, 0), FrameRef(1, 0, 1)], [])
    assert data.robots == {"car", "wheeled"} and data.catworld_robots == {"wheeled"}
    names = ("wheeled", "car")
    cfg = LossConfig(traj_positives=32, traj_negatives=64, mask_positives=8, mask_negatives=8)
    suit = torch.ones(1, 2, 8, 8)
    suit[0, 1, :, 1] = 0.0  # the car cannot cross column 1 of the wheeled route

    def car_traj(drawn) -> tuple[torch.Tensor, torch.Tensor]:
        s = drawn[(1, "traj")]
        return s.pos_pix, s.neg_pix

    off = plan_batch(data, [data.train[1]], suit, names, cfg, 0, 0, 1)
    assert len(car_traj(off)[0]) == 0  # the car has no label on a catworld frame
    on = plan_batch(
        data, [data.train[1]], suit, names, cfg, 0, 0, 1, catworld_labels_real_robots=True
    )
    pos, neg = car_traj(on)
    assert len(pos) > 0 and set((pos % 8).tolist()) == {2}  # the route minus what it cannot
    assert {1} <= set((neg % 8).tolist())  # ... which it learns as a negative
    # the real frame is unchanged: the wheeled profile still has no label there
    real_only = plan_batch(
        data, [data.train[0]], suit, names, cfg, 0, 0, 1, catworld_labels_real_robots=True
    )
    assert len(real_only[(0, "traj")].pos_pix) == 0
