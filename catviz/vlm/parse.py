"""Read a VLM's answer into one score in [0, 1] per terrain class.

Accepted: a JSON object (anywhere in the text, also inside a code fence) or lines of
``class: score`` (``=`` or a dash with spaces around it, ``mud - 0.2``, also separate).
Class names match case-insensitively, with ``_``/``-`` as spaces, singular or plural, and
the synonyms in :data:`SYNONYMS`.

A score is one plain number: a range (``0.9-1.0``), a sign (``-0.2``, ``+1``), a
boolean or a word is refused, never read as one end of it. Scores on another scale are
mapped with a note when the answer says so (``8/10``, ``80%``) or when the whole answer
reads as one: whole numbers only, at most 10 (or 100), and at least
:data:`SCALE_EVIDENCE` of them above 1 (or 10). One score of 1.2 among fractions is not a
0-10 scale: it is refused, naming the class. Whatever cannot be read is a
:class:`~catviz.core.errors.CatvizError` that names the class; an extra class is ignored with
a note. Nothing falls back to a default.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_NAMES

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
# "name: value", "name = value" or "name - value" (a dash only with spaces around it:
# "stairs-5" is a name, not a score). The value is whatever follows, up to the end of the
# line, read by _plain_number.
_LINE = re.compile(
    r"^\s*(?:[-*•]\s*)?[\"']?([A-Za-z][A-Za-z _/-]*?)[\"']?(?:\s*[:=]|\s+[–-]\s)\s*"
    r"([-+]?\d[^\n]*)$",
    re.MULTILINE,
)
# a score: digits, an optional fraction, an optional unit; then at most a comment
_SCORE = re.compile(r"(\d+(?:\.\d+)?)\s*(%|/\s*10\b|/\s*100\b)?\s*(?:[,;(#].*)?")
SCALE_EVIDENCE = 2  # whole-number scores above 1 (or 10) that make an answer a 0-10 (0-100)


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
    """(name, value, unit) pairs from JSON or from ``class: score`` lines; a value that
    is not one plain number is kept as it was written (refused when its class is known)."""
    obj = _json_object(text)
    if obj:
        pairs: list[tuple[str, object, str]] = []
        for k, v in obj.items():
            if isinstance(v, str):
                pairs.append((str(k), *_plain_number(v)))
            else:
                pairs.append((str(k), v, ""))
        return pairs
    return [(m.group(1), *_plain_number(m.group(2))) for m in _LINE.finditer(text)]


def _plain_number(written: str) -> tuple[object, str]:
    """(the number, its unit) when ``written`` is one plain score ("0.8", "80 %", "8/10",
    "0.8 (dry)"); else (``written``, "") for the caller to refuse."""
    m = _SCORE.fullmatch(written.strip())
    if m is None:
        return written.strip(), ""
    return m.group(1), re.sub(r"\s", "", m.group(2) or "")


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
        if isinstance(raw, bool):
            raise CatvizError(f"the VLM's score for {cls!r} is {raw!r}, not a number")
        if isinstance(raw, str) and re.match(r"\s*[-+]", raw):
            raise CatvizError(
                f"the VLM's score for {cls!r} has a sign ({raw!r}); scores are 0 to 1"
            )
        try:
            value = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise CatvizError(
                f"the VLM's score for {cls!r} is not a number: {raw!r:.60} (one number, not "
                "a range or words)"
            ) from None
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
        scale = _answer_scale(list(plain.values()))
        if plain[top] > 100:
            raise CatvizError(
                f"the VLM's score for {top!r} is {plain[top]:g}: on no scale "
                "catviz reads (0-1, 0-10 or 0-100)"
            )
        if plain[top] > scale:
            raise CatvizError(
                f"the VLM's score for {top!r} is {plain[top]:g}: above 1, and the answer does "
                "not read as a 0-10 or 0-100 scale (whole numbers, several above 1); one "
                "score out of range does not rescale the others"
            )
        if scale != 1.0:
            notes.append(f"scores read on a 0-{scale:g} scale (largest: {top!r} {plain[top]:g})")
        out.update({cls: v / scale for cls, v in plain.items()})
    return {cls: out[cls] for cls in values}


def _answer_scale(scores: list[float]) -> float:
    """1, 10 or 100: the scale a whole answer's unmarked scores are on (module
    docstring). Only whole numbers, several above the next smaller scale, make it 10 or
    100; anything else is 1, and a score above 1 is then refused."""
    whole = all(abs(v - round(v)) < 1e-6 for v in scores)
    for scale, below in ((10.0, 1.0), (100.0, 10.0)):
        if whole and max(scores) <= scale and sum(v > below for v in scores) >= SCALE_EVIDENCE:
            return scale
    return 1.0
