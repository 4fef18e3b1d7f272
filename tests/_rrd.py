"""Read an .rrd back with Rerun's own reader: rows per entity, static and temporal apart."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import rerun as rr


def rows_per_entity(path: Path) -> tuple[Counter, Counter]:
    """(temporal rows, static rows) per entity path."""
    temporal: Counter = Counter()
    static: Counter = Counter()
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        (static if chunk.is_static else temporal)[chunk.entity_path] += chunk.num_rows
    return temporal, static


def static_values(path: Path, entity: str, column: str) -> list:
    """The values of one static component column (e.g. ``Transform3D:scale``) of an entity."""
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static and chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                return batch.column(column).to_pylist()
    return []


def timeline_values(path: Path, entity: str, timeline: str = "frame") -> list[int]:
    """Sorted values of one timeline (e.g. the ``frame`` numbers) at an entity's rows."""
    values: list[int] = []
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if not chunk.is_static and chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            if timeline in batch.schema.names:
                values += batch.column(timeline).to_pylist()
    return sorted(values)
