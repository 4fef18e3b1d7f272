"""Several answers to the same question, combined: the median per class and the spread."""

from __future__ import annotations

import statistics
from dataclasses import dataclass

DISAGREE = 0.3  # a class whose samples span more than this is flagged


@dataclass(frozen=True)
class ClassScore:
    """One class over the samples: the median (the vector's value), the spread (max - min)
    and whether the samples disagree (spread > :data:`DISAGREE`)."""

    median: float
    spread: float
    flagged: bool


def aggregate(samples: list[dict[str, float]], classes: tuple[str, ...]) -> dict[str, ClassScore]:
    """Per class, the median and spread over ``samples`` (each a full score dict)."""
    if not samples:
        raise ValueError("no samples to aggregate")
    out = {}
    for c in classes:
        values = [s[c] for s in samples]
        spread = max(values) - min(values)
        out[c] = ClassScore(statistics.median(values), spread, spread > DISAGREE)
    return out
