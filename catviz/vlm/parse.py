"""Read a VLM's answer into one score in [0, 1] per terrain class.

Accepted: a JSON object (anywhere in the text, also inside a code fence) or lines of
``class: score`` (``=`` or ``-`` also separate). Class names match case-insensitively,
with ``_``/``-`` as spaces, singular or plural, and the synonyms in :data:`SYNONYMS`.
Scores on another scale are mapped with a note: all within [0, 10] with one above 1 is
read as 0-10, within [0, 100] as percent (a ``%`` sign always means percent). Whatever
cannot be read is a :class:`~catviz.errors.CatvizError` that names the class; an extra
class is ignored with a note. Nothing falls back to a default.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

from catviz.errors import CatvizError
from catviz.terrain import TERRAIN_NAMES

SYNONYMS: dict[str, str] = {
    "pavement": "paved",
    "paving": "paved",
    "asphalt": "paved",
    "concrete": "paved",
    "road": "paved",
    "sidewalk": "paved",
    "paved ground": "paved",
    "soil": "dirt",
    "earth": "dirt",
    "dirt trail": "dirt",
    "trail": "dirt",
    "lawn": "grass",
    "meadow": "grass",
    "pebbles": "gravel",
    "loose gravel": "gravel",
    "swamp": "mud",
    "wet ground": "mud",
    "stair": "stairs",
    "steps": "stairs",
    "step": "stairs",
    "staircase": "stairs",
    "kerb": "stairs",
    "curb": "stairs",
    "rock": "rocks",
    "stones": "rocks",
    "stone": "rocks",
    "boulders": "rocks",
    "bush": "bushes",
    "shrubs": "bushes",
    "shrub": "bushes",
    "vegetation": "bushes",
    "trees": "tree",
    "tree trunk": "tree",
    "trunk": "tree",
    "walls": "wall",
    "building": "wall",
    "buildings": "wall",
    "wall or building": "wall",
}
_LINE = re.compile(
    r"^\s*(?:[-*•]\s*)?[\"']?([A-Za-z][A-Za-z _/-]*?)[\"']?\s*[:=–-]\s*"
    r"([-+]?\d+(?:\.\d+)?)\s*(%|/\s*10\b|/\s*100\b)?",
    re.MULTILINE,
)


@dataclass
class ParsedAnswer:
    """One answer's scores in [0, 1] by class name, and what was mapped to get there."""

    scores: dict[str, float]
    notes: list[str] = field(default_factory=list)


def canonical(name: str, classes: tuple[str, ...] = TERRAIN_NAMES) -> str | None:
    """The class a name in an answer means, or None."""
    key = re.sub(r"[\s_\-/]+", " ", name.strip().lower())
    if key in classes:
        return key
    if key in SYNONYMS and SYNONYMS[key] in classes:
        return SYNONYMS[key]
    for variant in (key.rstrip("s"), key + "s", key.removesuffix("es")):
        if variant in classes:
            return variant
    return None


def _json_object(text: str) -> dict | None:
    """The first JSON object in ``text`` that parses, or None."""
    start = text.find("{")
    while start != -1:
        depth = 0
        for i in range(start, len(text)):
            if text[i] == "{":
                depth += 1
            elif text[i] == "}":
                depth -= 1
                if depth == 0:
                    try:
                        value = json.loads(text[start : i + 1])
                    except json.JSONDecodeError:
                        break
                    return value if isinstance(value, dict) else None
        start = text.find("{", start + 1)
    return None


def _raw_pairs(text: str) -> list[tuple[str, object, str]]:
    """(name, value, unit) pairs from JSON or from ``class: score`` lines."""
    obj = _json_object(text)
    if obj:
        pairs = []
        for k, v in obj.items():
            unit = ""
            if isinstance(v, str) and v.strip().endswith("%"):
                v, unit = v.strip()[:-1], "%"
            pairs.append((str(k), v, unit))
        return pairs
    return [
        (m.group(1), m.group(2), re.sub(r"\s", "", m.group(3) or "")) for m in _LINE.finditer(text)
    ]


def parse_answer(text: str, classes: tuple[str, ...] = TERRAIN_NAMES) -> ParsedAnswer:
    """Scores in [0, 1] for every class of ``classes`` from one answer (see the module
    docstring); a CatvizError naming the class when one cannot be read."""
    pairs = _raw_pairs(text)
    if not pairs:
        raise CatvizError(
            "the VLM's answer has neither a JSON object nor 'class: score' "
            f"lines: {text.strip()[:120]!r}"
        )
    notes: list[str] = []
    values: dict[str, float] = {}
    units: dict[str, str] = {}
    for name, raw, unit in pairs:
        cls = canonical(name, classes)
        if cls is None:
            notes.append(f"ignored {name!r}: not a terrain class")
            continue
        try:
            value = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise CatvizError(f"the VLM's score for {cls!r} is not a number: {raw!r}") from None
        if not math.isfinite(value):
            raise CatvizError(f"the VLM's score for {cls!r} is not finite: {raw!r}")
        if cls in values and values[cls] != value:
            raise CatvizError(
                f"the VLM's answer scores {cls!r} twice ({values[cls]:g} and "
                f"{value:g}, as {name!r})"
            )
        if name.strip().lower() != cls:
            notes.append(f"read {name!r} as {cls!r}")
        values[cls], units[cls] = value, unit
    missing = [c for c in classes if c not in values]
    if missing:
        raise CatvizError(f"the VLM's answer has no score for {', '.join(map(repr, missing))}")
    return ParsedAnswer(_to_unit_scale(values, units, notes), notes)


def _to_unit_scale(
    values: dict[str, float], units: dict[str, str], notes: list[str]
) -> dict[str, float]:
    """Map every score to [0, 1]: '%' and '/100' as percent, '/10' as tenths, then one
    scale for the unmarked ones (the smallest of 1, 10, 100 that holds them all)."""
    out: dict[str, float] = {}
    plain = {}
    for cls, v in values.items():
        divisor = {"%": 100.0, "/100": 100.0, "/10": 10.0}.get(units[cls])
        if divisor is None:
            plain[cls] = v
            continue
        if not 0 <= v <= divisor:
            raise CatvizError(
                f"the VLM's score for {cls!r} is {v:g}{units[cls]}: outside 0-{divisor:g}"
            )
        out[cls] = v / divisor
    if plain:
        low = min(plain, key=plain.__getitem__)
        if plain[low] < 0:
            raise CatvizError(f"the VLM's score for {low!r} is negative ({plain[low]:g})")
        top = max(plain, key=plain.__getitem__)
        scale = next((s for s in (1.0, 10.0, 100.0) if plain[top] <= s), None)
        if scale is None:
            raise CatvizError(
                f"the VLM's score for {top!r} is {plain[top]:g}: on no scale "
                "catviz reads (0-1, 0-10 or 0-100)"
            )
        if scale != 1.0:
            notes.append(f"scores read on a 0-{scale:g} scale (largest: {top!r} {plain[top]:g})")
        out.update({cls: v / scale for cls, v in plain.items()})
    return {cls: out[cls] for cls in values}
