"""replay --plan: each profile's pure-pursuit plan on the shipped model's maps, read back
from the .rrd with Rerun's own reader.

On the bundled held-out street-kerb run, 2.0-2.6 s: the wheeled robot faces a kerb that
its map masks and the legged one's does not; the far pavement beyond is reachable around
the kerb's end. With the paper's rule (``clear_line = false``) the greedy wheeled arc cuts
across the kerb (the paper's failure mode) and is flagged, while the legged arc walks
over it unflagged. With the default ``clear_line`` no straight line past the kerb is
clear, so the wheeled target stops short of it and no arc is flagged."""

from __future__ import annotations

import re

import pytest
import rerun as rr
from _rrd import rows_per_entity

from catviz.catalog import RECORDINGS_DIR
from catviz.config import ReplayConfig
from catviz.core.assets import CATWORLD_CHECKPOINT, trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.io.recordings import find_recordings
from catviz.profiles import DEFAULT_PROFILES_PATH
from catviz.replay import ModelOptions, PlanView, Sink, run_replay

PROFILES = ("wheeled", "legged")
START_S, END_S = 2.0, 2.65  # frames 20..26 at 10 Hz


def kerb_run():
    runs = [
        p
        for p in find_recordings(RECORDINGS_DIR, allow_test=True)
        if p.name.startswith("street-kerb") and p.name.endswith("_wheeled")
    ]
    assert runs, "the bundled held-out street-kerb run is missing"
    return runs[0]


def log_lines(path) -> list[str]:
    lines = []
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path == "/log" and not chunk.is_static:
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith(":text"):
                    lines += [str(v[0]) for v in batch.column(name).to_pylist() if v]
    return lines


def replay_plans(tmp_path_factory, profiles_file=None):
    # The catworld-only model's maps: the crossings below were read on them (the default,
    # trained with a real street too, draws the kerb's edge differently)
    checkpoint = trained_checkpoint(CATWORLD_CHECKPOINT)
    if checkpoint is None:
        pytest.skip("the shipped model/cat-lite is not trained in this checkout")
    out = tmp_path_factory.mktemp("plan") / "plan.rrd"
    plans = PlanView()
    result = run_replay(
        kerb_run(),
        ReplayConfig(),
        Sink("save", str(out)),
        start_s=START_S,
        end_s=END_S,
        show_progress=False,
        model=ModelOptions(checkpoint, list(PROFILES), profiles_file=profiles_file),
        plans=plans,
    )
    return out, result


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """The paper's rule: every profile's planner with ``clear_line = false``."""
    text = re.sub(
        r"^(\[profiles\.\w+\.planner\])$",
        r"\1\nclear_line = false",
        DEFAULT_PROFILES_PATH.read_text(),
        flags=re.M,
    )
    path = tmp_path_factory.mktemp("profiles") / "paper-rule.toml"
    path.write_text(text)
    return replay_plans(tmp_path_factory, path)


@pytest.fixture(scope="module")
def replayed_clear(tmp_path_factory):
    """The default: ``clear_line = true``."""
    return replay_plans(tmp_path_factory)


def test_every_plan_entity_is_logged_per_frame(replayed):
    out, result = replayed
    n = result.stats.frames_shown
    assert n == 7
    temporal, static = rows_per_entity(out)
    for p in PROFILES:
        for entity in (
            f"/profiles/{p}/plan/arc",
            f"/profiles/{p}/plan/hazard",
            f"/profiles/{p}/plan/target",
            f"/world/plan/{p}/arc",
            f"/world/plan/{p}/target",
        ):
            assert temporal[entity] == n, entity
            assert static[entity] >= 1, f"{entity}: its style is logged once, static"
        for series in ("hazard_share", "hazard_length_m", "target_distance_m"):
            assert temporal[f"/health/plan/{p}/{series}"] >= 1


def test_the_wheeled_arc_over_the_kerb_is_flagged_and_the_legged_arc_is_not(replayed):
    out, result = replayed
    plans = result.plans
    assert plans.planned == {"wheeled": 7, "legged": 7}
    assert plans.crossing.get("wheeled", 0) >= 4
    assert plans.crossing.get("legged", 0) == 0
    lines = log_lines(out)
    assert any("wheeled's arc crosses" in line for line in lines)
    assert not any("legged's arc crosses" in line for line in lines)
    rows = dict(plans.summary())
    assert rows["wheeled: plans (frames with a target / without)"] == "7 / 0"


def test_with_clear_line_the_wheeled_target_stops_short_of_the_kerb(replayed_clear):
    out, result = replayed_clear
    plans = result.plans
    assert plans.planned == {"wheeled": 7, "legged": 7}
    assert plans.crossing.get("wheeled", 0) == 0
    assert plans.crossing.get("legged", 0) == 0
    assert not any("arc crosses" in line for line in log_lines(out))


def test_plan_without_a_model_is_a_clear_error(tmp_path):
    with pytest.raises(CatvizError, match="--plan plans on the model's maps"):
        run_replay(
            kerb_run(),
            ReplayConfig(),
            Sink("save", str(tmp_path / "x.rrd")),
            end_s=0.1,
            show_progress=False,
            plans=PlanView(),
        )
