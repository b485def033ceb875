"""Reading `.rrd` files back (tests and sanity checks), with `rerun.chunk.RrdReader`.

Entity paths are returned without the leading "/" that rerun adds, i.e. as they were logged.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from typing import Any

import rerun as rr


def chunks(path: str | os.PathLike) -> list:
    """Every chunk of the file's first recording, in file order."""
    return list(rr.chunk.RrdReader(os.fspath(path)).stream())


def _entity(chunk) -> str:
    return chunk.entity_path.lstrip("/")


def entity_paths(path: str | os.PathLike) -> set[str]:
    """Every entity that holds data, property entities (`__properties/...`) included."""
    return {_entity(c) for c in chunks(path) if not c.is_empty}


def static_entities(path: str | os.PathLike) -> set[str]:
    return {_entity(c) for c in chunks(path) if c.is_static}


def rows_per_entity(path: str | os.PathLike, timeline: str = "step") -> dict[str, int]:
    """Rows on `timeline` per entity (static rows do not count)."""
    rows: dict[str, int] = defaultdict(int)
    for c in chunks(path):
        if timeline in c.timeline_names:
            rows[_entity(c)] += c.num_rows
    return dict(rows)


def column(
    path: str | os.PathLike, entity: str, component: str, timeline: str | None = "step"
) -> list[tuple[int | None, Any]]:
    """(time, value) of every row of `entity` that has `component` (e.g. "Points2D:labels"),
    sorted by `timeline`; the time is None for static rows or with timeline=None. The value is
    what pyarrow's `to_pylist` gives for the component (a list, a string, ...)."""
    out = []
    for c in chunks(path):
        if _entity(c) != entity.lstrip("/"):
            continue
        batch = c.to_record_batch()
        if component not in batch.schema.names:
            continue
        values = batch.column(component).to_pylist()
        times = (
            batch.column(timeline).to_pylist() if timeline and timeline in batch.schema.names else [None] * len(values)
        )
        out += [(t, v) for t, v in zip(times, values) if v is not None]
    return sorted(out, key=lambda tv: (tv[0] is not None, tv[0] if tv[0] is not None else 0))


def recording_ids(path: str | os.PathLike) -> list[tuple[str, str]]:
    """(application_id, recording_id) of each recording in the file."""
    return [(s.application_id, s.recording_id) for s in rr.chunk.RrdReader(os.fspath(path)).recordings()]


def blueprint_ids(path: str | os.PathLike) -> list[tuple[str, str]]:
    """(application_id, recording_id) of each blueprint in the file. Rerun's SDK names every
    blueprint store with a fresh random id (it has no way to choose one), so only the
    application id, which ties the blueprint to the recording, is worth comparing."""
    return [(s.application_id, s.recording_id) for s in rr.chunk.RrdReader(os.fspath(path)).blueprints()]


def blueprint_rows(path: str | os.PathLike) -> list[tuple[str, dict]]:
    """Every row of the file's first blueprint as (entity path, {column: value}), row ids left
    out, sorted: what a rewrite of the same recording must reproduce (`rerun rrd compare`
    looks at the recording only, not at its blueprint)."""
    reader = rr.chunk.RrdReader(os.fspath(path))
    stores = reader.blueprints()
    if not stores:
        return []
    rows = []
    for c in reader.stream(store=stores[0]):
        batch = c.to_record_batch()
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        columns = {n: batch.column(n).to_pylist() for n in names}
        for i in range(batch.num_rows):
            rows.append((_entity(c), {n: columns[n][i] for n in names}))
    return sorted(rows, key=lambda row: (row[0], json.dumps(row[1], sort_keys=True, default=repr)))
