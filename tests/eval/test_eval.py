"""catviz eval / ablate / replay --metrics on real catworld recordings and a NaviTrace
sample written in its schema, with the shipped cat-lite checkpoint."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from _rrd import rows_per_entity

from catviz.cat.inference import CATRunner
from catviz.catalog import RECORDINGS_DIR
from catviz.config import ReplayConfig
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.eval.ablation import (
    AblationBudget,
    AblationRequest,
    run_ablation,
    score_variants,
    variants_named,
)
from catviz.eval.evaluate import DatasetResult, evaluate_navitrace
from catviz.eval.navitrace import trace_mask
from catviz.eval.tables import table3
from catviz.io.sync import FrameSource
from catviz.profiles import get_profile
from catviz.replay import MetricsView, ModelOptions, Sink, run_replay
from catviz.scoring.metrics import path_metrics
from catviz.scoring.positives import route_ahead, to_square
from tests._cli import catviz

WHEELED_RUN = RECORDINGS_DIR / "rocky-passage_wheeled"


def _pose(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = x, y
    return T


def test_route_ahead_starts_at_the_nearest_point_and_stops_at_the_horizon():
    route = np.stack([_pose(0.1 * i, 0.0) for i in range(101)])  # 10 m along x
    ahead = route_ahead(route, _pose(3.02, 0.5), horizon_m=2.0)
    assert ahead is not None
    assert ahead[0, 0, 3] == pytest.approx(3.0)
    assert ahead[-1, 0, 3] == pytest.approx(5.0)
    assert route_ahead(route, _pose(3.0, 4.0), horizon_m=2.0) is None  # never passes near
    assert route_ahead(route, _pose(10.0, 0.0), horizon_m=2.0) is None  # nothing ahead


def test_table3_reports_the_change_on_each_path():
    res = DatasetResult("x", "p", "own")
    for p, wheeled, legged_only in (("wheeled", 0.60, 0.40), ("legged", 0.62, 0.70)):
        res.add("run", f"t3/{p}/wheeled_path", wheeled)
        res.add("run", f"t3/{p}/legged_path", legged_only + 0.05)
        res.add("run", f"t3/{p}/legged_only", legged_only)
    t = table3(res)
    assert t.rows[0][1:] == pytest.approx([0.60, 0.45, 0.40])
    assert t.rows[1][1:] == pytest.approx([0.62, 0.75, 0.70])
    assert "wheeled path 0.600 -> 0.620 (+0.020" in t.notes[1]
    assert "legged-only pixels 0.400 -> 0.700 (+0.300" in t.notes[1]
    assert t.notes[2].startswith("frames of run only: wheeled path 0.600 -> 0.620")


@pytest.fixture(scope="module")
def runner():
    return CATRunner.from_checkpoint(CATWORLD_CHECKPOINT)


def _navitrace_sample(root: Path, n: int = 3) -> list[tuple[np.ndarray, dict]]:
    """n catworld frames as a NaviTrace JSONL index (hub field names, pixel traces)."""
    source = FrameSource(WHEELED_RUN, ReplayConfig(), get_profile("wheeled").mount, every=20)
    rows, out = [], []
    for i, frame in zip(range(n), source, strict=False):
        rgb = frame.rgb
        h, w = rgb.shape[:2]
        assert cv2.imwrite(str(root / f"s{i}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        wheeled = [[w * 0.5, h - 1.0], [w * 0.45, h * 0.6]]
        legged = [[w * 0.5, h - 1.0], [w * 0.7, h * 0.55]]
        row = {
            "sample_id": f"s{i}",
            "image": f"s{i}.png",
            "embodiments": ["Wheeled Robot", "Legged Robot"],
            "ground_truth": {"Wheeled Robot": [wheeled], "Legged Robot": [legged]},
        }
        rows.append(row)
        out.append((rgb, row))
    (root / "index.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return out


def test_navitrace_eval_matches_the_metrics_computed_by_hand(tmp_path, runner):
    samples = _navitrace_sample(tmp_path)
    res = evaluate_navitrace(runner, tmp_path, trace_width_frac=0.05)
    assert res.frames == len(samples)
    n = runner.out_size
    want = []
    for rgb, row in samples:
        h, w = rgb.shape[:2]
        line = np.array(row["ground_truth"]["Wheeled Robot"][0])
        mask = to_square(trace_mask([line], (h, w), 0.05 * w), n)
        maps = runner(rgb, np.full((h, w), np.nan, np.float32), ["wheeled"])
        want.append(path_metrics((maps.traversability["wheeled"] + 1) / 2, mask)["auroc"])
    assert res.averages.means()["t2/cat/auroc"] == pytest.approx(np.mean(want), abs=1e-6)
    assert res.averages.counts()["emb/cat/emb_l"] == len(samples)
    assert res.positives.startswith("NaviTrace")


def test_eval_command_writes_tables_for_recordings_and_navitrace(tmp_path):
    nav = tmp_path / "nav"
    nav.mkdir()
    _navitrace_sample(nav, n=2)
    out = tmp_path / "results"
    proc = catviz(
        "eval",
        str(WHEELED_RUN),
        str(RECORDINGS_DIR / "rocky-passage_legged"),
        "--navitrace",
        str(nav),
        "--every",
        "15",
        # the constant map of one training run, not of all four (trajectory_prior is
        # tested on its own in test_capability.py)
        "--prior",
        str(RECORDINGS_DIR / "stairs-plaza_wheeled"),
        "--out",
        str(out),
        "--no-progress",
    )
    assert proc.returncode == 0, proc.stderr
    for name in (
        "table2",
        "table3_recordings",
        "table3_navitrace",
        "embodiment_recordings",
        "capability_recordings",
        "planned_paths_recordings",
    ):
        for ext in ("md", "csv", "json"):
            assert (out / f"{name}.{ext}").is_file(), name
    t2 = json.loads((out / "table2.json").read_text())
    assert [r[0] for r in t2["rows"]] == [
        "CAT",
        "Semantic prior only (Σ_c Ŝ_r)",
        "Uniform capability (v_r = 1)",
    ]
    assert len(t2["header"]) == 1 + 2 * 4  # two datasets x four metrics
    cat = t2["rows"][0]
    assert all(v is not None and 0.0 <= v <= 1.0 for v in cat[1:])
    metrics = json.loads((out / "metrics.json").read_text())
    rec = metrics["datasets"][0]
    assert rec["name"] == "Held-out split"  # both runs are catviz.catalog.TEST_SPLIT
    assert rec["positives"].startswith("the recording robot's own future trajectory")
    assert set(rec["per_run"]) == {"rocky-passage_wheeled", "rocky-passage_legged"}
    # both runs see the other robot's route on some frames: Table III is defined
    assert rec["frames_per_metric"]["t3/legged/legged_only"] > 0
    assert "**Table II" in proc.stdout and "| CAT |" in proc.stdout
    # catworld ground truth: the capability table and the planned-path AUROC, with the
    # constant map of the --prior training run (written for --prior to reuse)
    assert not (out / "capability_navitrace.md").exists()
    cap = json.loads((out / "capability_recordings.json").read_text())
    assert {r[0] for r in cap["rows"]} == {"all", "rocky-passage_wheeled", "rocky-passage_legged"}
    assert "Constant map (mean training trajectory mask)" in {r[1] for r in cap["rows"]}
    assert rec["frames_per_metric"]["pp/cat/emb_w"] > 0
    assert np.load(out / "constant_map.npy", allow_pickle=False).shape == (224, 224)
    assert "**Embodiment AUROC on paired planned paths" in proc.stdout


def test_eval_errors_are_one_line(tmp_path):
    """What the user sees: one line, exit code 2."""
    proc = catviz("eval", "--out", str(tmp_path))
    err = proc.stderr.strip()
    assert proc.returncode == 2 and "nothing to evaluate" in err and "\n" not in err, err
    for argv, msg in (
        (["eval", str(tmp_path / "nope")], "recording not found"),
        (
            ["eval", str(WHEELED_RUN), "--positives", "vibes", "--out", str(tmp_path)],
            "--positives 'vibes'",
        ),
    ):
        proc = catviz(*argv)
        assert proc.returncode == 2 and msg in proc.stderr, (proc.stdout, proc.stderr)


def test_replay_metrics_logs_series_and_warns_on_low_auroc(tmp_path):
    out = tmp_path / "m.rrd"
    view = MetricsView(min_auroc=1.01)  # every defined frame is "low"
    result = run_replay(
        WHEELED_RUN,
        ReplayConfig(),
        Sink("save", str(out)),
        end_s=0.95,
        every=2,
        show_progress=False,
        model=ModelOptions(CATWORLD_CHECKPOINT, ["wheeled", "legged"]),
        metrics=view,
    )
    shown = result.stats.frames_shown
    temporal, _ = rows_per_entity(out)
    for p in ("wheeled", "legged"):
        n = view.values[p].counts()[f"{p}/auroc"]
        assert n + view.values[p].skipped.get(f"{p}/auroc", 0) == shown
        for m in ("auroc", "auprc", "ext_act_90r", "mean_trav"):
            assert temporal[f"/metrics/path/{p}/{m}"] == n > 0
        assert view.low[p] == n
    assert temporal["/log"] >= view.low["wheeled"] + view.low["legged"]
    rows = dict(view.summary())
    assert rows["wheeled: frames with AUROC < 1.01"] == str(view.low["wheeled"])


def test_replay_metrics_needs_a_checkpoint(tmp_path):
    with pytest.raises(CatvizError, match="--metrics scores the model"):
        run_replay(
            WHEELED_RUN,
            ReplayConfig(),
            Sink("save", str(tmp_path / "x.rrd")),
            show_progress=False,
            metrics=MetricsView(),
        )


def test_ablate_trains_and_scores_a_variant_with_the_shared_budget(tmp_path):
    """One variant, one step on every 20th frame of one scene's two runs: the real
    training and evaluation path on a small input."""
    train = tmp_path / "train"
    train.mkdir()
    for name in ("stairs-plaza_wheeled", "stairs-plaza_legged"):
        (train / name).symlink_to(RECORDINGS_DIR / name)
    out = tmp_path / "abl"
    table = score_variants(
        train,
        out,
        init=CATWORLD_CHECKPOINT,
        labels=None,
        budget=AblationBudget(max_steps=1, every=20, eval_every=15),
        variants=variants_named("shared"),
        test_runs=[WHEELED_RUN, RECORDINGS_DIR / "rocky-passage_legged"],
        progress=False,
        log=lambda s: None,
    )
    assert [r[0] for r in table.rows] == ["Prototype: Shared prototype"]
    auroc, emb_w, emb_l = table.rows[0][1:]
    assert 0.0 <= auroc <= 1.0 and not math.isnan(emb_l) and not math.isnan(emb_w)
    config = json.loads((out / "shared" / "config.json").read_text())
    assert config["cat"]["prototype"] == "shared"
    assert (
        json.loads((out / "table4.json").read_text())["rows"][0][0] == "Prototype: Shared prototype"
    )
    record = json.loads((out / "ablation.json").read_text())
    assert record["init"] == "model/cat-lite"  # no folder of this machine in the results
    with pytest.raises(CatvizError, match="unknown variant"):
        variants_named("shared,bogus")


def test_ablation_request_refuses_bad_flags_and_a_folder_without_held_out_runs(tmp_path):
    """The request checks names and numbers when made; run_ablation checks the folders
    before anything trains: one line each, naming the flag or the folder."""
    with pytest.raises(CatvizError, match="unknown variant"):
        AblationRequest(variants="shared,bogus")
    with pytest.raises(CatvizError, match="--steps 0"):
        AblationRequest(steps=0)
    with pytest.raises(CatvizError, match="--every 0"):
        AblationRequest(every=0)
    empty = tmp_path / "recs"
    empty.mkdir()
    with pytest.raises(CatvizError, match="none of the held-out runs"):
        run_ablation(AblationRequest(recordings=empty, out=tmp_path / "abl"))
    assert not (tmp_path / "abl" / "table4.md").exists()
    with pytest.raises(CatvizError, match="--out"):
        run_ablation(AblationRequest(recordings=empty, out=empty))


def test_gt_positives_score_the_queried_profile_against_its_ground_truth(runner):
    from catviz.core.topics import GT_TRAVERSABLE_PREFIX as GT_TRAVERSABLE
    from catviz.eval.evaluate import evaluate_recordings
    from catviz.profiles import load_profiles

    res = evaluate_recordings(
        runner,
        [WHEELED_RUN],
        load_profiles(),
        positives="gt",
        profile="legged",
        every=40,
        baselines=False,
    )
    assert res.queried == "legged" and res.positives.startswith("catworld")
    want = []
    source = FrameSource(WHEELED_RUN, ReplayConfig(), get_profile("wheeled").mount, every=40)
    for frame in source:
        gt = to_square(frame.ground_truth[GT_TRAVERSABLE + "legged"] > 127, runner.out_size)
        maps = runner(frame.rgb, frame.depth, ["legged"])
        want.append(path_metrics((maps.traversability["legged"] + 1) / 2, gt)["auroc"])
    assert res.frames == len(want) == 3
    assert res.averages.means()["t2/cat/auroc"] == pytest.approx(np.nanmean(want), abs=1e-6)
    assert "t2/semantic_prior/auroc" not in res.averages.values  # --no-baselines


def test_a_bag_of_unknown_robot_needs_robot(tmp_path, runner):
    from catviz.eval.evaluate import evaluate_recordings
    from catviz.profiles import load_profiles
    from tests._flatworld import FlatWorld, write_flat_bag

    bag = tmp_path / "run"
    write_flat_bag(bag, "mcap", n_frames=3, world=FlatWorld(width=64, height=48, fx=50.0))
    with pytest.raises(CatvizError, match="say which with --robot"):
        evaluate_recordings(runner, [bag], load_profiles())
    res = evaluate_recordings(runner, [bag], load_profiles(), robot="wheeled")
    assert res.frames == 3 and res.averages.counts()["t2/cat/auroc"] > 0
    assert any("no paired run" in n for n in res.notes)
    with pytest.raises(CatvizError, match="--robot 'hovercraft'"):
        evaluate_recordings(runner, [bag], load_profiles(), robot="hovercraft")
