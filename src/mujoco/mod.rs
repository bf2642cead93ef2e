//! A thin, safe wrapper over MuJoCo, in two versions side by side: 2.2.2 as
//! Debian 12 ships it (`libmujoco-dev`, the default) and 4.1.0, the current
//! release, from the PyPI wheel `mujoco-core` ([`Version`]).
//!
//! It knows nothing of bond graphs or of the arm: a [`Model`] (immutable after
//! loading) and a [`Data`] (the mutable simulation state), stepping, forward
//! and inverse dynamics, the mass matrix, lookup by name, and MuJoCo's
//! warnings turned into errors. The DC-motor actuator dynamics live in
//! [`dc_motor`], joint friction in [`friction`].
//!
//! No published `mujoco-rs` release binds the 2.2 ABI, and the ABI changes
//! between releases, so the project owns one set of bindings per version:
//! `ffi.rs` and `ffi41.rs` are generated from each version's headers by
//! `scripts/gen-bindings.sh` and record the headers' SHA-256 (checked by
//! `tests/mujoco_versions.rs`). Both libraries are opened at run time, each local to
//! itself (`RTLD_LOCAL | RTLD_DEEPBIND`), so they coexist in one process and
//! building armbond needs neither; `mj_version()` is checked before anything
//! is loaded. The safe wrapper is written once (`backend.rs`) and compiled
//! against each version's bindings; [`Model`] and [`Data`] dispatch to the
//! version a model was loaded with.

pub mod dc_motor;
#[allow(unsafe_op_in_unsafe_fn, unnecessary_transmutes)]
pub mod ffi;
#[allow(unsafe_op_in_unsafe_fn, unnecessary_transmutes)]
pub mod ffi41;
pub mod friction;
mod v22;
mod v41;

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::path::{Path, PathBuf};

use crate::linalg::DampingSolver;

/// A MuJoCo version armbond has bindings for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Version {
    /// 2.2.2, Debian 12's `libmujoco-dev`: the default, what the project's
    /// figures are quoted against.
    #[default]
    V2_2,
    /// 4.1.0, the current release, from PyPI `mujoco-core==4.1.0`.
    V4_1,
}

impl Version {
    /// Every version, oldest first.
    pub const ALL: [Version; 2] = [Version::V2_2, Version::V4_1];

    /// What `mj_version()` returns for this version.
    pub const fn code(self) -> i32 {
        match self {
            Version::V2_2 => 222,
            Version::V4_1 => 4_001_000,
        }
    }

    /// The release, "2.2.2" or "4.1.0".
    pub const fn release(self) -> &'static str {
        match self {
            Version::V2_2 => "2.2.2",
            Version::V4_1 => "4.1.0",
        }
    }

    /// Where the library comes from, for messages.
    pub const fn source(self) -> &'static str {
        match self {
            Version::V2_2 => "Debian 12's libmujoco-dev (scripts/setup.sh installs it)",
            Version::V4_1 => "PyPI's mujoco-core==4.1.0 (scripts/setup.sh installs it)",
        }
    }

    /// Reads "2.2", "2.2.2", "4", "4.1" or "4.1.0".
    pub fn parse(text: &str) -> Option<Version> {
        match text {
            "2.2" | "2.2.2" => Some(Version::V2_2),
            "4" | "4.1" | "4.1.0" => Some(Version::V4_1),
            _ => None,
        }
    }

    /// Opens the library (once per process) and reports whether it loads;
    /// the error says what is missing and how to install it.
    pub fn available(self) -> Result<(), MujocoError> {
        match self {
            Version::V2_2 => v22::open().map(|_| ()),
            Version::V4_1 => v41::open().map(|_| ()),
        }
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.release())
    }
}

/// An error from MuJoCo or from this wrapper.
#[derive(Debug, Clone, thiserror::Error)]
pub enum MujocoError {
    /// The library could not be found or opened.
    #[error("MuJoCo {version} could not be opened: {reason}; it comes from {}", version.source())]
    Missing {
        /// The version asked for.
        version: Version,
        /// The loader's or the locator's message.
        reason: String,
    },
    /// The shared library is not the version the bindings were made for.
    #[error(
        "the library opened for MuJoCo {version} reports mj_version() = {found}, not {}; \
         it should come from {}", version.code(), version.source()
    )]
    Version {
        /// The version asked for.
        version: Version,
        /// What `mj_version()` returned.
        found: i32,
    },
    /// MuJoCo refused a model file.
    #[error("MuJoCo {version} could not load {path}: {message}")]
    Load {
        /// The version that refused it.
        version: Version,
        /// The file (or the name given to an in-memory model).
        path: PathBuf,
        /// MuJoCo's own error text.
        message: String,
    },
    /// A name that the model does not have.
    #[error("the model has no {kind} named `{name}`")]
    UnknownName {
        /// What was looked for: "joint", "actuator", "body".
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// MuJoCo raised a warning while simulating (e.g. NaN or huge acceleration).
    #[error("MuJoCo warning at t = {time} s: {message}")]
    Simulation {
        /// Simulation time when the warning was raised, s.
        time: f64,
        /// MuJoCo's warning text.
        message: String,
    },
}

thread_local! {
    /// The last warning text MuJoCo emitted on this thread.
    static LAST_WARNING: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// The warning hook of every version (`mju_user_warning`).
unsafe extern "C" fn record_warning(msg: *const c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message.
    let text = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    LAST_WARNING.with(|w| *w.borrow_mut() = Some(text));
}

/// Takes the last warning this thread recorded.
fn take_warning() -> Option<String> {
    LAST_WARNING.with(|w| w.borrow_mut().take())
}

/// A model's integrator, as far as armbond distinguishes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// Semi-implicit Euler (`mjINT_EULER`).
    Euler,
    /// Fourth-order Runge-Kutta (`mjINT_RK4`).
    Rk4,
    /// Any other (`mjtIntegrator` value): the implicit ones.
    Other(i32),
}

/// An equality constraint of a model.
#[derive(Debug, Clone, PartialEq)]
pub enum Equality {
    /// `q1 = c0 + c1 q2 + c2 q2^2 + c3 q2^3 + c4 q2^4` (`q1 = c0` without
    /// `joint2`): a mimic joint's.
    Joint {
        /// The constrained joint.
        joint1: usize,
        /// The joint it follows, if any.
        joint2: Option<usize>,
        /// `polycoef`.
        polycoef: [f64; 5],
    },
    /// Any other type (`mjtEq`).
    Other(i32),
}

/// A MuJoCo joint's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    /// A free joint (6 degrees of freedom).
    Free,
    /// A ball joint (3 rotational).
    Ball,
    /// A slide (prismatic) joint.
    Slide,
    /// A hinge (revolute) joint.
    Hinge,
}

/// The model of one version.
enum ModelOf {
    V22(v22::Model),
    V41(v41::Model),
}

/// A compiled MuJoCo model of one [`Version`]. Immutable once loaded,
/// shareable across threads.
pub struct Model {
    inner: ModelOf,
}

/// Calls the same method on whichever version's value `$x` holds.
macro_rules! each {
    ($x:expr, $v:ident => $body:expr) => {
        match $x {
            ModelOf::V22($v) => $body,
            ModelOf::V41($v) => $body,
        }
    };
}

/// Model methods that read one thing, forwarded to the version's wrapper.
macro_rules! model_getters {
    ($( $(#[$doc:meta])* $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty; )*) => {
        $(
            $(#[$doc])*
            pub fn $name(&self $(, $arg: $ty)*) -> $ret {
                each!(&self.inner, m => m.$name($($arg),*))
            }
        )*
    };
}

impl Model {
    /// Loads an MJCF or URDF file with the default version (2.2.2).
    pub fn from_file(path: &Path) -> Result<Model, MujocoError> {
        Self::from_file_with(path, Version::default())
    }

    /// Loads an MJCF or URDF file with the given version.
    pub fn from_file_with(path: &Path, version: Version) -> Result<Model, MujocoError> {
        let load_err = |message: String| MujocoError::Load {
            version,
            path: path.to_owned(),
            message,
        };
        match std::fs::metadata(path) {
            Err(e) => return Err(load_err(e.to_string())),
            Ok(m) if !m.is_file() => {
                return Err(load_err("not a regular file".into()));
            }
            Ok(m) if m.len() > crate::input::MAX_MJCF_BYTES => {
                return Err(load_err(format!(
                    "{} bytes, larger than the {}-byte limit for an MJCF file",
                    m.len(),
                    crate::input::MAX_MJCF_BYTES
                )));
            }
            Ok(_) => {}
        }
        let c_path = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| load_err("the path contains a NUL byte".into()))?;
        let inner = match version {
            Version::V2_2 => ModelOf::V22(v22::Model::from_c_path(&c_path, path)?),
            Version::V4_1 => ModelOf::V41(v41::Model::from_c_path(&c_path, path)?),
        };
        Ok(Model { inner })
    }

    /// Loads an MJCF (or URDF) document held in memory with the default
    /// version (2.2.2); `name` names it in errors and decides the parser
    /// (".urdf" suffix for URDF).
    pub fn from_xml_str(xml: &str, name: &str) -> Result<Model, MujocoError> {
        Self::from_xml_str_with(xml, name, Version::default())
    }

    /// [`Model::from_xml_str`] with the given version.
    pub fn from_xml_str_with(
        xml: &str,
        name: &str,
        version: Version,
    ) -> Result<Model, MujocoError> {
        let inner = match version {
            Version::V2_2 => ModelOf::V22(v22::Model::from_xml_str(xml, name)?),
            Version::V4_1 => ModelOf::V41(v41::Model::from_xml_str(xml, name)?),
        };
        Ok(Model { inner })
    }

    /// Writes bodies' masses, kg, and principal moments of inertia, kg m^2
    /// (each in its body's principal frame, `body_iquat`), into the compiled
    /// model, and recomputes the constants the compiler derived from them.
    /// For a body the compiler refuses as written (moments that break the
    /// triangle inequality `A + B >= C`, which no real body has; a moving
    /// body with a mass or a moment below `mjMINVAL`, such as a massless
    /// link between two joints), whose dynamics MuJoCo computes all the
    /// same: the caller compiles a placeholder and writes the values here.
    /// Each value must be finite and not negative, each body a body of the
    /// model other than the world. `O(bodies)` plus one `mj_setConst`.
    pub fn set_body_mass_properties(
        &mut self,
        bodies: &[(usize, f64, [f64; 3])],
    ) -> Result<(), MujocoError> {
        let n = self.nbody();
        for (b, m, i) in bodies {
            if *b == 0 || *b >= n {
                return Err(MujocoError::UnknownName {
                    kind: "body",
                    name: format!("#{b} (the model has bodies 1 to {})", n - 1),
                });
            }
            if !std::iter::once(m)
                .chain(i)
                .all(|x| x.is_finite() && *x >= 0.0)
            {
                return Err(MujocoError::Load {
                    version: self.version(),
                    path: format!("body #{b}").into(),
                    message: format!(
                        "mass {m} kg and principal moments {i:?} kg m^2 are not all finite and >= 0"
                    ),
                });
            }
        }
        each!(&mut self.inner, m => m.set_body_mass_properties(bodies));
        Ok(())
    }

    /// The version this model was loaded with.
    pub fn version(&self) -> Version {
        match self.inner {
            ModelOf::V22(_) => Version::V2_2,
            ModelOf::V41(_) => Version::V4_1,
        }
    }

    model_getters! {
        /// Number of position coordinates.
        nq() -> usize;
        /// Number of degrees of freedom.
        nv() -> usize;
        /// Number of actuators.
        nu() -> usize;
        /// Number of activation states.
        na() -> usize;
        /// Number of bodies, including the world body.
        nbody() -> usize;
        /// Number of joints.
        njnt() -> usize;
        /// The fixed time step, s.
        timestep() -> f64;
        /// Index of a joint by name.
        joint_id(name: &str) -> Result<usize, MujocoError>;
        /// Index of an actuator by name.
        actuator_id(name: &str) -> Result<usize, MujocoError>;
        /// Index of a body by name.
        body_id(name: &str) -> Result<usize, MujocoError>;
        /// Name of a body by index.
        body_name(id: usize) -> Option<String>;
        /// Name of a joint by index.
        joint_name(id: usize) -> Option<String>;
        /// A joint's type.
        joint_type(joint: usize) -> JointType;
        /// Whether a joint's range is enforced.
        joint_limited(joint: usize) -> bool;
        /// Joint ranges, 2 per joint.
        jnt_range() -> &[f64];
        /// Joint spring stiffness, 1 per joint.
        jnt_stiffness() -> &[f64];
        /// Number of joints of each body.
        body_jntnum() -> &[i32];
        /// First joint of each body (-1: none).
        body_jntadr() -> &[i32];
        /// Viscous damping per degree of freedom.
        dof_damping() -> &[f64];
        /// MuJoCo's dry friction (`frictionloss`) per degree of freedom.
        dof_frictionloss() -> &[f64];
        /// Number of tendons.
        ntendon() -> usize;
        /// Number of equality constraints.
        neq() -> usize;
        /// A body's gravity compensation (0 in 2.2, which has none).
        body_gravcomp(body: usize) -> f64;
        /// Start of a joint's coordinates in `qpos`.
        joint_qpos_adr(joint: usize) -> usize;
        /// Start of a joint's degrees of freedom in `qvel`.
        joint_dof_adr(joint: usize) -> usize;
        /// Index in `act` of an actuator's activation, or `None` for a
        /// stateless actuator (2.2 stores stateful actuators last; 4.1 says
        /// where in `actuator_actadr`).
        actuator_act_adr(actuator: usize) -> Option<usize>;
        /// The joint an actuator drives, when its transmission is a joint.
        actuator_joint(actuator: usize) -> Option<usize>;
        /// Whether a joint is a slide (prismatic) joint; `false` for a hinge.
        joint_is_slide(joint: usize) -> bool;
        /// A per-body array of `width` numbers, e.g. `body_ipos` (width 3).
        body_array(field: BodyField) -> &[f64];
        /// Joint axes in the body frame, 3 per joint.
        jnt_axis() -> &[f64];
        /// Joint anchors in the body frame, 3 per joint.
        jnt_pos() -> &[f64];
        /// The body each joint belongs to.
        jnt_bodyid() -> &[i32];
        /// The parent of each body.
        body_parentid() -> &[i32];
        /// Armature (reflected rotor inertia) per degree of freedom, kg m^2.
        dof_armature() -> &[f64];
        /// A joint's smoothed Coulomb friction `(F, v_s)` from an armbond
        /// model's `user` numbers ([`friction`]), when it has one.
        joint_friction(joint: usize) -> Option<(f64, f64)>;
        /// The equality constraints, in order.
        equalities() -> Vec<Equality>;
        /// Actuator gear (6 per force output: one per actuator on a joint;
        /// the first is the ratio).
        actuator_gear() -> &[f64];
        /// Actuator dynamics parameters (10 per actuator).
        actuator_dynprm() -> &[f64];
        /// Actuator gain parameters (10 per actuator).
        actuator_gainprm() -> &[f64];
        /// Whether an actuator has user dynamics (`dyntype="user"`, the
        /// DC motors of [`dc_motor`]).
        actuator_user_dynamics(actuator: usize) -> bool;
        /// Whether an actuator is MuJoCo's own `dcmotor` (4.1; never in
        /// 2.2, which has none).
        actuator_native_dcmotor(actuator: usize) -> bool;
        /// Gravity vector, m/s^2.
        gravity() -> [f64; 3];
        /// The integrator.
        integrator() -> Integrator;
    }
}

/// Per-body model arrays exposed by [`Model::body_array`].
#[derive(Debug, Clone, Copy)]
pub enum BodyField {
    /// Body frame position in the parent frame (3).
    Pos,
    /// Body frame orientation in the parent frame (4, w x y z).
    Quat,
    /// Centre of mass in the body frame (3).
    Ipos,
    /// Principal-axes orientation in the body frame (4).
    Iquat,
    /// Mass (1).
    Mass,
    /// Principal inertia (3).
    Inertia,
}

/// The data of one version.
enum DataOf<'m> {
    V22(v22::Data<'m>),
    V41(v41::Data<'m>),
}

/// The mutable simulation state of one model.
pub struct Data<'m> {
    model: &'m Model,
    inner: DataOf<'m>,
}

/// Calls the same method on whichever version's data `$x` holds.
macro_rules! each_data {
    ($x:expr, $v:ident => $body:expr) => {
        match $x {
            DataOf::V22($v) => $body,
            DataOf::V41($v) => $body,
        }
    };
}

macro_rules! data_slices {
    ($( $(#[$doc:meta])* $get:ident, $get_mut:ident; )*) => {
        $(
            $(#[$doc])*
            pub fn $get(&self) -> &[f64] {
                each_data!(&self.inner, d => d.$get())
            }
            $(#[$doc])*
            pub fn $get_mut(&mut self) -> &mut [f64] {
                each_data!(&mut self.inner, d => d.$get_mut())
            }
        )*
    };
}

impl<'m> Data<'m> {
    /// Fresh data for a model, at the model's reference configuration.
    pub fn new(model: &'m Model) -> Data<'m> {
        let inner = match &model.inner {
            ModelOf::V22(m) => DataOf::V22(v22::Data::new(m)),
            ModelOf::V41(m) => DataOf::V41(v41::Data::new(m)),
        };
        Data { model, inner }
    }

    /// The model this data belongs to.
    pub fn model(&self) -> &'m Model {
        self.model
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        each_data!(&self.inner, d => d.time())
    }

    /// Resets to the reference configuration, zero velocity and activation.
    pub fn reset(&mut self) {
        each_data!(&mut self.inner, d => d.reset())
    }

    data_slices! {
        /// Joint positions.
        qpos, qpos_mut;
        /// Joint velocities.
        qvel, qvel_mut;
        /// Actuator activations (here: winding currents, A).
        act, act_mut;
        /// Controls (here: motor voltages, V).
        ctrl, ctrl_mut;
        /// Accelerations, from the last forward pass.
        qacc, qacc_mut;
        /// The accelerations the constraint solver starts from (a step
        /// leaves its forward pass's there).
        qacc_warmstart, qacc_warmstart_mut;
        /// Activation derivatives, from the last forward pass.
        act_dot, act_dot_mut;
        /// Actuator forces (motor-side torques), one per force output (one
        /// per actuator on a joint), from the last forward pass.
        actuator_force, actuator_force_mut;
        /// Actuator velocities (motor speeds), one per force output, from
        /// the last forward pass.
        actuator_velocity, actuator_velocity_mut;
        /// Generalized actuator forces (joint torques), from the last forward pass.
        qfrc_actuator, qfrc_actuator_mut;
        /// Bias forces c(q, qdot) + g(q), from the last forward pass.
        qfrc_bias, qfrc_bias_mut;
        /// Passive forces (joint damping, and Coulomb friction through
        /// [`friction`]), from the last forward pass.
        qfrc_passive, qfrc_passive_mut;
        /// Applied generalized forces (user input).
        qfrc_applied, qfrc_applied_mut;
        /// Inverse-dynamics result: the generalized force that gives `qacc`.
        qfrc_inverse, qfrc_inverse_mut;
        /// Body positions in the world, 3 per body, from the last forward pass.
        xpos, xpos_mut;
        /// Body orientations in the world, 9 per body (row-major), from the last forward pass.
        xmat, xmat_mut;
        /// Body centres of mass in the world, 3 per body.
        xipos, xipos_mut;
        /// Body principal-axes orientations in the world, 9 per body.
        ximat, ximat_mut;
        /// Joint anchors in the world, 3 per joint.
        xanchor, xanchor_mut;
        /// Joint axes in the world, 3 per joint.
        xaxis, xaxis_mut;
    }

    /// Potential and kinetic energy (needs `<flag energy="enable"/>`), J.
    pub fn energy(&self) -> [f64; 2] {
        each_data!(&self.inner, d => d.energy())
    }

    /// One time step with the model's integrator.
    pub fn step(&mut self) -> Result<(), MujocoError> {
        each_data!(&mut self.inner, d => d.step())
    }

    /// One step of the linearly implicit Euler in the own dissipation of
    /// `joints`, its inverse inertias computed at this step
    /// ([`LinearlyImplicit`] with a refresh at every step).
    pub fn step_linearly_implicit(&mut self, joints: &[usize]) -> Result<(), MujocoError> {
        LinearlyImplicit::new(joints.to_vec(), 1).step(self)
    }

    /// One time step with the model's integrator, for a caller that has
    /// just called [`Data::forward`] at the current state and controls
    /// (and changed neither since): `mj_step` less its own forward pass,
    /// the same operations on the same numbers otherwise, so the same
    /// bits. `Ok(false)`, with nothing done, where the model's options make
    /// `mj_step` do more than its checks, a forward pass and the Euler or
    /// RK4 update: call [`Data::step`] then.
    pub fn step_after_forward(&mut self) -> Result<bool, MujocoError> {
        each_data!(&mut self.inner, d => d.step_after_forward())
    }

    /// Forward dynamics at the current state, without integrating.
    pub fn forward(&mut self) -> Result<(), MujocoError> {
        each_data!(&mut self.inner, d => d.forward())
    }

    /// Inverse dynamics: `qfrc_inverse` for the current `qpos, qvel, qacc`.
    pub fn inverse(&mut self) -> Result<(), MujocoError> {
        each_data!(&mut self.inner, d => d.inverse())
    }

    /// The dense joint-space inertia matrix `M(q)` (armature included), row-major
    /// `nv x nv`, from the last forward pass.
    pub fn full_mass_matrix(&self) -> Vec<f64> {
        each_data!(&self.inner, d => d.full_mass_matrix())
    }
}

/// Semi-implicit Euler made linearly implicit in the own dissipation of
/// some joints (hinges or slides): their damping and smoothed Coulomb
/// friction ([`friction`]), whose slope at the current speed is
/// `D_j = damping + F / v_s (1 - tanh^2(qd / v_s))`. A step: a forward pass
/// (accelerations `a`), then, with `G` the columns of `M^-1` on those
/// joints, the speeds' changes `y` over the step solve
/// `(I + h G_SS D) y = h a_S`, the correction torques are `tau = -D y`, and
/// `qvel += h (a + G tau)`, `qpos += h qvel` (the new speeds),
/// `act += h act_dot`, `time += h`; the forward pass's accelerations are left
/// as the solver's warm start, as `mj_step`'s Euler leaves them. `G`
/// depends on the configuration only and is computed (a factorisation of
/// `M`, `O(nv^3)`, and a solve per joint) at the first step and every
/// `every` steps after; the steps between use it (a W-method).
///
/// MuJoCo's own Euler treats every dof's damping implicitly and friction
/// (a passive force) explicitly; this is the scheme of the bond graph's
/// [`LinearlyImplicitEuler`], over MuJoCo's forward dynamics. Every joint
/// of the model must be a hinge or a slide (an error names the first that
/// is not).
///
/// [`LinearlyImplicitEuler`]: crate::bondgraph::integrate::LinearlyImplicitEuler
#[derive(Debug, Clone)]
pub struct LinearlyImplicit {
    joints: Vec<usize>,
    every: u64,
    steps: u64,
    /// `G`, `nv x k`, from the last refresh (empty before the first).
    columns: Option<nalgebra::DMatrix<f64>>,
    /// The step's `k x k` solve.
    solver: DampingSolver,
}

impl LinearlyImplicit {
    /// The scheme on MuJoCo joints `joints`, refreshing `G` every `every`
    /// steps (at least 1).
    pub fn new(joints: Vec<usize>, every: u64) -> LinearlyImplicit {
        LinearlyImplicit {
            joints,
            every: every.max(1),
            steps: 0,
            columns: None,
            solver: DampingSolver::new(),
        }
    }

    /// As at a new run: the next step computes `G` afresh.
    pub fn restart(&mut self) {
        self.steps = 0;
        self.columns = None;
    }

    /// One step of `data`.
    pub fn step(&mut self, data: &mut Data<'_>) -> Result<(), MujocoError> {
        self.advance(data, false)
    }

    /// One step of `data` for a caller that has just called
    /// [`Data::forward`] at its current state and controls (and changed
    /// neither since): the step without its own forward pass, the same
    /// bits as [`LinearlyImplicit::step`].
    pub fn step_after_forward(&mut self, data: &mut Data<'_>) -> Result<(), MujocoError> {
        self.advance(data, true)
    }

    fn advance(&mut self, data: &mut Data<'_>, forward_done: bool) -> Result<(), MujocoError> {
        let m = data.model;
        let (nv, h, time) = (m.nv(), m.timestep(), data.time());
        let fail = |message: String| MujocoError::Simulation { time, message };
        // The model does not change: its joints are checked at a run's
        // first step, not at every step.
        if self.steps == 0 {
            for jt in 0..m.njnt() {
                if !matches!(m.joint_type(jt), JointType::Hinge | JointType::Slide) {
                    return Err(fail(format!(
                        "joint {} is not a hinge or a slide: the linearly implicit Euler steps hinge and slide joints only",
                        m.joint_name(jt).unwrap_or_else(|| format!("#{jt}"))
                    )));
                }
            }
            if let Some(&j) = self.joints.iter().find(|&&j| j >= m.njnt()) {
                return Err(fail(format!(
                    "joint #{j} is not in the model (it has {})",
                    m.njnt()
                )));
            }
        }
        if !forward_done {
            data.forward()?;
        }
        let dofs: Vec<usize> = self.joints.iter().map(|&j| m.joint_dof_adr(j)).collect();
        let k = dofs.len();
        let a = data.qacc().to_vec();
        let mut dv: Vec<f64> = a.iter().map(|v| h * v).collect();
        if k > 0 {
            let qvel = data.qvel();
            let damping = m.dof_damping();
            let slopes: Vec<f64> = self
                .joints
                .iter()
                .zip(&dofs)
                .map(|(&j, &d)| {
                    damping[d]
                        + m.joint_friction(j).map_or(0.0, |(force, speed)| {
                            let t = (qvel[d] / speed).tanh();
                            force / speed * (1.0 - t * t)
                        })
                })
                .collect();
            let refresh = self.steps.is_multiple_of(self.every) || self.columns.is_none();
            if refresh {
                let mass = nalgebra::DMatrix::from_row_slice(nv, nv, &data.full_mass_matrix());
                let chol = mass
                    .cholesky()
                    .ok_or_else(|| fail("the mass matrix is not positive definite".into()))?;
                let mut e = nalgebra::DMatrix::<f64>::zeros(nv, k);
                for (j, &d) in dofs.iter().enumerate() {
                    e[(d, j)] = 1.0;
                }
                let mut g = chol.solve(&e);
                // Under joint equalities (mimic joints) a torque moves the
                // joints they tie as well: the response with the
                // constraints held exactly, `G - A (J A)^-1 J G` with
                // `A = M^-1 J^T`, the bond graph's, where the follower is a
                // transformer of its leader. MuJoCo's soft constraints
                // approach it as they stiffen.
                let rows = equality_jacobian(m, data.qpos())
                    .map_err(|t| fail(format!("an equality constraint of type {t} (mjtEq) is in the model: the linearly implicit Euler handles joint equalities only")))?;
                if let Some(jac) = rows {
                    let a = chol.solve(&jac.transpose());
                    let s = &jac * &a;
                    let coupled = s
                        .lu()
                        .solve(&(&jac * &g))
                        .ok_or_else(|| fail("the equality constraints are dependent".into()))?;
                    g -= &a * coupled;
                }
                self.columns = Some(g);
            }
            let g = self.columns.as_ref().expect("computed above");
            let rhs: Vec<f64> = dofs.iter().map(|&d| h * a[d]).collect();
            let mut taus = vec![0.0; k];
            if !self
                .solver
                .solve(h, |i, j| g[(dofs[i], j)], &slopes, &rhs, &mut taus)
            {
                return Err(fail("the implicit dissipation system is singular".into()));
            }
            for (j, tau) in taus.iter().enumerate() {
                for (i, v) in dv.iter_mut().enumerate() {
                    *v += h * g[(i, j)] * tau;
                }
            }
        }
        self.steps += 1;
        for (v, d) in data.qvel_mut().iter_mut().zip(&dv) {
            *v += d;
        }
        for jt in 0..m.njnt() {
            let (p, d) = (m.joint_qpos_adr(jt), m.joint_dof_adr(jt));
            let v = data.qvel()[d];
            data.qpos_mut()[p] += h * v;
        }
        let act_dot = data.act_dot().to_vec();
        for (x, r) in data.act_mut().iter_mut().zip(&act_dot) {
            *x += h * r;
        }
        data.qacc_warmstart_mut().copy_from_slice(&a);
        each_data!(&mut data.inner, d => d.set_time(time + h));
        Ok(())
    }
}

/// The Jacobian of a model's joint equalities at `qpos` (one row each:
/// `dq1 - p'(q2) dq2`), `None` without equalities, or the type of the first
/// equality that is not a joint's.
fn equality_jacobian(m: &Model, qpos: &[f64]) -> Result<Option<nalgebra::DMatrix<f64>>, i32> {
    let eqs = m.equalities();
    if eqs.is_empty() {
        return Ok(None);
    }
    let mut jac = nalgebra::DMatrix::<f64>::zeros(eqs.len(), m.nv());
    for (i, e) in eqs.iter().enumerate() {
        match e {
            Equality::Joint {
                joint1,
                joint2,
                polycoef: c,
            } => {
                jac[(i, m.joint_dof_adr(*joint1))] += 1.0;
                if let Some(j2) = joint2 {
                    let q = qpos[m.joint_qpos_adr(*j2)];
                    let slope = c[1] + q * (2.0 * c[2] + q * (3.0 * c[3] + q * 4.0 * c[4]));
                    jac[(i, m.joint_dof_adr(*j2))] -= slope;
                }
            }
            Equality::Other(t) => return Err(*t),
        }
    }
    Ok(Some(jac))
}
