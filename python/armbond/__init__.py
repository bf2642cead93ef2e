"""armbond from Python: bond-graph models of robots checked against MuJoCo.

The same library as the ``armbond`` command line, with numpy arrays in and
out::

    import armbond
    robot = armbond.Robot.from_urdf("ur5_robot.urdf")
    tau = robot.inverse_dynamics(q, qd, qdd)             # the bond graph
    tau_mj = robot.inverse_dynamics(q, qd, qdd, engine="mujoco")
    report = armbond.verify(urdf="ur5_robot.urdf")
    report.passed, report.cases["all_joints-closed-matched"].mujoco["q.shoulder_pan_joint"]

Runs release the GIL (Python threads run beside them) and stop on Ctrl-C
with ``KeyboardInterrupt`` (a ``verify`` with ``out=`` keeps the cases it
finished there, in a report marked ``incomplete``, as the command line
does). Errors are :class:`Error` subclasses whose
messages are the command line's. Nothing prints; warnings and notes are in
each result's ``messages``, and progress goes to ``progress=`` when given.
Files are written only where ``out=`` says (a run directory as the command
line writes it: report.json, run.json, rrd/, plots/).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from typing import Callable, Mapping, Optional, Sequence, Union

import numpy as np

from . import _armbond
from ._armbond import Error, InputError, SimulationError

__all__ = [
    "BondGraph",
    "Case",
    "Error",
    "InputError",
    "Report",
    "Robot",
    "Simulation",
    "SimulationError",
    "paper",
    "verify",
    "versions",
]

PathLike = Union[str, "os.PathLike[str]"]
Progress = Union[bool, Callable[[str, int, Optional[int]], None], None]


def versions() -> dict[str, str]:
    """armbond's version and the MuJoCo library's it loaded."""
    return dict(_armbond.versions())


def _path(p: Optional[PathLike]) -> Optional[str]:
    return None if p is None else os.fspath(p)


def _floats(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim not in (1, 2):
        raise ValueError(f"{name} must be a vector or a stack of vectors (one per row), got shape {a.shape}")
    return a


def _rows(f, *arrays: np.ndarray) -> np.ndarray:
    """``f`` on vectors, or row by row on stacks of them."""
    if all(a.ndim == 1 for a in arrays):
        return np.asarray(f(*(a.tolist() for a in arrays)), dtype=np.float64)
    n = {len(a) for a in arrays if a.ndim == 2}
    if len(n) != 1 or any(a.ndim == 1 for a in arrays):
        raise ValueError("stacked arguments must all be 2-D with the same number of rows")
    return np.stack([np.asarray(f(*(a[k].tolist() for a in arrays)), dtype=np.float64) for k in range(n.pop())])


class Robot:
    """A robot read from a URDF: MuJoCo's model and armbond's generated bond
    graph, each compiled once.

    Every dynamics function takes ``engine="bondgraph"`` (the default) or
    ``engine="mujoco"``, vectors in the order of :attr:`joint_names`, or
    stacks of them (one configuration per row). Forces are generalized
    joint forces (N m, or N at a prismatic joint) with rotor inertia
    included, ``M(q) qdd + b(q, qd)``, as ``mj_inverse`` gives them and as
    Pinocchio's RNEA does with the armature set; without a drive file there
    is no rotor and they are the link torques that ``armbond inverse``
    writes (which are these less ``Je N^2 qdd``).
    """

    def __init__(self, inner: _armbond.Robot):
        self._r = inner

    @staticmethod
    def from_urdf(path: PathLike, drives: Optional[PathLike] = None, gravity: float = 9.80665) -> "Robot":
        """Reads a URDF and an optional drive file as ``armbond verify
        --urdf`` does; ``gravity`` in m/s^2 along world -z (standard
        gravity by default; Pinocchio's default is 9.81)."""
        return Robot(_armbond.Robot.from_urdf(os.fspath(path), _path(drives), float(gravity)))

    @property
    def name(self) -> str:
        """The URDF's file stem."""
        return self._r.name

    @property
    def joint_names(self) -> list[str]:
        """The moving joints, in vector order."""
        return self._r.joint_names

    @property
    def nq(self) -> int:
        """The number of moving joints."""
        return len(self._r.joint_names)

    @property
    def messages(self) -> list[tuple[str, str]]:
        """Warnings and notes from reading the robot, as (level, text)."""
        return self._r.messages

    def mass_matrix(self, q, engine: str = "bondgraph") -> np.ndarray:
        """The joint-space mass matrix M(q), kg m^2 (rotor inertias on the
        diagonal): (n, n), or (k, n, n) for k configurations."""
        n = self.nq
        q = _floats("q", q)
        m = _rows(lambda qq: self._r.mass_matrix(qq, engine), q)
        return m.reshape((n, n) if q.ndim == 1 else (len(q), n, n))

    def inverse_dynamics(self, q, qd, qdd, engine: str = "bondgraph") -> np.ndarray:
        """The joint forces ``M(q) qdd + b(q, qd)`` that give accelerations
        ``qdd`` at ``q``, ``qd`` (damping and friction included)."""
        return _rows(
            lambda a, b, c: self._r.inverse_dynamics(a, b, c, engine),
            _floats("q", q),
            _floats("qd", qd),
            _floats("qdd", qdd),
        )

    def bias(self, q, qd, engine: str = "bondgraph") -> np.ndarray:
        """``b(q, qd)``: Coriolis, centrifugal, gravity, damping and friction
        forces, the inverse dynamics at zero acceleration."""
        q, qd = _floats("q", q), _floats("qd", qd)
        return self.inverse_dynamics(q, qd, np.zeros_like(q), engine)

    def gravity(self, q, engine: str = "bondgraph") -> np.ndarray:
        """``g(q)``: the joint forces that hold the robot still at ``q``."""
        q = _floats("q", q)
        return self.inverse_dynamics(q, np.zeros_like(q), np.zeros_like(q), engine)

    def to_mjcf(self) -> str:
        """The MJCF that MuJoCo simulates (loads in the user's own
        ``mujoco.MjModel.from_xml_string``)."""
        return self._r.to_mjcf()

    def bond_graph(self) -> "BondGraph":
        """The generated bond graph, at rest at the first sweep's start."""
        return BondGraph(self._r.bond_graph())

    def describe(self) -> str:
        """Sizes and the storage rule's choice per joint."""
        return self._r.describe()

    def __repr__(self) -> str:
        return f"<armbond.Robot {self.name}: {self.nq} joints>"


@dataclass
class Simulation:
    """A bond graph's run: every state, bond effort and flow, and the
    ledger's accounts, sampled over time."""

    t: np.ndarray
    """Sample times, s."""
    columns: dict[str, np.ndarray]
    """Each column by name (``state.<name>``, ``e.<bond>``, ``f.<bond>``, ...)."""
    units: dict[str, str]
    """Each column's unit."""
    ledger: dict
    """Energy per source, resistor and storage element, J (supplied,
    dissipated, stored_start, stored_end: lists of (name, J))."""
    scheme: str
    """The integrator."""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


class BondGraph:
    """A compiled bond graph: a model file, or a robot's generated graph."""

    def __init__(self, inner: _armbond.BondGraph):
        self._g = inner

    @staticmethod
    def from_file(path: PathLike) -> "BondGraph":
        """Reads and compiles a model file (docs/model-file.md)."""
        return BondGraph(_armbond.BondGraph.from_file(os.fspath(path)))

    @property
    def elements(self) -> list[tuple[str, str]]:
        """(name, kind) of every element."""
        return self._g.elements

    @property
    def bonds(self) -> list[tuple[str, str, str]]:
        """(name, from element, to element) of every bond."""
        return self._g.bonds

    @property
    def states(self) -> list[str]:
        """The state names, in state order."""
        return self._g.states

    @property
    def inputs(self) -> list[str]:
        """The inputs ``simulate(inputs=...)`` sets."""
        return self._g.inputs

    @property
    def initial(self) -> np.ndarray:
        """The initial state."""
        return np.asarray(self._g.initial, dtype=np.float64)

    def describe(self) -> str:
        """The structure as ``armbond graph`` prints it."""
        return self._g.describe()

    def to_dot(self) -> str:
        """Graphviz DOT."""
        return self._g.to_dot()

    def simulate(
        self,
        t_end: float,
        inputs: Optional[Mapping[str, float]] = None,
        samples: int = 1000,
        integrator: str = "dopri5",
        dt: float = 1e-4,
        rtol: float = 1e-10,
        max_steps: int = 10_000_000,
    ) -> Simulation:
        """Runs from the initial state for ``t_end`` s with constant
        ``inputs``, sampled ``samples`` times after t = 0, as ``armbond
        graph FILE --simulate`` does (``integrator``: dopri5 at ``rtol``, or
        rk4 / euler at step ``dt``)."""
        d = self._g.simulate(
            float(t_end),
            None if inputs is None else [(k, float(v)) for k, v in inputs.items()],
            int(samples),
            integrator,
            float(dt),
            float(rtol),
            int(max_steps),
        )
        data = np.frombuffer(d["data"], dtype="<f8").reshape(d["rows"], len(d["columns"]))
        cols = {c: data[:, k] for k, c in enumerate(d["columns"])}
        return Simulation(
            t=cols["t"],
            columns=cols,
            units=dict(zip(d["columns"], d["units"])),
            ledger=json.loads(d["ledger"]),
            scheme=d["scheme"],
        )

    def __repr__(self) -> str:
        return f"<armbond.BondGraph: {len(self.elements)} elements, {len(self.bonds)} bonds, {len(self.states)} states>"


@dataclass
class Case:
    """One case of a verify: its verdict and both engines' signals, every
    step."""

    name: str
    passed: bool
    first_breach: Optional[tuple[str, float]]
    """The signal that first left its tolerance beyond round-off, and when (s)."""
    t: np.ndarray
    """MuJoCo's sample times, s."""
    mujoco: dict[str, np.ndarray]
    """MuJoCo's signals by name: ``q.<joint>``, ``qd.``, ``qdd.``, ``i.``,
    ``u.``, ``tau.``, ``p.`` and ``e``."""
    bondgraph: dict[str, np.ndarray]
    """The bond graph's (fewer samples when an open-loop replay stopped)."""
    units: dict[str, str]
    result: dict = field(repr=False)
    """The case as report.json gives it: each signal's largest difference,
    tolerance and first breach, the energy ledger."""


@dataclass
class Report:
    """A verify's outcome, as the command line's report."""

    passed: bool
    exit_code: int
    """0 when every case passes, 1 when one fails (as ``armbond verify``)."""
    cases: dict[str, Case]
    messages: list[tuple[str, str]]
    run_dir: Optional[str]
    """The run directory written, when ``out=`` was given."""
    _json: str = field(repr=False)

    def to_json(self) -> str:
        """The report, equal to the command line's report.json."""
        return self._json

    def failed(self) -> list[Case]:
        """The cases that failed."""
        return [c for c in self.cases.values() if not c.passed]


def _print_progress(what: str, done: int, total: Optional[int]) -> None:
    print(f"armbond: {what} {done}/{total if total is not None else '?'}", file=sys.stderr)


def verify(
    *,
    urdf: Optional[PathLike] = None,
    model: Optional[PathLike] = None,
    drives: Optional[PathLike] = None,
    motions: Optional[PathLike] = None,
    dt: Optional[float] = None,
    integrator: str = "rk4",
    gravity: Optional[float] = None,
    tolerances: Optional[PathLike] = None,
    params: Optional[PathLike] = None,
    bondgraph_params: Optional[PathLike] = None,
    six_dof: Optional[str] = None,
    mode: str = "all",
    motion: str = "all",
    drive: str = "all",
    reference: bool = False,
    out: Optional[PathLike] = None,
    force: bool = False,
    rrd: bool = True,
    plots: bool = True,
    log_hz: float = 50.0,
    signals: bool = True,
    shard: Optional[str] = None,
    progress: Progress = None,
    lock: Optional[Sequence[str]] = None,
    mujoco: str = "2.2",
) -> Report:
    """``armbond verify``: every case of the robot through MuJoCo and the
    bond graph, every signal compared at every step.

    The arguments are the command's flags (``motions`` is ``--trajectory``,
    ``model`` your bond-graph model file of the ``urdf`` robot); with no
    ``urdf`` the built-in arm is verified (``six_dof="default"``: the whole
    6-DOF arm). ``out`` names a run directory to write as the command line
    does (report.json, run.json and, unless ``rrd`` / ``plots`` is False,
    the recordings and plots); without it nothing is written.
    ``signals``: keep both engines' signals of every case as arrays (16
    bytes per signal and step of each case, both engines; about 5 n + 1
    signals for n joints, more with drives); False keeps only the verdicts
    and the report, and each case's ``mujoco`` and ``bondgraph`` are empty.
    ``shard``: ``"i/n"`` runs only shard i (from 0) of n of the case matrix,
    as ``verify --shard``; ``armbond merge`` joins the shards' run
    directories.
    ``progress``: True for a line per case on standard error, or a callable
    ``progress(what, done, total)``.
    ``lock``: joints to weld where they stand, as ``verify --lock``
    (``["finger"]`` at its rest, ``["wrist=0.3"]`` at 0.3 rad or m).
    ``mujoco``: the MuJoCo version, as ``verify --mujoco``: ``"2.2"`` (the
    default), ``"4.1"``, or ``"all"`` (each case in each version, then the
    versions compared with each other: the report's ``mujoco_versions``).
    """
    cb = _print_progress if progress is True else (progress or None)
    if isinstance(lock, str):
        raise InputError("lock= takes a list of joints, e.g. lock=[\"finger=0.02\"]")
    d = _armbond.verify(
        urdf=_path(urdf),
        model=_path(model),
        drives=_path(drives),
        motions=_path(motions),
        dt=None if dt is None else float(dt),
        integrator=integrator,
        gravity=None if gravity is None else float(gravity),
        tolerances=_path(tolerances),
        params=_path(params),
        bondgraph_params=_path(bondgraph_params),
        six_dof=six_dof,
        mode=mode,
        motion=motion,
        drive=drive,
        reference=bool(reference),
        out=_path(out),
        force=bool(force),
        rrd=bool(rrd),
        plots=bool(plots),
        log_hz=float(log_hz),
        signals=bool(signals),
        shard=shard,
        progress=cb,
        lock=None if lock is None else [str(x) for x in lock],
        mujoco=str(mujoco),
    )
    report = json.loads(d["report"])
    by_name = {c["name"]: c for c in report["cases"]}
    cases = {}
    for c in d["cases"]:
        names = c["signals"]

        def arrays(key: str) -> dict[str, np.ndarray]:
            if not signals:
                return {}
            a = np.frombuffer(c[key], dtype="<f8").reshape(c[f"{key}_rows"], len(names))
            return {s: a[:, k] for k, s in enumerate(names)}

        cases[c["name"]] = Case(
            name=c["name"],
            passed=c["passed"],
            first_breach=c["first_breach"],
            t=np.frombuffer(c["mujoco_t"], dtype="<f8"),
            mujoco=arrays("mujoco"),
            bondgraph=arrays("bondgraph"),
            units=dict(zip(names, c["units"])),
            result=by_name[c["name"]],
        )
    return Report(
        passed=d["passed"],
        exit_code=d["exit_code"],
        cases=cases,
        messages=d["messages"],
        run_dir=None if d["run_dir"] is None else os.fspath(d["run_dir"]),
        _json=d["report"],
    )


class paper:
    """The paper's studies (Xie et al., Agriculture 2026, 16(1), 14)."""

    @staticmethod
    def report(params: Optional[PathLike] = None, sensitivity: float = 0.2) -> dict:
        """``armbond paper``: Tables 5 and 6 against the model, the energy
        split and the sensitivity study, as its paper.json."""
        return json.loads(_armbond.paper_report(_path(params), float(sensitivity)))
