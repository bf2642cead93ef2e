#!/usr/bin/env python3
"""The census of published robots: `armbond verify` on every URDF that
example-robot-data ships, one row each (robot, joints, cases, verdict, time,
the cause of a refusal), written as a Markdown table.

    scripts/census.py [--armbond BIN] [--robots DIR] [--timeout S] [--out docs/robots.md]
    scripts/census.py --shard I/N --rows rows_I.json     # one shard of the robots (I from 0)
    scripts/census.py --merge rows_*.json [--out ...]    # the table from every shard's rows
    scripts/census.py --only A.urdf B.urdf --strict --budget S   # CI: these must all pass within S s

Sharded, the robots are dealt round robin (robot k of the sorted list to
shard k mod N), so N machines (a Slurm array: --shard
$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT) each run a part; --merge
checks that every robot is there exactly once and writes the table.

Each robot runs at the default settings, in a scratch directory that is
removed afterwards; a run past the timeout is recorded as such. The table
is written once, at the end, by a rename (an interrupted census leaves the
previous table). Needs example-robot-data (scripts/setup.sh installs it).

--only runs the named robots (paths under the robots directory) instead of
all of them; --strict exits 1 unless every robot run verifies with every
case passing and, with --budget, the census took at most that many seconds
(the CI's fixed list, .ci/run).
"""

import argparse
import json
import os
import re
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path


def robots_dir() -> Path:
    env = os.environ.get("ARMBOND_ROBOTS_DIR")
    if env:
        return Path(env)
    return Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"


def cause(stderr: str) -> str:
    """The first error line, its paths shortened and cut to one sentence."""
    for line in stderr.splitlines():
        if line.startswith("error:"):
            text = line[len("error:"):].strip()
            text = re.sub(r"/\S*/robots/", "", text)
            text = re.sub(r"^(URDF )?\S+\.urdf: ", "", text)
            step = re.search(r"^(RK4|Euler) at a step of (\S+) s is unstable.*?(fastest mode \S+ 1/s).*?(use a step of at most \S+ s)(; its source: .*?)?(?: \(robot `|$)", text)
            if step:
                return f"{step.group(1)} at {step.group(2)} s unstable ({step.group(3)}): {step.group(4)}{step.group(5) or ''}"
            return text[:240] + ("..." if len(text) > 240 else "")
    return stderr.strip().splitlines()[-1][:240] if stderr.strip() else "(no message)"


def chosen_scheme(stderr: str) -> str:
    """`linearly implicit Euler on N joints (...)` when verify took joints'
    own dissipation implicitly in place of RK4, with the source its note
    names; empty otherwise."""
    m = re.search(r"RK4 at the default step of \S+ s is unstable for this robot \((.*)\); taking the damping and friction of joint (.*?) implicitly instead", stderr)
    if not m:
        return ""
    source = re.search(r"its source: joint (`[^`]+`)'s (.*?) on the (\S+ kg m\^2|\S+ kg)", m.group(1))
    count = m.group(2).count("`") // 2
    why = f"; RK4 unstable from {source.group(1)}'s {source.group(2)} on {source.group(3)}" if source else ""
    return f"linearly implicit Euler on {count} joint{'s' if count != 1 else ''}' damping and friction{why}"


def chosen(stderr: str) -> str:
    """What verify chose in place of RK4 at the default step, as its notes
    say: the scheme ([`chosen_scheme`]) and the step ([`chosen_step`]),
    joined; empty when it kept both."""
    parts = [chosen_scheme(stderr), chosen_step(stderr).strip()]
    return "; ".join(p for p in parts if p)


def chosen_step(stderr: str) -> str:
    """` at a step of H s (...)` when verify took a step finer than the
    default, with the source its note names; empty otherwise."""
    m = re.search(r"the default step of \S+ s is unstable for this robot \((.*)\); using (\S+) s, the step the check names", stderr)
    if not m:
        return ""
    source = re.search(r"its source: (.*)$", m.group(1))
    return f" at a step of {m.group(2)} s" + (f" ({source.group(1)})" if source else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--armbond", default=os.environ.get("ARMBOND", "armbond"))
    ap.add_argument("--robots", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=Path("docs/robots.md"))
    ap.add_argument("--shard", default=None, help="I/N: run only robots k with k mod N == I")
    ap.add_argument("--rows", type=Path, default=None, help="write this shard's rows as JSON")
    ap.add_argument("--merge", type=Path, nargs="+", default=None, help="shards' rows to join into the table")
    ap.add_argument("--only", nargs="+", default=None, help="run these robots (paths under the robots directory)")
    ap.add_argument("--strict", action="store_true", help="exit 1 unless every robot passes (and within --budget)")
    ap.add_argument("--budget", type=float, default=None, help="with --strict: the most the census may take, s")
    a = ap.parse_args()
    if a.budget is not None and not a.strict:
        print("census: --budget is a --strict check", file=sys.stderr)
        return 2
    if a.merge:
        return merge(a.merge, a.out)
    root = a.robots or robots_dir()
    files = sorted(root.rglob("*.urdf"))
    if a.only is not None:
        known = {str(f.relative_to(root)): f for f in files}
        unknown = [o for o in a.only if o not in known]
        if unknown:
            print(f"census: --only {unknown[0]!r}: no such URDF under {root}", file=sys.stderr)
            return 2
        files = [known[o] for o in a.only]
    if not files:
        print(f"census: no URDF under {root}: run scripts/setup.sh", file=sys.stderr)
        return 2
    everyone = [str(f.relative_to(root)) for f in files]
    shard = None
    if a.shard is not None:
        m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", a.shard)
        if not m or not int(m.group(1)) < int(m.group(2)):
            print(f"census: --shard {a.shard!r}: expected I/N with 0 <= I < N", file=sys.stderr)
            return 2
        shard = (int(m.group(1)), int(m.group(2)))
        if a.rows is None:
            print("census: --shard needs --rows FILE (the shards' rows are joined by --merge)", file=sys.stderr)
            return 2
        files = [f for k, f in enumerate(files) if k % shard[1] == shard[0]]
    rows = []
    start = time.monotonic()
    for f in files:
        rel = f.relative_to(root)
        with tempfile.TemporaryDirectory(prefix="armbond-census-") as tmp:
            out = Path(tmp) / "run"
            t0 = time.monotonic()
            try:
                p = subprocess.run(
                    [a.armbond, "verify", "--urdf", str(f), "--no-rrd", "--no-plots", "--out", str(out)],
                    capture_output=True, text=True, timeout=a.timeout, cwd=tmp,
                )
                code, stderr = p.returncode, p.stderr
            except subprocess.TimeoutExpired as e:
                # What it printed before the kill (bytes, whatever `text`
                # says): the step it chose, and why.
                raw = e.stderr or b""
                code, stderr = None, raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
            dt = time.monotonic() - t0
            report = out / "report.json"
            joints = cases = passed = "-"
            if report.is_file():
                r = json.loads(report.read_text())
                cs = r["cases"]
                cases, passed = len(cs), sum(1 for c in cs if c["pass"])
                motions = {c["case"]["motion"] for c in cs}
                joints = len(motions - {"all_joints"})
            if code is None:
                what = chosen(stderr)
                verdict, why = "timeout", f"past {a.timeout:.0f} s" + (f": {what}" if what else "")
            elif code == 0:
                verdict, why = "pass", chosen(stderr)
            elif code == 1:
                verdict, why = "FAIL", "a case failed"
            else:
                verdict, why = "refused", cause(stderr)
            rows.append((str(rel), joints, cases, passed, verdict, dt, why))
            print(f"{rel}: {verdict} {passed}/{cases} in {dt:.1f} s {why}", file=sys.stderr, flush=True)
    total = time.monotonic() - start
    if shard is not None:
        write_atomic(a.rows, json.dumps({"shard": list(shard), "robots": everyone, "rows": rows, "seconds": total, "timeout": a.timeout}))
        print(f"wrote {a.rows}: shard {shard[0]}/{shard[1]}, {len(rows)} robots, {total:.0f} s", file=sys.stderr)
        return 0
    scope = f"{len(rows)} chosen URDFs" if a.only is not None else "every URDF"
    written = table(rows, total, a.timeout, a.out, scope)
    if written != 0 or not a.strict:
        return written
    failed = [r for r in rows if r[4] != "pass"]
    for r in failed:
        print(f"census: {r[0]}: {r[4]} {r[3]}/{r[2]} {r[6]}", file=sys.stderr)
    if a.budget is not None and total > a.budget:
        print(f"census: took {total:.0f} s, past the budget of {a.budget:.0f} s", file=sys.stderr)
        return 1
    return 1 if failed else 0


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def merge(paths: list, out: Path) -> int:
    """The table from every shard's rows: each shard once, every robot once."""
    shards = [json.loads(p.read_text()) for p in paths]
    n = shards[0]["shard"][1]
    everyone = shards[0]["robots"]
    seen = {}
    for p, s in zip(paths, shards):
        i, count = s["shard"]
        if s.get("timeout") != shards[0].get("timeout"):
            print(f"census: {p} ran with a timeout of {s.get('timeout')} s, {paths[0]} with {shards[0].get('timeout')} s", file=sys.stderr)
            return 2
        if count != n or s["robots"] != everyone:
            print(f"census: {p} is a shard of another census ({count} shards, {len(s['robots'])} robots)", file=sys.stderr)
            return 2
        if i in seen:
            print(f"census: shard {i}/{n} is given twice: {seen[i]} and {p}", file=sys.stderr)
            return 2
        seen[i] = p
    missing = [i for i in range(n) if i not in seen]
    if missing:
        print(f"census: shards {missing} of {n} are missing", file=sys.stderr)
        return 2
    by_robot = {r[0]: r for s in shards for r in s["rows"]}
    if sorted(by_robot) != sorted(everyone) or sum(len(s["rows"]) for s in shards) != len(everyone):
        print("census: the shards' robots are not every robot exactly once", file=sys.stderr)
        return 2
    rows = [tuple(by_robot[r]) for r in everyone]
    return table(rows, sum(s["seconds"] for s in shards), shards[0].get("timeout"), out)


def table(rows: list, total: float, timeout, out: Path, scope: str = "every URDF") -> int:
    n_pass = sum(1 for r in rows if r[4] == "pass")
    lines = [
        "# Census of published robots",
        "",
        f"`armbond verify --urdf FILE --no-rrd --no-plots` at the default settings on {scope} of",
        f"example-robot-data (installed by `scripts/setup.sh`), written by `scripts/census.py`:",
        f"**{n_pass} of {len(rows)} verify with every case passing**; the census took {total:.0f} s of",
        f"run time on this machine (2 cores; summed over the shards when sharded), each robot given at most {timeout:.0f} s. `joints` counts the",
        "moving joints (one motion each); `cases` the matched cases, closed and open loop. A refusal",
        "names its cause. Where RK4 at the default 1 ms step is unstable because of joints' own damping",
        "or friction, verify takes the damping and friction of the stiff joints implicitly, by the",
        "linearly implicit Euler in both engines (armbond steps MuJoCo's forward dynamics; README, Stiff",
        "joints), and the last column says so and why. Where a step is still unstable (the open model's",
        "or the closed loop's), verify takes the step its check names down to 1e-5 s; a robot that needs a",
        "finer step is refused with the step to use (`--dt`) and, where one joint's own damping or",
        "friction makes the fastest mode, that joint and the inertia it moves. Coulomb friction is",
        "`-F tanh(qd / v_s)` with `v_s` = 0.1 rad/s by default, an assumption a drive file's `[friction]`",
        "table changes: its slope at rest, `F / v_s`, is what makes most joints stiff. A",
        "robot with mimic joints is compared with MuJoCo",
        "extrapolated to exact constraints, from two more MuJoCo runs whose constraints yield 2 and 4",
        "times as much (MuJoCo's equality constraints are soft; README, Mimic joints). A case over",
        "tolerance only within MuJoCo's own round-off growth (its run from a start 1e-14 away, every",
        "command nudged by 1e-15: an open-loop replay, or a closed loop the default controller loses)",
        "passes as `pass~`.",
        "",
        "| robot | joints | cases | passed | verdict | time (s) | cause |",
        "|---|---:|---:|---:|---|---:|---|",
    ]
    for rel, j, c, p, v, dt, why in rows:
        why = why.replace("|", "\\|")
        lines.append(f"| `{rel}` | {j} | {c} | {p} | {v} | {dt:.1f} | {why} |")
    write_atomic(out, "\n".join(lines) + "\n")
    print(f"wrote {out}: {n_pass} of {len(rows)} pass, {total:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
