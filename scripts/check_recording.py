#!/usr/bin/env python3
"""Reads armbond recordings back with rerun's own reader (rerun-sdk 0.36.3)
and checks what a person opening them will see: the blueprint (per signal,
both engines overlaid in one view and their difference with the tolerance
band in another; a 3D view of both robots; the verdict as text) and the
named series with units. Exits 1 naming the file and what is missing.

Usage: scripts/check_recording.py FILE.rrd...
"""
import sys

import rerun.experimental as rre


def columns(reader, store):
    """Entity path -> {column: first value} over every chunk of a store."""
    out = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        cols = out.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            # Component columns are `Archetype:field`; the rest are indexes.
            if ":" not in name or name in cols or batch.num_rows == 0:
                continue
            first = batch.column(name).slice(0, 1).to_pylist()[0]
            if first is not None:
                cols[name] = first
    return out


def check(path):
    reader = rre.RrdReader(path)
    problems = []
    blueprints = reader.blueprints()
    if len(blueprints) != 1:
        return [f"{len(blueprints)} blueprints, expected 1"]
    bp = columns(reader, blueprints[0])
    views = {}
    for entity, cols in bp.items():
        if entity.startswith("/view/") and "ViewBlueprint:class_identifier" in cols:
            query = bp.get(entity + "/ViewContents", {}).get("ViewContents:query", [])
            views[entity] = (
                cols["ViewBlueprint:class_identifier"][0],
                cols.get("ViewBlueprint:display_name", [""])[0],
                cols.get("ViewBlueprint:space_origin", [""])[0],
                list(query),
            )
    data = columns(reader, reader.recordings()[0])
    signals = sorted(
        e[len("/mujoco/"):] for e in data if e.startswith("/mujoco/") and "Scalars:scalars" in data[e]
    )
    if not signals:
        problems.append("no /mujoco/<signal> series")
    for sig in signals:
        overlay = [v for v in views.values() if v[0] == "TimeSeries"
                   and f"/mujoco/{sig}" in v[3] and f"/bondgraph/{sig}" in v[3]]
        if not overlay:
            problems.append(f"no view overlays /mujoco/{sig} and /bondgraph/{sig}")
        band = [v for v in views.values() if v[0] == "TimeSeries" and f"/error/{sig}" in v[3]
                and f"/tolerance/{sig}/upper" in v[3] and f"/tolerance/{sig}/lower" in v[3]]
        if not band:
            problems.append(f"no view shows /error/{sig} with its tolerance band")
        for engine in ("mujoco", "bondgraph"):
            names = data.get(f"/{engine}/{sig}", {}).get("SeriesLines:names")
            if not names or not (names[0].startswith(f"{engine} {sig} (") and names[0].endswith(")")):
                problems.append(f"/{engine}/{sig} has no series name with its unit: {names}")
        if "Scalars:scalars" not in data.get(f"/tolerance/{sig}/upper", {}):
            problems.append(f"no tolerance band logged for {sig}")
    if not any(v[0] == "3D" and v[2] == "/world" for v in views.values()):
        problems.append("no 3D view of /world")
    if "Boxes3D:half_sizes" not in data.get("/world/swept_box", {}):
        problems.append("no /world/swept_box: the 3D view would open on the first pose only")
    if not any(v[0] == "TextDocument" and v[2] == "/verdict" for v in views.values()):
        problems.append("no text view of /verdict")
    text = data.get("/verdict", {}).get("TextDocument:text")
    if not text or not any(w in text[0] for w in ("pass", "FAIL")):
        problems.append(f"/verdict has no verdict: {text}")
    elif "FAIL" in text[0]:
        # A failed case marks where each failing signal first left its band.
        breaches = [e for e in data if e.startswith("/breach/") and "Scalars:scalars" in data[e]]
        if not breaches:
            problems.append("the verdict is FAIL but no /breach/<signal> marker is logged")
        else:
            print(f"{path}: FAIL, breaches marked: {', '.join(sorted(breaches))}")
    return problems


def main(paths):
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    bad = 0
    for path in paths:
        problems = check(path)
        for p in problems:
            print(f"{path}: {p}", file=sys.stderr)
        bad += bool(problems)
        if not problems:
            print(f"{path}: blueprint and named series present")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
