//! `armbond._armbond`: the Python extension, a thin adapter over the
//! `armbond` library (the same functions the command line runs). It
//! converts arguments, runs the library with the GIL released on a worker
//! thread (the calling thread checks Python's signals meanwhile, so Ctrl-C
//! raises `KeyboardInterrupt` and stops the run), and hands back plain
//! values: lists, strings, and float64 buffers that the pure-Python layer
//! (`python/armbond/__init__.py`) wraps as numpy arrays without copying.
//! Nothing here prints; messages are collected and returned.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use armbond::bondgraph::file::{self as model_file, ModelFile};
use armbond::bondgraph::integrate::{DEFAULT_MAX_STEPS, FixedScheme};
use armbond::bondgraph::run::{self as graph_run, GraphRunError, Request, Stepping};
use armbond::bondgraph::simulate::System;
use armbond::cli::common::{FixedArg, ModeArg, RunOut};
use armbond::cli::verify::{self as verify_cmd, DriveArg};
use armbond::harness::scenario::{STANDARD_GRAVITY, Scenario, UrdfSettings};
use armbond::mujoco::Data;
use armbond::run::progress::{Level, Sink};
use armbond::run::{RunContext, Verbosity};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

create_exception!(
    armbond,
    Error,
    PyException,
    "An armbond error; the message is the command line's."
);
create_exception!(
    armbond,
    InputError,
    Error,
    "An input was refused before any run: a file unreadable, malformed or naming what does not exist, or an argument out of range."
);
create_exception!(
    armbond,
    SimulationError,
    Error,
    "An engine failed during a run: a MuJoCo warning, a bond graph that became non-finite, a singular system."
);

/// The Python exception for a library error: `SimulationError` when an
/// engine failed during a run, `InputError` for everything refused before
/// one. The message is the command line's (`error: ...` without the
/// prefix).
fn py_error(e: &anyhow::Error) -> PyErr {
    use armbond::harness::engine::EngineError;
    use armbond::harness::verify::VerifyError;
    let text = armbond::cli::error_text(e);
    let during_run = e.chain().any(|c| {
        c.is::<EngineError>()
            || c.is::<VerifyError>()
            || matches!(
                c.downcast_ref::<GraphRunError>(),
                Some(
                    GraphRunError::Unstable { .. }
                        | GraphRunError::Integrate(_)
                        | GraphRunError::Series(_)
                )
            )
    });
    if during_run {
        SimulationError::new_err(text)
    } else {
        InputError::new_err(text)
    }
}

/// What a run tells its caller, kept for Python: warnings and notes in
/// order, and progress given to an optional callable
/// `progress(what, done, total)` (total `None` when not counted).
struct PySink {
    messages: Mutex<Vec<(String, String)>>,
    progress: Option<Py<PyAny>>,
    what: Mutex<String>,
    total: Mutex<Option<u64>>,
    done: AtomicU64,
}

impl PySink {
    fn new(progress: Option<Py<PyAny>>) -> PySink {
        PySink {
            messages: Mutex::new(Vec::new()),
            progress,
            what: Mutex::new(String::new()),
            total: Mutex::new(None),
            done: AtomicU64::new(0),
        }
    }

    fn report(&self) {
        let Some(cb) = &self.progress else { return };
        let what = self.what.lock().map(|w| w.clone()).unwrap_or_default();
        let total = self.total.lock().ok().and_then(|t| *t);
        let done = self.done.load(Ordering::Relaxed);
        Python::attach(|py| {
            if let Err(e) = cb.call1(py, (what, done, total)) {
                // A failing callback does not stop the run; Python shows
                // the error as it shows one raised in a destructor.
                e.write_unraisable(py, None);
            }
        });
    }

    fn messages(&self) -> Vec<(String, String)> {
        self.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

impl Sink for PySink {
    fn message(&self, level: Level, text: &str) {
        let level = match level {
            Level::Warning => "warning",
            Level::Note => "note",
            // Result lines and detail: the caller has the results.
            Level::Out | Level::Info | Level::Verbose => return,
        };
        if let Ok(mut m) = self.messages.lock() {
            m.push((level.to_owned(), text.to_owned()));
        }
    }
    fn begin(&self, what: &str, items: Option<u64>) {
        if let Ok(mut w) = self.what.lock() {
            what.clone_into(&mut w);
        }
        if let Ok(mut t) = self.total.lock() {
            *t = items;
        }
        self.done.store(0, Ordering::Relaxed);
        self.report();
    }
    fn item_done(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
        self.report();
    }
}

/// A run context for one call: its own sink, no command line.
fn context(progress: Option<Py<PyAny>>) -> (RunContext, Arc<PySink>) {
    let sink = Arc::new(PySink::new(progress));
    let mut ctx = RunContext::new(sink.clone());
    ctx.verbosity = Verbosity::Normal;
    (ctx, sink)
}

/// Runs `work` on a worker thread with the GIL released; meanwhile the
/// calling thread checks Python's signals every 50 ms. On a pending
/// signal's exception (Ctrl-C: `KeyboardInterrupt`) it sets the run's
/// interrupt, waits for the worker to stop (engines stop within 1000
/// steps, and no new case starts) and raises that exception. A panic in
/// the library is a `RuntimeError`, not an abort of the interpreter.
fn run_detached<T: Send>(
    py: Python<'_>,
    ctx: &RunContext,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    std::thread::scope(|s| {
        let handle = s.spawn(work);
        loop {
            py.detach(|| {
                for _ in 0..10 {
                    if handle.is_finished() {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            });
            if handle.is_finished() {
                break;
            }
            if let Err(e) = py.check_signals() {
                ctx.interrupt.store(true, Ordering::Relaxed);
                // The worker stops at its next check; its result (an
                // interruption) is dropped with what it had staged.
                let _ = py.detach(|| handle.join());
                return Err(e);
            }
        }
        handle
            .join()
            .map_err(|p| PyRuntimeError::new_err(format!("armbond panicked: {}", panic_text(&p))))
    })
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| (*s).to_owned()))
        .unwrap_or_else(|| "no message".into())
}

/// Little-endian float64 bytes of `values`, for `numpy.frombuffer`.
fn f64_bytes<'py>(py: Python<'py>, values: impl Iterator<Item = f64>) -> Bound<'py, PyBytes> {
    let mut b = Vec::new();
    for v in values {
        b.extend_from_slice(&v.to_le_bytes());
    }
    PyBytes::new(py, &b)
}

/// One of `values` by its command-line name, or a `ValueError` naming
/// the argument and the names there are.
fn choice<T: clap::ValueEnum + Clone>(arg: &str, given: &str) -> PyResult<T> {
    T::from_str(given, false).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_owned()))
            .collect();
        PyValueError::new_err(format!(
            "{arg}={given:?}: expected one of {}",
            names.join(", ")
        ))
    })
}

/// A vector argument of `n` finite numbers, or a `ValueError` naming it.
fn vector(arg: &str, v: Vec<f64>, n: usize) -> PyResult<Vec<f64>> {
    if v.len() != n {
        return Err(PyValueError::new_err(format!(
            "{arg} has {} entries; the robot has {n} joints",
            v.len()
        )));
    }
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{arg}[{k}] is {}; every entry must be finite",
            v[k]
        )));
    }
    Ok(v)
}

/// A robot read from a URDF: MuJoCo's model and the generated bond graph,
/// each compiled once.
#[pyclass(frozen, module = "armbond._armbond")]
struct Robot {
    scenario: Scenario,
    messages: Vec<(String, String)>,
}

#[derive(Clone, Copy, PartialEq)]
enum Engine {
    BondGraph,
    Mujoco,
}

fn engine(name: &str) -> PyResult<Engine> {
    match name {
        "bondgraph" => Ok(Engine::BondGraph),
        "mujoco" => Ok(Engine::Mujoco),
        _ => Err(PyValueError::new_err(format!(
            "engine={name:?}: expected \"bondgraph\" or \"mujoco\""
        ))),
    }
}

impl Robot {
    fn n(&self) -> usize {
        self.scenario.trusted().joints.len()
    }

    /// The generalized force at each joint, rotor inertia included:
    /// `M(q) qdd + b(q, qd)`.
    fn force(&self, e: Engine, q: &[f64], qd: &[f64], qdd: &[f64]) -> anyhow::Result<Vec<f64>> {
        let robot = self.scenario.trusted();
        match e {
            Engine::BondGraph => {
                let g = self.scenario.bond_graph();
                let mut ws = g.model.workspace();
                let link = g.inverse_dynamics(&mut ws, q, qd, qdd)?;
                Ok(link
                    .iter()
                    .enumerate()
                    .map(|(k, t)| t + robot.reflected_rotor_inertia(k) * qdd[k])
                    .collect())
            }
            Engine::Mujoco => {
                let (model, dofs) = self.mujoco_dofs()?;
                let mut data = Data::new(model);
                for (k, &(a, v)) in dofs.iter().enumerate() {
                    data.qpos_mut()[a] = q[k];
                    data.qvel_mut()[v] = qd[k];
                    data.qacc_mut()[v] = qdd[k];
                }
                data.inverse()?;
                Ok(dofs.iter().map(|&(_, v)| data.qfrc_inverse()[v]).collect())
            }
        }
    }

    /// MuJoCo's model and each joint's (qpos, dof) address.
    fn mujoco_dofs(&self) -> anyhow::Result<(&armbond::mujoco::Model, Vec<(usize, usize)>)> {
        let model = self.scenario.mujoco_model();
        let dofs = self
            .scenario
            .trusted()
            .joints
            .iter()
            .map(|j| {
                let id = model.joint_id(&j.name)?;
                Ok((model.joint_qpos_adr(id), model.joint_dof_adr(id)))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok((model, dofs))
    }

    fn mass_matrix_of(&self, e: Engine, q: &[f64]) -> anyhow::Result<Vec<f64>> {
        let n = self.n();
        match e {
            Engine::BondGraph => {
                // Column c: the force for a unit acceleration of joint c at
                // rest, less the force at rest.
                let zero = vec![0.0; n];
                let rest = self.force(e, q, &zero, &zero)?;
                let mut m = vec![0.0; n * n];
                for c in 0..n {
                    let mut a = zero.clone();
                    a[c] = 1.0;
                    let col = self.force(e, q, &zero, &a)?;
                    for r in 0..n {
                        m[r * n + c] = col[r] - rest[r];
                    }
                }
                Ok(m)
            }
            Engine::Mujoco => {
                let (model, dofs) = self.mujoco_dofs()?;
                let mut data = Data::new(model);
                for (k, &(a, _)) in dofs.iter().enumerate() {
                    data.qpos_mut()[a] = q[k];
                }
                data.forward()?;
                let full = data.full_mass_matrix();
                let nv = model.nv();
                let mut m = vec![0.0; n * n];
                for (r, &(_, vr)) in dofs.iter().enumerate() {
                    for (c, &(_, vc)) in dofs.iter().enumerate() {
                        m[r * n + c] = full[vr * nv + vc];
                    }
                }
                Ok(m)
            }
        }
    }
}

#[pymethods]
impl Robot {
    /// Reads a URDF (and a drive file), as `armbond verify --urdf` does.
    #[staticmethod]
    #[pyo3(signature = (path, drives=None, gravity=STANDARD_GRAVITY))]
    fn from_urdf(
        py: Python<'_>,
        path: PathBuf,
        drives: Option<PathBuf>,
        gravity: f64,
    ) -> PyResult<Robot> {
        let (ctx, sink) = context(None);
        let scenario = run_detached(py, &ctx, || -> anyhow::Result<Scenario> {
            let gravity = armbond::cli::common::parse_gravity(&gravity.to_string())
                .map_err(|e| anyhow::anyhow!("gravity: {e}"))?;
            let urdf = ctx.read("urdf", &path, armbond::robot::MAX_URDF_BYTES)?;
            let drives = drives
                .as_deref()
                .map(|d| ctx.read("drives", d, armbond::robot::drives::MAX_DRIVE_BYTES))
                .transpose()?;
            let settings = UrdfSettings {
                gravity,
                ..Default::default()
            };
            Ok(Scenario::from_sources(
                &urdf,
                drives.as_deref(),
                None,
                &settings,
                &ctx,
            )?)
        })?
        .map_err(|e| py_error(&e))?;
        Ok(Robot {
            scenario,
            messages: sink.messages(),
        })
    }

    /// The robot's name (the URDF's file stem).
    #[getter]
    fn name(&self) -> String {
        self.scenario.name().to_owned()
    }

    /// The moving joints, in the order of every vector.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.scenario.trusted().joint_names()
    }

    /// Warnings and notes from reading the robot, as (level, text).
    #[getter]
    fn messages(&self) -> Vec<(String, String)> {
        self.messages.clone()
    }

    /// Gravity along world -z, m/s^2.
    #[getter]
    fn gravity_magnitude(&self) -> f64 {
        self.scenario.options().gravity
    }

    /// `M(q) qdd + b(q, qd)` at each joint, N m or N.
    #[pyo3(signature = (q, qd, qdd, engine="bondgraph"))]
    fn inverse_dynamics(
        &self,
        q: Vec<f64>,
        qd: Vec<f64>,
        qdd: Vec<f64>,
        engine: &str,
    ) -> PyResult<Vec<f64>> {
        let e = self::engine(engine)?;
        let n = self.n();
        let (q, qd, qdd) = (
            vector("q", q, n)?,
            vector("qd", qd, n)?,
            vector("qdd", qdd, n)?,
        );
        self.force(e, &q, &qd, &qdd).map_err(|e| py_error(&e))
    }

    /// The joint-space mass matrix at `q`, row-major, rotor inertias
    /// included.
    #[pyo3(signature = (q, engine="bondgraph"))]
    fn mass_matrix(&self, q: Vec<f64>, engine: &str) -> PyResult<Vec<f64>> {
        let e = self::engine(engine)?;
        let q = vector("q", q, self.n())?;
        self.mass_matrix_of(e, &q).map_err(|e| py_error(&e))
    }

    /// The MJCF that MuJoCo simulates.
    fn to_mjcf(&self) -> String {
        self.scenario.mjcf().to_owned()
    }

    /// The generated bond graph, at rest at the first motion's start.
    fn bond_graph(&self) -> BondGraph {
        let g = self.scenario.bond_graph();
        BondGraph {
            model: g.model.clone(),
            initial: g.rest_state(&self.scenario.motions()[0].1.start()),
            file: None,
            label: format!("robot {}", self.scenario.name()),
        }
    }

    /// A description: sizes and the storage rule's choice per joint.
    fn describe(&self) -> String {
        self.scenario.bond_graph().describe()
    }
}

/// A compiled bond graph: from a model file, or a robot's generated graph.
#[pyclass(frozen, module = "armbond._armbond")]
struct BondGraph {
    model: armbond::bondgraph::Model,
    initial: Vec<f64>,
    file: Option<ModelFile>,
    label: String,
}

#[pymethods]
impl BondGraph {
    /// Reads and compiles a model file, as `armbond graph FILE` does.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<BondGraph> {
        let (ctx, _) = context(None);
        let read = || -> anyhow::Result<ModelFile> {
            let s = ctx.read("model", &path, model_file::MAX_FILE_BYTES)?;
            Ok(model_file::parse(&s.text, s.path())?)
        };
        let mf = read().map_err(|e| py_error(&e))?;
        Ok(BondGraph {
            model: mf.model.clone(),
            initial: mf.initial.clone(),
            label: path.display().to_string(),
            file: Some(mf),
        })
    }

    /// (name, kind) of every element; kinds as `Se`, `R`, `MTF`, `1`, ...
    #[getter]
    fn elements(&self) -> Vec<(String, String)> {
        self.model
            .graph()
            .elements()
            .iter()
            .map(|e| (e.name.clone(), e.kind.short().to_owned()))
            .collect()
    }

    /// (name, from element, to element) of every bond; power is positive
    /// from `from` to `to`.
    #[getter]
    fn bonds(&self) -> Vec<(String, String, String)> {
        let g = self.model.graph();
        let name =
            |p: armbond::bondgraph::graph::Port| g.elements()[p.element.index()].name.clone();
        g.bonds()
            .iter()
            .map(|b| (b.name.clone(), name(b.from), name(b.to)))
            .collect()
    }

    /// The state names, in state order.
    #[getter]
    fn states(&self) -> Vec<String> {
        self.model.states().iter().map(|s| s.name.clone()).collect()
    }

    /// The input names (sources set by `inputs=`).
    #[getter]
    fn inputs(&self) -> Vec<String> {
        self.model.graph().inputs().to_vec()
    }

    /// The initial state, in state order.
    #[getter]
    fn initial(&self) -> Vec<f64> {
        self.initial.clone()
    }

    /// The structure as `armbond graph` prints it.
    fn describe(&self) -> String {
        graph_run::describe(&self.model, &self.label, &self.initial)
    }

    /// The graph in Graphviz DOT.
    fn to_dot(&self) -> String {
        armbond::bondgraph::dot::to_dot(&self.model)
    }

    /// Runs the graph from its initial state, as `armbond graph
    /// --simulate` does: a dict with `columns`, `units`, `data` (float64
    /// bytes, row-major, `rows` rows), `ledger` (JSON) and `scheme`.
    #[pyo3(signature = (t_end, inputs=None, samples=1000, integrator="dopri5", dt=1e-4, rtol=1e-10, max_steps=DEFAULT_MAX_STEPS))]
    #[allow(clippy::too_many_arguments)]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        t_end: f64,
        inputs: Option<Vec<(String, f64)>>,
        samples: usize,
        integrator: &str,
        dt: f64,
        rtol: f64,
        max_steps: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let stepping = match integrator {
            "dopri5" => Stepping::Adaptive { rtol },
            "rk4" => Stepping::Fixed {
                kind: FixedScheme::Rk4,
                dt,
            },
            "euler" => Stepping::Fixed {
                kind: FixedScheme::Euler,
                dt,
            },
            _ => {
                return Err(PyValueError::new_err(format!(
                    "integrator={integrator:?}: expected \"dopri5\", \"rk4\" or \"euler\""
                )));
            }
        };
        let (ctx, _) = context(None);
        let req = Request {
            t_end,
            samples,
            stepping,
            max_steps,
            max_values: ctx.budget.recorded_values(),
        };
        let inputs = inputs.unwrap_or_default();
        let out = run_detached(py, &ctx, || -> Result<_, GraphRunError> {
            let mut sys = match &self.file {
                Some(mf) => mf.system(),
                None => System::new(&self.model),
            };
            graph_run::set_inputs(&mut sys, &inputs)?;
            let file = self.file.as_ref();
            let domain_of = |b: armbond::bondgraph::graph::BondId| {
                file.and_then(|mf| mf.domains.get(b.index()).copied().flatten())
            };
            graph_run::run(&mut sys, &self.initial, &req, &domain_of)
        })?;
        let out = out.map_err(|e| {
            use GraphRunError as G;
            match e {
                G::Unstable { .. } | G::Integrate(_) | G::Series(_) => {
                    py_error(&anyhow::Error::new(e))
                }
                other => PyValueError::new_err(other.to_string()),
            }
        })?;
        let d = PyDict::new(py);
        let s = &out.series;
        d.set_item(
            "columns",
            s.columns.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
        )?;
        d.set_item(
            "units",
            s.columns.iter().map(|c| c.unit.clone()).collect::<Vec<_>>(),
        )?;
        d.set_item("rows", s.rows.len())?;
        d.set_item("data", f64_bytes(py, s.rows.iter().flatten().copied()))?;
        d.set_item(
            "ledger",
            serde_json::to_string(&out.ledger)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?,
        )?;
        d.set_item("scheme", out.scheme)?;
        Ok(d)
    }
}

/// `armbond verify`: the same options, validated by the command's own
/// code, and the same report; returns a dict the Python layer wraps.
#[pyfunction]
#[pyo3(signature = (*, urdf=None, model=None, drives=None, motions=None, dt=None, integrator="rk4", gravity=None, tolerances=None, params=None, bondgraph_params=None, six_dof=None, mode="all", motion="all", drive="all", reference=false, out=None, force=false, rrd=true, plots=true, log_hz=50.0, signals=true, shard=None, progress=None, lock=None, mujoco="2.2"))]
#[allow(clippy::too_many_arguments)]
fn verify<'py>(
    py: Python<'py>,
    urdf: Option<PathBuf>,
    model: Option<PathBuf>,
    drives: Option<PathBuf>,
    motions: Option<PathBuf>,
    dt: Option<f64>,
    integrator: &str,
    gravity: Option<f64>,
    tolerances: Option<PathBuf>,
    params: Option<PathBuf>,
    bondgraph_params: Option<PathBuf>,
    six_dof: Option<String>,
    mode: &str,
    motion: &str,
    drive: &str,
    reference: bool,
    out: Option<PathBuf>,
    force: bool,
    rrd: bool,
    plots: bool,
    log_hz: f64,
    signals: bool,
    shard: Option<&str>,
    progress: Option<Py<PyAny>>,
    lock: Option<Vec<String>>,
    mujoco: &str,
) -> PyResult<Bound<'py, PyDict>> {
    if urdf.is_none() {
        for (name, given) in [
            ("model", model.is_some()),
            ("drives", drives.is_some()),
            ("motions", motions.is_some()),
            ("dt", dt.is_some()),
            ("gravity", gravity.is_some()),
            ("lock", lock.is_some()),
        ] {
            if given {
                return Err(InputError::new_err(format!(
                    "{name}= applies to a URDF robot: give urdf= too"
                )));
            }
        }
    }
    if urdf.is_some() && (params.is_some() || bondgraph_params.is_some() || six_dof.is_some()) {
        return Err(InputError::new_err(
            "urdf= verifies that robot: params=, bondgraph_params= and six_dof= are for the built-in arm",
        ));
    }
    if let Some(g) = gravity
        && let Err(e) = armbond::cli::common::parse_gravity(&g.to_string())
    {
        return Err(InputError::new_err(format!("gravity: {e}")));
    }
    let shard = shard
        .map(armbond::harness::shard::Shard::parse)
        .transpose()
        .map_err(|e| InputError::new_err(format!("shard: {e}")))?;
    let locks = lock
        .unwrap_or_default()
        .iter()
        .map(|l| armbond::cli::common::parse_lock(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| InputError::new_err(format!("lock: {e}")))?;
    let args = verify_cmd::Args {
        urdf,
        mjcf: None,
        locks,
        drives,
        trajectory: motions,
        dt,
        integrator: choice::<FixedArg>("integrator", integrator)?,
        model,
        gravity,
        params,
        bondgraph_params,
        tolerances,
        six_dof,
        mode: choice::<ModeArg>("mode", mode)?,
        motion: motion.to_owned(),
        drive: choice::<DriveArg>("drive", drive)?,
        reference,
        json: None,
        rrd_dir: None,
        no_rrd: !rrd,
        log_hz,
        plots_dir: None,
        no_plots: !plots,
        shard,
        mujoco: armbond::cli::common::parse_mujoco(mujoco)
            .map_err(|e| InputError::new_err(format!("mujoco: {e}")))?,
        motor: armbond::cli::converge::MotorArg::User,
        run: RunOut {
            out: out.clone(),
            force,
        },
    };
    let mut options = args.options().map_err(|e| py_error(&e))?;
    if out.is_none() {
        // No run directory: nothing is written.
        options.run = None;
        options.rrd_dir = None;
        options.plots_dir = None;
    }
    let (ctx, sink) = context(progress);
    let v = run_detached(py, &ctx, || verify_cmd::run(&options, &ctx, signals))?
        .map_err(|e| py_error(&e))?;
    let d = PyDict::new(py);
    d.set_item("passed", v.outcome == armbond::cli::Outcome::Pass)?;
    d.set_item("exit_code", v.outcome.code())?;
    d.set_item("report", &v.report)?;
    d.set_item("run_dir", v.run_dir.as_deref().map(Path::to_owned))?;
    d.set_item("messages", sink.messages())?;
    let cases = pyo3::types::PyList::empty(py);
    let none = armbond::harness::verify::Traces::default();
    for (k, ((c, _), r)) in v.cases.iter().zip(&v.results).enumerate() {
        let (traces, k) = (v.traces.get(k).unwrap_or(&none), *c);
        let specs = armbond::harness::compare::signals(v.scenarios[k].trusted());
        let c = PyDict::new(py);
        c.set_item("name", &r.name)?;
        c.set_item("passed", r.pass)?;
        c.set_item(
            "first_breach",
            r.failures().first().map(|(s, t)| (s.to_string(), *t)),
        )?;
        c.set_item(
            "signals",
            specs.iter().map(|s| s.name.clone()).collect::<Vec<_>>(),
        )?;
        c.set_item("units", specs.iter().map(|s| s.unit).collect::<Vec<_>>())?;
        for (key, run) in [("mujoco", &traces.mujoco), ("bondgraph", &traces.bondgraph)] {
            let getters: Vec<_> = specs.iter().map(|s| s.getter()).collect();
            let values = run.iter().flat_map(|s| getters.iter().map(move |g| g(s)));
            c.set_item(key, f64_bytes(py, values))?;
            c.set_item(format!("{key}_rows"), run.len())?;
            c.set_item(format!("{key}_t"), f64_bytes(py, run.iter().map(|s| s.t)))?;
        }
        cases.append(c)?;
    }
    d.set_item("cases", cases)?;
    Ok(d)
}

/// The paper's studies (`armbond paper`): the report as JSON.
#[pyfunction]
#[pyo3(signature = (params=None, sensitivity=0.2))]
fn paper_report(py: Python<'_>, params: Option<PathBuf>, sensitivity: f64) -> PyResult<String> {
    let (ctx, _) = context(None);
    run_detached(py, &ctx, || -> anyhow::Result<String> {
        let p = armbond::cli::common::params(&ctx, params.as_deref())?;
        let report =
            armbond::arm::report::Report::compute(&p, sensitivity, Path::new("figure6.png"), &ctx)?;
        Ok(serde_json::to_string_pretty(
            &report.json(&ctx.provenance()),
        )?)
    })?
    .map_err(|e| py_error(&e))
}

/// The versions: armbond's and the MuJoCo library's it loaded.
#[pyfunction]
fn versions() -> Vec<(String, String)> {
    vec![
        (
            "armbond".into(),
            armbond::run::provenance::Provenance::new().armbond.into(),
        ),
        (
            "mujoco".into(),
            armbond::run::provenance::Provenance::new().mujoco,
        ),
    ]
}

#[pymodule]
fn _armbond(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("Error", py.get_type::<Error>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add_class::<Robot>()?;
    m.add_class::<BondGraph>()?;
    m.add_function(wrap_pyfunction!(verify, m)?)?;
    m.add_function(wrap_pyfunction!(paper_report, m)?)?;
    m.add_function(wrap_pyfunction!(versions, m)?)?;
    Ok(())
}
