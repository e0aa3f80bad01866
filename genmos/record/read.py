"""Read a ``.rrd`` recording back with Rerun's own chunk reader (``rerun.chunk.RrdReader``).

:func:`read_rows` gives, per entity path, the logged rows in the order they
were logged (Rerun's row ids are time-ordered), each a dict of column name ->
Python value: ``step`` (int), ``wall_time`` (int ns), and components by
their Rerun names (``Transform3D:translation``, ``Boxes3D:centers``,
``Scalars:scalars``, ``TextLog:text``, ``prob`` ...). Static rows have no
``step``. Used by the tests and ``genmos view --summary``.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

_ROW_ID = "rerun.controls.RowId"


def read_rows(path: str | Path) -> dict[str, list[dict]]:
    """Entity path (without the leading ``/``) -> rows in log order (see the module doc)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict]] = defaultdict(list)
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        cols = {}
        for name, col in zip(rb.schema.names, rb.columns):
            if pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())
            cols[name] = col.to_pylist()
        entity = chunk.entity_path.lstrip("/")
        for i in range(rb.num_rows):
            rows[entity].append({k: v[i] for k, v in cols.items()})
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: r[_ROW_ID])
    return dict(rows)


def summary(path: str | Path) -> str:
    """A short text summary: steps, entities with their row counts, and the event log."""
    rows = read_rows(path)
    steps = sorted({r["step"] for rs in rows.values() for r in rs if r.get("step") is not None})
    lines = [f"{path}: steps {steps[0]}..{steps[-1]}" if steps else f"{path}: no steps"]
    for entity in sorted(rows):
        if entity.startswith("__") or entity == "events":
            continue
        static = " (static)" if all(r.get("step") is None for r in rows[entity]) else ""
        lines.append(f"  {entity:<32} {len(rows[entity]):>4} rows{static}")
    for r in rows.get("events", []):
        for text in r.get("TextLog:text") or []:
            lines.append(f"  event: {text}")
    return "\n".join(lines)
