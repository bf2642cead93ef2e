"""The Python package against the command line it wraps, against itself
(one engine against the other, identities of the dynamics), and against
Pinocchio where it is installed. Run by scripts/test.sh after the wheel is
built and installed (scripts/python.sh)."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

import armbond

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
CLI = TARGET / "release" / "armbond"
ROBOTS = os.environ.get("ARMBOND_ROBOTS_DIR")
TWO_LINK = ROOT / "models" / "two_link_arm.urdf"
TWO_LINK_MODEL = ROOT / "models" / "two_link_arm.toml"
POINT_MASS_MODEL = ROOT / "models" / "picking_arm_point_mass.toml"

# The project's stated bound for two inverse dynamics of one robot
# (tolerances.toml [inverse]: relative to the largest torque).
INVERSE_REL = tomllib.loads((ROOT / "tolerances.toml").read_text())["inverse"]["relative"]["max"]


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    assert CLI.is_file(), f"{CLI}: build armbond first (cargo build --release)"
    return subprocess.run([str(CLI), *args], capture_output=True, text=True, cwd=cwd)


def published(rel: str) -> Path:
    """A URDF of example-robot-data, by its path under the robots directory."""
    if not ROBOTS:
        pytest.skip("ARMBOND_ROBOTS_DIR is not set (scripts/setup.sh sets it)")
    p = Path(ROBOTS) / rel
    assert p.is_file(), p
    return p


def ur5() -> Path:
    return published("ur_description/urdf/ur5_robot.urdf")


def configurations(n: int, k: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (k, n)), rng.uniform(-2, 2, (k, n)), rng.uniform(-5, 5, (k, n)))


def test_versions_are_the_command_lines():
    v = armbond.versions()
    out = cli("--version").stdout
    assert out.split()[1] == v["armbond"], out
    assert v["mujoco"] == "2.2.2"


def test_robot_engines_agree_and_dynamics_identities_hold():
    r = armbond.Robot.from_urdf(ur5())
    assert r.nq == 6 and r.joint_names[0] == "shoulder_pan_joint"
    q, qd, qdd = configurations(r.nq, 5)
    tau = r.inverse_dynamics(q, qd, qdd)
    tau_mj = r.inverse_dynamics(q, qd, qdd, engine="mujoco")
    assert tau.shape == (5, 6)
    scale = np.abs(tau_mj).max()
    assert np.abs(tau - tau_mj).max() <= INVERSE_REL * scale
    m = r.mass_matrix(q)
    m_mj = r.mass_matrix(q, engine="mujoco")
    assert m.shape == (5, 6, 6)
    assert np.abs(m - m_mj).max() <= INVERSE_REL * np.abs(m_mj).max()
    for k in range(5):
        # Symmetric positive definite, and tau = M qdd + b(q, qd) with
        # b = g at rest.
        assert np.allclose(m[k], m[k].T, rtol=0, atol=1e-12 * np.abs(m[k]).max())
        assert np.linalg.eigvalsh(m_mj[k]).min() > 0
        b = r.bias(q[k], qd[k])
        assert np.abs(m[k] @ qdd[k] + b - tau[k]).max() <= INVERSE_REL * scale
        g = r.gravity(q[k])
        assert np.abs(r.bias(q[k], np.zeros(6)) - g).max() == 0.0
    # The base joint's axis is vertical: gravity does no work on it.
    assert abs(r.gravity(q[0])[0]) <= 1e-12 * np.abs(r.gravity(q[0])).max()


def test_inverse_dynamics_equals_the_command_line(tmp_path):
    """`armbond inverse` writes q, qd, qdd and both engines' torques along
    MuJoCo's motion; the package gives the same numbers for those states
    (no drive file: no rotor, so link torques and joint forces are one)."""
    csv_path = tmp_path / "inverse.csv"
    run = cli("inverse", "--urdf", str(ur5()), "--out", str(csv_path), "--every", "500")
    assert run.returncode == 0, run.stderr
    r = armbond.Robot.from_urdf(ur5())
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) > 5
    for row in rows:
        col = lambda kind: [float(row[f"{kind}.{j}"]) for j in r.joint_names]  # noqa: E731
        q, qd, qdd = col("q"), col("qd"), col("qdd")
        assert r.inverse_dynamics(q, qd, qdd).tolist() == col("tau_bondgraph")
        # mj_inverse's force less the armature term, as the CLI writes it;
        # the UR5 has no armature.
        assert r.inverse_dynamics(q, qd, qdd, engine="mujoco").tolist() == col("tau_mujoco")


def test_inverse_dynamics_against_pinocchio():
    pin = pytest.importorskip("pinocchio", reason="Pinocchio is not installed (pip install pin)")
    path = ur5()
    model = pin.buildModelFromUrdf(str(path))
    model.gravity.linear = np.array([0.0, 0.0, -9.80665])
    data = model.createData()
    r = armbond.Robot.from_urdf(path)
    names = list(model.names)[1:]
    assert sorted(names) == sorted(r.joint_names)
    assert model.nq == model.nv == r.nq, "every UR5 joint is revolute with one coordinate"
    order = [names.index(j) for j in r.joint_names]
    q, qd, qdd = configurations(r.nq, 8, seed=11)
    for k in range(8):
        ours = r.inverse_dynamics(q[k], qd[k], qdd[k])
        perm = np.empty(r.nq)
        pq, pv, pa = (np.empty(r.nq) for _ in range(3))
        pq[order], pv[order], pa[order] = q[k], qd[k], qdd[k]
        theirs = pin.rnea(model, data, pq, pv, pa)[order]
        assert np.abs(ours - theirs).max() <= INVERSE_REL * np.abs(theirs).max()
        perm = pin.crba(model, data, pq)
        perm = np.triu(perm) + np.triu(perm, 1).T
        m = r.mass_matrix(q[k])
        assert np.abs(m - perm[np.ix_(order, order)]).max() <= INVERSE_REL * np.abs(m).max()


def test_to_mjcf_is_the_command_lines(tmp_path):
    run = cli("mjcf", "--urdf", str(ur5()), "--out-dir", str(tmp_path))
    assert run.returncode == 0, run.stderr
    (written,) = tmp_path.glob("*.xml")
    assert armbond.Robot.from_urdf(ur5()).to_mjcf() == written.read_text()


def test_verify_report_is_the_command_lines(tmp_path):
    cli_json = tmp_path / "cli.json"
    run = cli("verify", "--urdf", str(TWO_LINK), "--model", str(TWO_LINK_MODEL), "--json", str(cli_json),
              "--no-rrd", "--no-plots", "--out", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    rep = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL)
    assert rep.passed and rep.exit_code == 0
    assert rep.to_json() == cli_json.read_text()
    assert len(rep.cases) == 6
    assert any("gravity" in text for _, text in rep.messages)
    # The arrays are the ones compared: their largest difference is the
    # report's, for every signal of every case.
    for case in rep.cases.values():
        n = len(case.bondgraph["e"])
        assert len(case.t) == len(case.mujoco["e"]) >= n > 1000
        for s in case.result["signals"]:
            diff = np.abs(case.mujoco[s["signal"]][:n] - case.bondgraph[s["signal"]]).max()
            assert diff == s["max_abs"], (case.name, s["signal"])
            assert case.units[s["signal"]] == s["unit"]


def test_verify_ur5_gives_the_command_lines_verdicts_and_figures(tmp_path):
    cli_json = tmp_path / "cli.json"
    run = cli("verify", "--urdf", str(ur5()), "--json", str(cli_json), "--no-rrd", "--no-plots",
              "--out", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    rep = armbond.verify(urdf=ur5(), rrd=False, plots=False, signals=False)
    assert rep.to_json() == cli_json.read_text()
    assert all(c.mujoco == {} and c.bondgraph == {} for c in rep.cases.values())
    assert rep.passed and all(c.passed for c in rep.cases.values())


def test_failing_model_names_its_breach(tmp_path):
    """A user's model that is wrong fails as on the command line (exit 1),
    and the case says which signal left its tolerance first."""
    robot, drives = ROOT / "urdf" / "picking_arm_harvest.urdf", ROOT / "urdf" / "picking_arm_drives.toml"
    run = cli("verify", "--urdf", str(robot), "--drives", str(drives), "--model", str(POINT_MASS_MODEL),
              "--drive", "closed", "--json", "-", "--no-rrd", "--no-plots", "--out", str(tmp_path / "run"))
    rep = armbond.verify(urdf=robot, drives=drives, model=POINT_MASS_MODEL, drive="closed")
    assert not rep.passed and rep.exit_code == 1
    bad = rep.failed()
    assert bad and all(c.first_breach is not None for c in bad)
    signal_name, t = bad[0].first_breach
    assert signal_name in bad[0].mujoco and t >= 0
    assert run.returncode == rep.exit_code == 1, run.stderr
    assert json.loads(run.stdout)["cases"] == json.loads(rep.to_json())["cases"]


def test_out_writes_a_run_directory_and_none_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rep = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL, motion="shoulder")
    assert rep.run_dir is None and list(tmp_path.iterdir()) == []
    out = tmp_path / "run"
    rep = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL, motion="shoulder", out=out)
    assert Path(rep.run_dir) == out
    assert (out / "report.json").read_text() == rep.to_json()
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["pass"] is True
    assert sorted(p.name for p in (out / "rrd").iterdir()) == sorted(f"{c}.rrd" for c in rep.cases)
    assert len(list((out / "plots").iterdir())) == len(rep.cases)
    # An earlier result is not clobbered.
    with pytest.raises(armbond.InputError, match="already holds files"):
        armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL, motion="shoulder", out=out)


def test_errors_are_the_command_lines_messages(tmp_path):
    missing = tmp_path / "no_such.urdf"
    run = cli("verify", "--urdf", str(missing))
    assert run.returncode == 2
    message = run.stderr.strip().removeprefix("error: ")
    with pytest.raises(armbond.InputError) as e:
        armbond.verify(urdf=missing)
    assert str(e.value) == message
    assert isinstance(e.value, armbond.Error)
    with pytest.raises(armbond.InputError) as e:
        armbond.Robot.from_urdf(missing)
    assert str(missing) in str(e.value)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>")
    with pytest.raises(armbond.InputError, match="bad.urdf"):
        armbond.Robot.from_urdf(bad)
    with pytest.raises(armbond.InputError, match="motion"):
        armbond.verify(urdf=TWO_LINK, motion="no_such_motion")
    with pytest.raises(ValueError, match="drive="):
        armbond.verify(urdf=TWO_LINK, drive="sideways")
    with pytest.raises(armbond.InputError, match="urdf="):
        armbond.verify(model=TWO_LINK_MODEL)
    r = armbond.Robot.from_urdf(TWO_LINK)
    with pytest.raises(ValueError, match="q has 3 entries; the robot has 2 joints"):
        r.mass_matrix([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"qd\[1\] is NaN"):
        r.inverse_dynamics([0, 0], [0, float("nan")], [0, 0])
    with pytest.raises(ValueError, match="engine="):
        r.gravity([0, 0], engine="drake")


def test_simulation_error_from_an_unstable_step():
    g = armbond.BondGraph.from_file(ROOT / "tests" / "models" / "dc_motor_gearbox.toml")
    with pytest.raises(armbond.SimulationError, match="stab"):
        g.simulate(0.1, integrator="euler", dt=1.0, samples=10)


def test_bond_graph_simulation_is_the_command_lines(tmp_path):
    model = ROOT / "tests" / "models" / "dc_motor_gearbox.toml"
    out = tmp_path / "series.csv"
    run = cli("graph", str(model), "--simulate", "0.5", "--samples", "50", "--csv", str(out),
              "--dot", str(tmp_path / "g.dot"))
    assert run.returncode == 0, run.stderr
    g = armbond.BondGraph.from_file(model)
    assert g.to_dot() == (tmp_path / "g.dot").read_text()
    assert len(g.states) == len(g.initial) > 0
    sim = g.simulate(0.5, samples=50)
    reader = csv.reader(out.open())
    header = next(reader)
    rows = np.array([[float(x) for x in r] for r in reader])
    assert [f"{c} ({sim.units[c]})" for c in sim.columns] == header
    for k, c in enumerate(sim.columns):
        assert sim[c].tolist() == rows[:, k].tolist(), c
    led = sim.ledger
    supplied = sum(v for _, v in led["supplied"])
    dissipated = sum(v for _, v in led["dissipated"])
    stored = sum(v for _, v in led["stored_end"]) - sum(v for _, v in led["stored_start"])
    assert abs(supplied - dissipated - stored) <= 1e-8 * max(abs(supplied), 1.0)


def test_robot_bond_graph_is_the_generated_one():
    r = armbond.Robot.from_urdf(TWO_LINK)
    g = r.bond_graph()
    assert len(g.states) >= 2 and any(k == "MTF" or k == "I" for _, k in g.elements)
    sim = g.simulate(0.2, samples=20, integrator="rk4", dt=1e-4)
    # Released at rest, the arm falls: gravity (a source in the graph)
    # supplies what the inertias store and the joints dissipate.
    assert sim.t[-1] == pytest.approx(0.2)
    led = sim.ledger
    assert sum(v for _, v in led["stored_start"]) == 0.0
    stored = sum(v for _, v in led["stored_end"])
    assert stored > 0
    supplied = sum(v for _, v in led["supplied"])
    dissipated = sum(v for _, v in led["dissipated"])
    assert abs(supplied - dissipated - stored) <= 1e-9 * supplied


def test_keyboard_interrupt_stops_a_run_and_keeps_only_what_finished(tmp_path):
    # Python's own Ctrl-C handler, whatever this process inherited: a shell
    # that starts a job in the background sets SIGINT to ignored, and then
    # Python installs no handler and the signal below would do nothing.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _interrupt_a_long_run(tmp_path)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupt_a_long_run(tmp_path):
    out = tmp_path / "run"
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        # Seconds of work at a step ten times finer than the default (6.7 s
        # here, one run), interrupted after one.
        armbond.verify(urdf=ur5(), dt=1e-4, out=out)
    stopped = time.monotonic() - start
    timer.join()
    # What finished before the signal is kept, in a report marked
    # incomplete (the command line's behaviour); with none finished,
    # nothing is written.
    if out.exists():
        report = json.loads((out / "report.json").read_text())
        done = report["incomplete"]["finished"]
        assert done >= 1 and report["incomplete"]["not_finished"], report["incomplete"]
        assert report["pass"] is False
        assert sorted(p.stem for p in (out / "rrd").iterdir()) == sorted(c["name"] for c in report["cases"])
    # The raise shows the run stopped before its end; this bounds the wait.
    assert stopped < 30, stopped


def test_runs_release_the_gil_and_run_concurrently():
    alone = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL).to_json()
    results: dict[int, str] = {}

    def work(k: int) -> None:
        results[k] = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL).to_json()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    # While both run, this thread keeps running Python: each tick needs the
    # GIL, which the runs would otherwise hold throughout.
    ticks = 0
    while any(t.is_alive() for t in threads):
        time.sleep(0.005)
        ticks += 1
    for t in threads:
        t.join()
    assert results == {0: alone, 1: alone}
    assert ticks >= 5, ticks


def test_progress_callback_sees_every_case():
    seen = []
    rep = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL, progress=lambda w, d, n: seen.append((w, d, n)))
    assert seen[0] == ("verify: cases", 0, len(rep.cases))
    assert seen[-1] == ("verify: cases", len(rep.cases), len(rep.cases))


def test_paper_report_is_the_command_lines(tmp_path):
    # Without the sensitivity study (it doubles the time).
    run = cli("paper", "--sensitivity", "0", "--json", str(tmp_path / "paper.json"), "--out", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    ours, theirs = armbond.paper.report(sensitivity=0), json.loads((tmp_path / "paper.json").read_text())
    # The figure's path is the run directory's there; the package writes none.
    assert theirs.pop("figure6").endswith("figure6.png") and ours.pop("figure6") == "figure6.png"
    assert ours == theirs


def test_docs_python_example_runs(tmp_path, monkeypatch):
    """docs/python.md's example, executed as a user would paste it."""
    text = (ROOT / "docs" / "python.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks
    monkeypatch.chdir(ROOT)
    env = {"__name__": "__docs__"}
    for b in blocks:
        exec(compile(b, "docs/python.md", "exec"), env)  # noqa: S102


def test_shards_partition_the_cases_and_merge_as_on_the_command_line(tmp_path):
    whole = armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL)
    parts = [armbond.verify(urdf=TWO_LINK, model=TWO_LINK_MODEL, shard=f"{i}/4", out=tmp_path / f"s{i}") for i in range(4)]
    names = [n for p in parts for n in p.cases]
    assert sorted(names) == sorted(whole.cases) and len(names) == len(whole.cases)
    merged = tmp_path / "merged.json"
    run = cli("merge", *(str(tmp_path / f"s{i}") for i in range(4)), "--json", str(merged), "--out", str(tmp_path / "m"))
    assert run.returncode == 0, run.stderr
    assert merged.read_text() == whole.to_json()
    with pytest.raises(armbond.InputError, match="shard"):
        armbond.verify(urdf=TWO_LINK, shard="4/4")


def panda() -> Path:
    return published("panda_description/urdf/panda.urdf")


def test_a_mimic_robot_verifies_and_lock_welds_its_gripper():
    # The Panda's second finger mimics the first: verified against MuJoCo
    # extrapolated to exact constraints; locking the first finger welds both.
    rep = armbond.verify(urdf=panda(), motion="panda_finger_joint1", rrd=False, plots=False, signals=False)
    assert rep.passed, rep.messages
    soft = [s for c in rep.cases.values() for s in c.result["signals"] if "constraint_softness" in s]
    assert soft, "the mimic constraint's softness is measured"
    locked = armbond.verify(
        urdf=panda(), motion="panda_joint2", lock=["panda_finger_joint1=0.02"], rrd=False, plots=False, signals=False
    )
    assert locked.passed, locked.messages
    assert all("constraint_softness" not in s for c in locked.cases.values() for s in c.result["signals"])
    assert any("locked" in text for _, text in locked.messages), locked.messages
    with pytest.raises(armbond.InputError, match="lock"):
        armbond.verify(urdf=panda(), lock="panda_finger_joint1")


def test_verify_in_both_mujoco_versions_is_the_command_lines(tmp_path):
    cli_json = tmp_path / "cli.json"
    run = cli("verify", "--urdf", str(TWO_LINK), "--mujoco", "all", "--json", str(cli_json),
              "--no-rrd", "--no-plots", "--out", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    rep = armbond.verify(urdf=TWO_LINK, mujoco="all", rrd=False, plots=False, signals=False)
    assert rep.passed
    assert rep.to_json() == cli_json.read_text()
    report = json.loads(rep.to_json())
    assert report["provenance"]["mujoco"] == "2.2.2, 4.1.0"
    assert {n.split("-mujoco-")[1].split("-")[0] for n in rep.cases} == {"2.2.2", "4.1.0"}
    (diff,) = report["mujoco_versions"]
    assert diff["pass"] and diff["mass_matrix"]["relative"] < 1e-12
    with pytest.raises(armbond.InputError, match="2.2, 4.1 or all"):
        armbond.verify(urdf=TWO_LINK, mujoco="3.12")
