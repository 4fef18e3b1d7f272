"""VLM-derived traversability vectors: prompt, parser, aggregation, frame sampling,
provenance, and the real transformers loading + generation path on a tiny random
Qwen2-VL (whose garbage answer must be rejected cleanly)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _tiny_vlm import save_tiny_qwen2_vl

from catviz.catalog import RECORDINGS_DIR
from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_DEFINITIONS, TERRAIN_NAMES
from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles
from catviz.vlm.aggregate import aggregate
from catviz.vlm.derive import DeriveConfig, derive_profile, provenance_path, with_vector
from catviz.vlm.frames import sample_frames, sample_positions
from catviz.vlm.parse import parse_answer
from catviz.vlm.prompt import build_prompt, prompt_hash
from tests._cli import catviz

RUNS = [RECORDINGS_DIR / "street-kerb-s3000_wheeled", RECORDINGS_DIR / "forest-trail_legged"]
GOOD = {
    "paved": 1.0,
    "dirt": 0.8,
    "grass": 0.6,
    "gravel": 0.5,
    "mud": 0.2,
    "stairs": 0.0,
    "rocks": 0.1,
    "bushes": 0.1,
    "tree": 0.0,
    "wall": 0.0,
}


def test_prompt_has_every_class_its_definition_and_the_description():
    p = build_prompt("differential", "A small robot for flat ground.")
    assert "A small robot for flat ground." in p and '"differential"' in p
    for name in TERRAIN_NAMES:
        assert f"- {name}: {TERRAIN_DEFINITIONS[name]}" in p
        assert f'"{name}": 0.5' in p  # the answer format lists every class
    assert prompt_hash(p) == prompt_hash(
        build_prompt("differential", "A small robot for flat ground.")
    )


def test_parse_json_anywhere_in_the_text_and_in_a_code_fence():
    text = "Sure! Here you go:\n```json\n" + json.dumps(GOOD) + "\n```\nHope it helps."
    assert parse_answer(text).scores == GOOD


def test_parse_class_score_lines_with_synonyms_and_case():
    text = "\n".join(
        [
            "- Pavement: 1.0",
            "DIRT = 0.8",
            "Lawn: 0.6",
            "gravel: 0.5",
            "Mud - 0.2",
            "Staircase: 0",
            "stones: 0.1",
            "Shrubs: 0.1",
            "Trees: 0",
            "Building: 0",
        ]
    )
    got = parse_answer(text)
    assert got.scores == GOOD
    assert "read 'Pavement' as 'paved'" in got.notes


def test_parse_other_scales_are_mapped_with_a_note():
    tens = parse_answer(json.dumps({k: v * 10 for k, v in GOOD.items()}))
    assert tens.scores == pytest.approx(GOOD) and any("0-10 scale" in n for n in tens.notes)
    pct = parse_answer(json.dumps({k: f"{v * 100:g}%" for k, v in GOOD.items()}))
    assert pct.scores == pytest.approx(GOOD)
    hundred = parse_answer(json.dumps({**{k: v * 100 for k, v in GOOD.items()}}))
    assert hundred.scores == pytest.approx(GOOD) and "0-100 scale" in hundred.notes[-1]


def test_parse_extra_class_is_ignored_with_a_note():
    got = parse_answer(json.dumps({**GOOD, "lava": 0.0}))
    assert got.scores == GOOD and "ignored 'lava': not a terrain class" in got.notes


@pytest.mark.parametrize(
    "answer, message",
    [
        ({k: v for k, v in GOOD.items() if k != "mud"}, "no score for 'mud'"),
        ({**GOOD, "stairs": -0.5}, "'stairs' is negative"),
        ({**GOOD, "rocks": 250}, "'rocks' is 250: on no scale"),
        ({**GOOD, "grass": "lots"}, "'grass' is not a number"),
        ({**GOOD, "grass": "120%"}, "'grass' is 120%: outside 0-100"),
    ],
)
def test_parse_unreadable_scores_name_the_class(answer, message):
    with pytest.raises(CatvizError, match=message):
        parse_answer(json.dumps(answer))


def _lines(**changed: str) -> str:
    """GOOD as ``class: score`` lines, with some lines written otherwise."""
    return "\n".join(changed.get(k, f"{k}: {v}") for k, v in GOOD.items())


@pytest.mark.parametrize(
    "answer, message",
    [
        # one score a little above 1 among fractions: refused, not a 0-10 answer
        (json.dumps({**GOOD, "mud": 1.2}), "'mud' is 1.2: above 1, and the answer does not"),
        (_lines(mud="mud: 1.2"), "'mud' is 1.2: above 1"),
        # a range is not read as its lower (or upper) end
        (_lines(paved="paved: 0.9-1.0"), "'paved' is not a number: '0.9-1.0'"),
        (json.dumps({**GOOD, "paved": "0.9-1.0"}), "'paved' is not a number"),
        (_lines(paved="paved: 0.9 to 1.0"), "'paved' is not a number"),
        # signs and booleans
        (_lines(stairs="stairs: -0.2"), "'stairs' has a sign"),
        (_lines(stairs="stairs: +0.2"), "'stairs' has a sign"),
        (json.dumps({**GOOD, "stairs": True}), "'stairs' is True, not a number"),
        # "stairs-5" is no score of 5 for stairs
        (_lines(stairs="stairs-5"), "no score for 'stairs'"),
    ],
)
def test_parse_refuses_what_it_would_have_misread(answer, message):
    with pytest.raises(CatvizError, match=message):
        parse_answer(answer)


def test_parse_reads_a_whole_answer_on_another_scale_but_not_one_outlier():
    tens = {k: round(v * 10) for k, v in GOOD.items()}
    assert parse_answer(_lines(**{k: f"{k}: {v}" for k, v in tens.items()})).scores == (
        pytest.approx({k: v / 10 for k, v in tens.items()})
    )
    marked = parse_answer(_lines(mud="mud: 2/10", paved="paved: 100%"))
    assert marked.scores["mud"] == pytest.approx(0.2) and marked.scores["paved"] == 1.0
    assert parse_answer(_lines(mud="Mud - 0.2 (when dry)")).scores == GOOD


def test_parse_garbage_and_conflicts_are_errors():
    with pytest.raises(CatvizError, match="neither a JSON object"):
        parse_answer("the robot the terrain assistant")
    with pytest.raises(CatvizError, match="scores 'paved' twice"):
        parse_answer(
            "paved: 1\n"
            + "\n".join(f"{k}: {v}" for k, v in GOOD.items() if k != "paved")
            + "\nasphalt: 0.2"
        )


def test_aggregate_median_spread_and_flag():
    samples = [GOOD, {**GOOD, "mud": 0.9}, {**GOOD, "mud": 0.3}]
    result = aggregate(samples, TERRAIN_NAMES)
    assert result["mud"].median == pytest.approx(0.3)
    assert result["mud"].spread == pytest.approx(0.7) and result["mud"].flagged
    assert result["paved"].spread == 0 and not result["paved"].flagged


def test_frame_positions_are_uniform_and_reproducible():
    counts = [120, 120, 60]
    a = sample_positions(counts, 30, seed=3)
    assert a == sample_positions(counts, 30, seed=3) != sample_positions(counts, 30, seed=4)
    flat = [sum(counts[:r]) + i for r, i in a]
    gaps = np.diff(flat)
    assert gaps.min() >= 9 and gaps.max() <= 11  # one per 300 / 30 = 10 images
    per_run = [sum(r == k for r, _ in a) for k in range(3)]
    assert per_run == [12, 12, 6]  # in proportion to each recording's images


def test_sampled_frames_are_decoded_and_reproducible():
    a, bad = sample_frames(RUNS, 4, seed=0)
    b, _ = sample_frames(RUNS, 4, seed=0)
    assert bad == 0 and len(a) == 4
    assert [f.to_dict() for f in a] == [f.to_dict() for f in b]
    assert {f.recording for f in a} == {p.name for p in RUNS}
    assert a[0].rgb.dtype == np.uint8 and a[0].rgb.ndim == 3


def test_with_vector_replaces_only_that_table():
    text = DEFAULT_PROFILES_PATH.read_text()
    new = with_vector(text, "differential", GOOD)
    assert new.count("[profiles.") == text.count("[profiles.")
    before, after = text.split("[profiles.differential.traversability]")
    assert new.startswith(before) and new.endswith(after.split("[profiles.atv]")[1])


class RecordedAnswers:
    """Answers a test wrote, standing in for a VLM that cannot be downloaded here."""

    commit = None

    def __init__(self, texts: list[str]) -> None:
        self.texts = texts

    def answers(self, prompt, images, samples, seed, max_new_tokens, temperature):
        assert len(images) == 4 and "differential" in prompt
        return self.texts[:samples]


def test_derive_writes_the_vector_and_provenance_atomically(tmp_path):
    out = tmp_path / "derived.toml"
    answers = [
        json.dumps(GOOD),
        json.dumps({**GOOD, "grass": 0.2}),
        "no idea, sorry",
        json.dumps({**GOOD, "grass": 0.4}),
    ]
    result = derive_profile(
        "differential",
        RUNS,
        "recorded",
        DEFAULT_PROFILES_PATH,
        out,
        DeriveConfig(frames=4, samples=4),
        runner=RecordedAnswers(answers),
    )
    assert result["grass"].median == pytest.approx(0.4) and result["grass"].flagged
    derived = load_profiles(out)
    assert derived["differential"].traversability[TERRAIN_NAMES.index("grass")] == pytest.approx(
        0.4
    )
    assert (
        derived["wheeled"].traversability.tolist()
        == load_profiles()["wheeled"].traversability.tolist()
    )
    prov = json.loads(provenance_path(out, "differential").read_text())
    assert prov["samples_read"] == 3 and "neither a JSON object" in prov["answers"][2]["error"]
    assert prov["prompt_sha256"] == prompt_hash(prov["prompt"])
    assert [f["recording"] for f in prov["frames"]].count(RUNS[0].name) == 2
    assert not list(tmp_path.glob(".*"))  # no temp files left


def test_derive_writes_only_into_the_profiles_own_table(tmp_path):
    # The table's header named in a comment above another table: the vector must not
    # land there (it did: the values became root keys of [profiles.wheeled]).
    text = DEFAULT_PROFILES_PATH.read_text().replace(
        "[profiles.wheeled]\n",
        "# see [profiles.differential.traversability] below\n[profiles.wheeled]\n",
        1,
    )
    source = tmp_path / "p.toml"
    source.write_text(text)
    out = tmp_path / "derived.toml"
    derive_profile(
        "differential",
        RUNS,
        "recorded",
        source,
        out,
        DeriveConfig(frames=4, samples=1),
        runner=RecordedAnswers([json.dumps({**GOOD, "grass": 0.3})]),
    )
    derived, before = load_profiles(out), load_profiles(source)
    grass = TERRAIN_NAMES.index("grass")
    assert derived["differential"].traversability[grass] == pytest.approx(0.3)
    for name in ("wheeled", "legged", "atv"):
        assert derived[name].traversability.tolist() == before[name].traversability.tolist()
    # the same table spelled another way: one line, and nothing is written
    (tmp_path / "inline.toml").write_text(
        text.replace(
            "[profiles.differential.traversability]", '[profiles."differential".traversability]'
        )
    )
    with pytest.raises(CatvizError, match=r"no \[profiles.differential.traversability\] line"):
        derive_profile(
            "differential",
            RUNS,
            "recorded",
            tmp_path / "inline.toml",
            tmp_path / "never.toml",
            DeriveConfig(frames=4, samples=1),
            runner=RecordedAnswers([json.dumps(GOOD)]),
        )
    assert not (tmp_path / "never.toml").exists()


def test_tiny_random_qwen2_vl_loads_generates_and_is_rejected_cleanly(tmp_path):
    folder = save_tiny_qwen2_vl(tmp_path / "tiny-qwen2-vl")
    out = tmp_path / "derived.toml"
    with pytest.raises(CatvizError, match=r"no answer of .* could be read .* raw answers"):
        derive_profile(
            "differential",
            RUNS,
            str(folder),
            DEFAULT_PROFILES_PATH,
            out,
            DeriveConfig(frames=2, samples=2, max_new_tokens=8),
        )
    assert not out.exists()  # nothing derived, nothing written over
    prov = json.loads(provenance_path(out, "differential").read_text())
    assert len(prov["answers"]) == 2 and prov["result"] is None
    assert all("error" in a for a in prov["answers"])


def test_cli_show_diff_and_unknown_vlm(tmp_path):
    shown = catviz(
        "profiles", "show", "--diff", "wheeled", "legged", env={"COLUMNS": "120", **_env()}
    )
    assert shown.returncode == 0, shown.stderr
    assert "legged − wheeled" in shown.stdout and "+0.90" in shown.stdout  # stairs
    bad = catviz(
        "profiles",
        "derive",
        "--profile",
        "differential",
        "--recordings",
        RUNS[0],
        "--vlm",
        "nobody/no-such-vlm",
        "--frames",
        "1",
        "--out",
        tmp_path / "d.toml",
        env=_env(),
    )
    assert bad.returncode != 0
    assert "--vlm nobody/no-such-vlm: could not load it" in bad.stderr + bad.stdout
    assert "Traceback" not in bad.stderr


def test_derive_request_refuses_bad_counts_before_any_file_or_model(tmp_path):
    """The request checks its counts when made, naming the flag; run_derive refuses an
    --out that is one of its inputs before the VLM loads."""
    from catviz.vlm.derive import DeriveRequest, run_derive

    with pytest.raises(CatvizError, match="--frames 0: must be between 1 and 64"):
        DeriveRequest(profile="wheeled", recordings=(RUNS[0],), vlm="x", frames=0)
    with pytest.raises(CatvizError, match="--samples 33: must be between 1 and 32"):
        DeriveRequest(profile="wheeled", recordings=(RUNS[0],), vlm="x", samples=33)
    with pytest.raises(CatvizError, match="--recordings"):
        DeriveRequest(profile="wheeled", recordings=(), vlm="x")
    profiles = tmp_path / "p.toml"
    profiles.write_text(DEFAULT_PROFILES_PATH.read_text())
    with pytest.raises(CatvizError, match="--out"):
        run_derive(
            DeriveRequest(
                profile="wheeled",
                recordings=(RUNS[0],),
                vlm="nobody/no-such-vlm",
                profiles_file=profiles,
                out=profiles,
            )
        )


def _env() -> dict:
    import os

    return {**os.environ, "HF_HUB_OFFLINE": "1"}


def test_a_derived_vector_changes_that_profiles_map_in_replay(tmp_path):
    from catviz.cat.inference import CATRunner
    from catviz.config import ReplayConfig
    from catviz.core.assets import trained_checkpoint
    from catviz.replay import ModelOptions, Sink, run_replay

    checkpoint = trained_checkpoint()
    if checkpoint is None:
        pytest.skip("the shipped model/cat-lite is not trained in this checkout")
    out = tmp_path / "derived.toml"
    derive_profile(
        "differential",
        RUNS,
        "recorded",
        DEFAULT_PROFILES_PATH,
        out,
        DeriveConfig(frames=4, samples=1),
        runner=RecordedAnswers([json.dumps({**GOOD, "stairs": 1.0, "grass": 1.0})]),
    )
    rgb = np.full((240, 320, 3), 120, np.uint8)
    depth = np.full((240, 320), 3.0, np.float32)
    runner = CATRunner.from_checkpoint(checkpoint)
    before = runner(rgb, depth, ["differential", "wheeled"]).traversability
    assert runner.model.set_vectors(load_profiles(out)) == list(runner.profiles)
    after = runner(rgb, depth, ["differential", "wheeled"]).traversability
    assert np.abs(after["differential"] - before["differential"]).max() > 1e-3
    np.testing.assert_allclose(after["wheeled"], before["wheeled"], atol=1e-6)
    stats = run_replay(
        RUNS[0],
        ReplayConfig(),
        Sink("save", str(tmp_path / "r.rrd")),
        end_s=0.15,
        show_progress=False,
        model=ModelOptions(checkpoint, ["differential"], profiles_file=out),
    ).stats
    assert stats.frames_shown == 2
