#!/usr/bin/env python3
"""Reads armbond recordings back with rerun's own reader (rerun-sdk 0.36.3)
and checks what a person opening them will see: the blueprint (per signal,
both engines overlaid in one view and the log10 magnitude of their
difference under the tolerance's in another; a 3D view of both robots, told
apart, over a floor grid with the world axes; the verdict as text) and the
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
    # No legend covers the data: every time-series view has its legend off
    # (the titles say which line is which).
    for entity, (kind, name, _, _) in views.items():
        if kind == "TimeSeries" and bp.get(entity + "/PlotLegend", {}).get("PlotLegend:visible") != [False]:
            problems.append(f"the time-series view {name!r} shows its legend over the data")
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
        band = [v for v in views.values() if v[0] == "TimeSeries" and f"/log_error/{sig}" in v[3]
                and f"/log_tolerance/{sig}" in v[3]]
        if not band:
            problems.append(f"no view shows /log_error/{sig} with its tolerance")
        elif not all("log10" in v[1] for v in band):
            problems.append(f"the view of /log_error/{sig} does not say its axis is log10: {band[0][1]}")
        for engine in ("mujoco", "bondgraph"):
            names = data.get(f"/{engine}/{sig}", {}).get("SeriesLines:names")
            if not names or not (names[0].startswith(f"{engine} {sig} (") and names[0].endswith(")")):
                problems.append(f"/{engine}/{sig} has no series name with its unit: {names}")
        tol = data.get(f"/log_tolerance/{sig}", {}).get("Scalars:scalars")
        if tol is None:
            problems.append(f"no tolerance logged for {sig}")
        elif not -20.0 <= tol[0] < 3.0:
            # A log10 of a tolerance: armbond's are 1e-20 to 1e2 in SI units.
            problems.append(f"/log_tolerance/{sig} is {tol[0]}, not the log10 of a tolerance")
    if not any(v[0] == "3D" and v[2] == "/world" for v in views.values()):
        problems.append("no 3D view of /world")
    if "Boxes3D:half_sizes" not in data.get("/world/swept_box", {}):
        problems.append("no /world/swept_box: the 3D view would open on the first pose only")
    if "LineStrips3D:strips" not in data.get("/world/floor", {}):
        problems.append("no /world/floor grid")
    if "Arrows3D:vectors" not in data.get("/world/axes", {}):
        problems.append("no /world/axes")
    # The two robots are told apart where they coincide: the bond graph's
    # drawn wider and translucent around MuJoCo's.
    radii = [data.get(f"/world/{e}/links", {}).get("Capsules3D:radii") for e in ("mujoco", "bondgraph")]
    colors = [data.get(f"/world/{e}/links", {}).get("Capsules3D:colors") for e in ("mujoco", "bondgraph")]
    if None in radii or None in colors:
        problems.append("no /world/{mujoco,bondgraph}/links capsules")
    elif not (radii[1][0] > radii[0][0] and (colors[1][0] & 0xFF) < 255 and (colors[0][0] & 0xFF) == 255):
        problems.append(f"the bond graph's robot is not a wider translucent ghost of MuJoCo's: radii {radii[0][0]}, {radii[1][0]}, colors {colors[0][0]:#x}, {colors[1][0]:#x}")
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
