#!/usr/bin/env python3
"""Compares what two armbond recordings hold, with rerun's own reader
(rerun-sdk 0.36.3): every entity's rows on the `sim_time` timeline, every
component value, and the blueprint's views (kind, name, origin, contents).
Exits 0 when they hold the same, 1 naming the first difference.

Left out, because rerun makes them afresh for every file: the row and chunk
ids (time-based TUIDs), the recording id, the blueprint's view ids, and
the wall clock: the `log_time` and `log_tick` timelines and the
recording's `RecordingInfo:start_time`. Chunk
boundaries may differ too (the SDK's batcher flushes on a timer), so rows
are compared per entity, in `sim_time` order, not per chunk.

Usage: scripts/compare_recordings.py A.rrd B.rrd
"""
import sys

import rerun.experimental as rre

SKIP_COLUMNS = ("log_time", "log_tick", "RecordingInfo:start_time")


def rows(reader, store):
    """Entity path -> sorted list of rows (tuples of column=value pairs)."""
    out = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names
                 if n not in SKIP_COLUMNS and "RowId" not in n and "row_id" not in n]
        cols = {n: batch.column(n).to_pylist() for n in names}
        for i in range(batch.num_rows):
            row = tuple((n, repr(cols[n][i])) for n in sorted(names))
            out.setdefault(str(chunk.entity_path), []).append(row)
    for v in out.values():
        v.sort()
    return out


def views(reader):
    """The blueprint's views, without their ids: sorted (kind, name, origin, contents)."""
    bp = {}
    for store in reader.blueprints():
        for entity, entity_rows in rows(reader, store).items():
            bp.setdefault(entity, []).extend(entity_rows)
    out = []
    for entity, entity_rows in bp.items():
        if not entity.startswith("/view/") or entity.count("/") != 2:
            continue
        fields = dict(kv for r in entity_rows for kv in r)
        contents = dict(kv for r in bp.get(entity + "/ViewContents", []) for kv in r)
        out.append((
            fields.get("ViewBlueprint:class_identifier"),
            fields.get("ViewBlueprint:display_name"),
            fields.get("ViewBlueprint:space_origin"),
            contents.get("ViewContents:query"),
        ))
    return sorted(out, key=repr)


def main(a, b):
    ra, rb = rre.RrdReader(a), rre.RrdReader(b)
    da, db = rows(ra, ra.recordings()[0]), rows(rb, rb.recordings()[0])
    if sorted(da) != sorted(db):
        only = sorted(set(da) ^ set(db))
        print(f"{a} and {b} differ in their entities: {only[:5]}")
        return 1
    for entity in sorted(da):
        if da[entity] != db[entity]:
            if len(da[entity]) != len(db[entity]):
                print(f"{entity}: {len(da[entity])} rows in {a}, {len(db[entity])} in {b}")
                return 1
            for x, y in zip(da[entity], db[entity]):
                if x != y:
                    print(f"{entity}: first differing row:\n  {a}: {x}\n  {b}: {y}")
                    return 1
    va, vb = views(ra), views(rb)
    if va != vb:
        print(f"the blueprints differ: {len(va)} views in {a}, {len(vb)} in {b}")
        for x, y in zip(va, vb):
            if x != y:
                print(f"  {x}\n  {y}")
                break
        return 1
    n = sum(len(v) for v in da.values())
    print(f"same content: {len(da)} entities, {n} rows, {len(va)} views")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
