"""Property tests of every parser of outside input: the config file, a profiles file, a
checkpoint's config.json and a VLM's answer. Whatever the input, the result is a valid
object (its numbers finite and in range) or one CatvizError (one line); never another
exception. Modest example counts and no deadline: the suite stays fast and steady on a
busy machine."""

from __future__ import annotations

import copy
import json
import math
import sys
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from catviz.config import RANGES, ReplayConfig, config_problems, load_config
from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import DEFAULT_PROFILES_PATH, profiles_from_toml
from catviz.vlm.parse import parse_answer

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
# What JSON and TOML can hold, with the numbers that break naive checks.
SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([1e300, -1e300, 0.0, -0.0, 1e-320, 16384, 16385, 0, -1, 1])
    | st.text(max_size=12)
    | st.sampled_from(["0.5", "1e300", "nan", "true", "x/../../victim", "", "spade"])
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=8,
)


def _paths(obj, prefix=()):
    """Every (path, value) of a nested dict/list."""
    yield prefix, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _mutated(base, data) -> object:
    """``base`` with one to three of its values (at any depth) replaced, removed, or a
    key added: inputs one edit away from valid, where parsers trip."""
    doc = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(doc)]
        path = data.draw(st.sampled_from(paths))
        value = data.draw(VALUES)
        if not path:
            doc = value
            continue
        *head, last = path
        parent = doc
        for k in head:
            parent = parent[k]
        action = data.draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "remove" and isinstance(parent, dict):
            parent.pop(last, None)
        elif action == "add" and isinstance(parent, dict):
            parent[data.draw(st.text(max_size=8))] = value
        else:
            parent[last] = value
    return doc


def _finite_numbers(obj) -> bool:
    return all(
        math.isfinite(v) for _, v in _paths(obj) if isinstance(v, float) and not isinstance(v, bool)
    )


# ----------------------------------------------------------------------------- config


@SETTINGS
@given(st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_any_config_file_bytes_load_or_are_one_catviz_error(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_bytes(raw)
    try:
        cfg = load_config(path)
    except CatvizError as exc:
        assert "\n" not in str(exc)
        return
    assert config_problems(cfg) == []


@SETTINGS
@given(st.data())
def test_any_config_table_loads_or_is_one_catviz_error(tmp_path_factory, data):
    from catviz.config import _apply, validate_config

    base = {
        "topics": {"rgb": "/c", "pose": "tf"},
        "sync": {"depth_tolerance_s": 0.05, "max_image_pixels": 1000},
        "trajectory": {"horizon_s": 4.0, "horizon_m": 10.0, "past_s": 10.0},
        "viz": {"jpeg_quality": 85, "points": True},
        "profile": "wheeled",
    }
    table = _mutated(base, data)
    try:
        if not isinstance(table, dict):
            raise CatvizError("not a table")
        cfg = validate_config(_apply_safely(_apply, table))
    except CatvizError as exc:
        assert "\n" not in str(exc)
        return
    assert config_problems(cfg) == []
    for key, (low, high, _) in RANGES.items():
        section, name = key.split(".")
        value = getattr(getattr(cfg, section), name)
        if value is not None:
            assert (low is None or value >= low) and (high is None or value <= high), key


def _apply_safely(apply, table) -> ReplayConfig:
    cfg = ReplayConfig()
    apply(cfg, table, "c.toml")
    return cfg


# ----------------------------------------------------------------------------- profiles

PROFILES = tomllib.loads(DEFAULT_PROFILES_PATH.read_text())


@SETTINGS
@given(st.data())
def test_any_profiles_table_gives_valid_profiles_or_one_catviz_error(data):
    doc = _mutated(PROFILES, data)
    try:
        if not isinstance(doc, dict):
            raise CatvizError("not a table")
        profiles = profiles_from_toml(doc, Path("p.toml"))
    except CatvizError as exc:
        assert "\n" not in str(exc)
        return
    for p in profiles.values():
        v = p.traversability
        assert v.shape == (len(TERRAIN_NAMES),) and np.all((v >= 0) & (v <= 1))
        numbers = [p.footprint_width_m, p.horizon_s, p.horizon_m, p.safety_buffer_m, p.max_step_m]
        assert all(math.isfinite(x) and x >= 0 for x in numbers)
        assert p.footprint_width_m > 0 and p.horizon_s > 0 and 0 <= p.max_slope_deg <= 90
        assert all(math.isfinite(x) for x in (*p.camera_xyz, *p.camera_rpy_deg))
        assert np.all(np.isfinite(p.T_base_cam))
        assert 0 <= p.planner.threshold <= 1 and p.planner.lookahead_m > 0


# ----------------------------------------------------------------------------- checkpoint

CHECKPOINT_CONFIG = json.loads(
    (Path(__file__).resolve().parents[2] / "model" / "cat-lite" / "config.json").read_text()
)


@SETTINGS
@given(st.data())
def test_any_checkpoint_config_parses_to_buildable_configs_or_one_catviz_error(data):
    from catviz.cat.checkpoint import MAX_DIM, parse_config

    meta = _mutated(CHECKPOINT_CONFIG, data)
    try:
        if not isinstance(meta, dict):
            raise CatvizError("not an object")
        cat, enc, seg, classes = parse_config(meta, Path("config.json"))
    except CatvizError as exc:
        assert "\n" not in str(exc)
        return
    for cfg in (cat, enc, seg):
        for name, value in vars(cfg).items():
            flat = value if isinstance(value, tuple) else (value,)
            for v in (x for f in flat for x in (f if isinstance(f, tuple) else (f,))):
                if isinstance(v, int) and not isinstance(v, bool):
                    assert 1 <= v <= MAX_DIM or name in ("depth_min_m",), (name, v)
                if isinstance(v, float):
                    assert math.isfinite(v), name
    assert len(classes) == cat.num_classes == len(seg.prompts)
    assert all(0 <= x <= 1 for vec in cat.profile_vectors for x in vec)


# ----------------------------------------------------------------------------- VLM


def _answers() -> st.SearchStrategy[str]:
    score = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-5, 300).map(str),
        st.sampled_from(["0.9-1.0", "-0.2", "+1", "true", "8/10", "80%", "0.5 (dry)", "lots"]),
    )
    name = st.sampled_from([*TERRAIN_NAMES, "Pavement", "stairs-5", "lava", "STAIRS", ""])
    line = st.tuples(name, st.sampled_from([": ", " = ", " - ", "-", " "]), score).map("".join)
    lines = st.lists(line, max_size=14).map("\n".join)
    as_json = st.dictionaries(name, SCALARS, max_size=12).map(json.dumps)
    return st.one_of(lines, as_json, st.text(max_size=200))


@SETTINGS
@given(_answers())
def test_any_vlm_answer_gives_unit_scores_for_every_class_or_one_catviz_error(text):
    try:
        parsed = parse_answer(text)
    except CatvizError as exc:
        assert "\n" not in str(exc)
        return
    assert set(parsed.scores) == set(TERRAIN_NAMES)
    assert all(isinstance(v, float) and 0.0 <= v <= 1.0 for v in parsed.scores.values())
