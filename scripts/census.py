#!/usr/bin/env python3
"""The census of published robots: `armbond verify` on every URDF that
example-robot-data ships, one row each (robot, joints, cases, verdict, time,
the cause of a refusal), written as a Markdown table.

    scripts/census.py [--armbond BIN] [--robots DIR] [--timeout S] [--out docs/robots.md]

Each robot runs at the default settings, in a scratch directory that is
removed afterwards; a run past the timeout is recorded as such. The table
is written once, at the end, by a rename (an interrupted census leaves the
previous table). Needs example-robot-data (scripts/setup.sh installs it).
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
            step = re.search(r"^(RK4|Euler) at a step of (\S+) s is unstable.*?(fastest mode \S+ 1/s).*?(use a step of at most \S+ s)", text)
            if step:
                return f"{step.group(1)} at {step.group(2)} s unstable ({step.group(3)}): {step.group(4)}"
            return text[:240] + ("..." if len(text) > 240 else "")
    return stderr.strip().splitlines()[-1][:240] if stderr.strip() else "(no message)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--armbond", default=os.environ.get("ARMBOND", "armbond"))
    ap.add_argument("--robots", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=Path("docs/robots.md"))
    a = ap.parse_args()
    root = a.robots or robots_dir()
    files = sorted(root.rglob("*.urdf"))
    if not files:
        print(f"census: no URDF under {root}: run scripts/setup.sh", file=sys.stderr)
        return 2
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
            except subprocess.TimeoutExpired:
                code, stderr = None, ""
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
                verdict, why = "timeout", f"past {a.timeout:.0f} s"
            elif code == 0:
                verdict, why = "pass", ""
            elif code == 1:
                verdict, why = "FAIL", "a case failed"
            else:
                verdict, why = "refused", cause(stderr)
            rows.append((str(rel), joints, cases, passed, verdict, dt, why))
            print(f"{rel}: {verdict} {passed}/{cases} in {dt:.1f} s {why}", file=sys.stderr, flush=True)
    total = time.monotonic() - start
    n_pass = sum(1 for r in rows if r[4] == "pass")
    lines = [
        "# Census of published robots",
        "",
        f"`armbond verify --urdf FILE --no-rrd --no-plots` at the default settings on every URDF of",
        f"example-robot-data (installed by `scripts/setup.sh`), written by `scripts/census.py`:",
        f"**{n_pass} of {len(rows)} verify with every case passing**; the census took {total:.0f} s on",
        "this machine (2 cores). `joints` counts the moving joints (one motion each); `cases` the",
        "matched cases, closed and open loop. A refusal names its cause; a robot refused for its step",
        "verifies at the step the message names (`--dt`).",
        "",
        "| robot | joints | cases | passed | verdict | time (s) | cause |",
        "|---|---:|---:|---:|---|---:|---|",
    ]
    for rel, j, c, p, v, dt, why in rows:
        why = why.replace("|", "\\|")
        lines.append(f"| `{rel}` | {j} | {c} | {p} | {v} | {dt:.1f} | {why} |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_name(a.out.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(a.out)
    print(f"wrote {a.out}: {n_pass} of {len(rows)} pass, {total:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
