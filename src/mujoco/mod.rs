//! A thin, safe wrapper over MuJoCo 2.2.2 as Debian ships it (`libmujoco-dev`).
//!
//! It knows nothing of bond graphs or of the arm: a [`Model`] (immutable after
//! loading) and a [`Data`] (the mutable simulation state), stepping, forward
//! and inverse dynamics, the mass matrix, lookup by name, and MuJoCo's
//! warnings turned into errors. The DC-motor actuator dynamics live in
//! [`dc_motor`].
//!
//! No published `mujoco-rs` release binds the 2.2 ABI (they bind 3.x and
//! check the version), so the project owns these bindings: `ffi.rs` is
//! generated from the Debian header by `scripts/gen-bindings.sh`, and the
//! library's version is checked at run time before anything is loaded.

pub mod dc_motor;
#[allow(unsafe_op_in_unsafe_fn, unnecessary_transmutes)]
pub mod ffi;
pub mod friction;

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::OnceLock;

/// The MuJoCo version these bindings are generated for (`mj_version()`).
pub const REQUIRED_VERSION: i32 = 222;

/// An error from MuJoCo or from this wrapper.
#[derive(Debug, Clone, thiserror::Error)]
pub enum MujocoError {
    /// The shared library is not the version the bindings were made for.
    #[error(
        "armbond needs MuJoCo 2.2.2 (mj_version() = {REQUIRED_VERSION}), but the loaded libmujoco \
         reports {found}; install Debian bookworm's libmujoco-dev 2.2.2 (scripts/setup.sh does)"
    )]
    Version {
        /// What `mj_version()` returned.
        found: i32,
    },
    /// MuJoCo refused a model file.
    #[error("MuJoCo could not load {path}: {message}")]
    Load {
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

/// The version of the MuJoCo library loaded, as `mj_version()` gives it
/// (222 for 2.2.2).
pub fn version() -> i32 {
    static FOUND: OnceLock<i32> = OnceLock::new();
    // SAFETY: mj_version takes no arguments and only returns a constant.
    *FOUND.get_or_init(|| unsafe { ffi::mj_version() })
}

/// Checks once per process that the MuJoCo library is version 2.2.2.
pub fn check_version() -> Result<(), MujocoError> {
    let found = version();
    if found == REQUIRED_VERSION {
        Ok(())
    } else {
        Err(MujocoError::Version { found })
    }
}

thread_local! {
    /// The last warning text MuJoCo emitted on this thread.
    static LAST_WARNING: RefCell<Option<String>> = const { RefCell::new(None) };
}

unsafe extern "C" fn record_warning(msg: *const c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message.
    let text = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    LAST_WARNING.with(|w| *w.borrow_mut() = Some(text));
}

/// Installs the process-wide hooks (warning handler, DC-motor dynamics,
/// joint friction) once.
fn install_hooks() {
    static INSTALLED: OnceLock<()> = OnceLock::new();
    INSTALLED.get_or_init(|| {
        // SAFETY: the globals are written once, before any model is loaded
        // by this process, and the functions stored are thread-safe.
        unsafe {
            ffi::mju_user_warning = Some(record_warning);
            ffi::mjcb_act_dyn = Some(dc_motor::act_dyn);
            ffi::mjcb_passive = Some(friction::passive);
        }
    });
}

/// A compiled MuJoCo model. Immutable once loaded, shareable across threads.
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
}

// SAFETY: an mjModel is never written after loading; MuJoCo reads it from
// many threads in its own samples.
unsafe impl Send for Model {}
// SAFETY: as above, only shared reads.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: the pointer came from mj_loadXML and is dropped once.
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl Model {
    /// Loads an MJCF or URDF file.
    pub fn from_file(path: &Path) -> Result<Model, MujocoError> {
        check_version()?;
        install_hooks();
        let load_err = |message: String| MujocoError::Load {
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
        Self::load(&c_path, None, path)
    }

    /// Loads an MJCF (or URDF) document held in memory; `name` names it in errors
    /// and decides the parser (".urdf" suffix for URDF).
    pub fn from_xml_str(xml: &str, name: &str) -> Result<Model, MujocoError> {
        check_version()?;
        install_hooks();
        let load_err = |message: String| MujocoError::Load {
            path: PathBuf::from(name),
            message,
        };
        let c_name = CString::new(name).map_err(|_| load_err("name contains NUL".into()))?;
        let bytes = xml.as_bytes();
        let size = i32::try_from(bytes.len()).map_err(|_| load_err("document too large".into()))?;
        // The VFS is about 2 MB: keep it on the heap.
        // SAFETY: mjVFS is plain data (ints, chars, raw pointers); all-zero is
        // the state mj_defaultVFS produces.
        let mut vfs: Box<ffi::mjVFS> = unsafe { Box::new_zeroed().assume_init() };
        // SAFETY: vfs is valid; mj_makeEmptyFileVFS allocates filedata of `size` bytes.
        unsafe { ffi::mj_defaultVFS(vfs.as_mut()) };
        let status = unsafe { ffi::mj_makeEmptyFileVFS(vfs.as_mut(), c_name.as_ptr(), size) };
        if status != 0 {
            unsafe { ffi::mj_deleteVFS(vfs.as_mut()) };
            return Err(load_err(format!(
                "MuJoCo's virtual file system refused the file (code {status})"
            )));
        }
        let n = (vfs.nfile - 1) as usize;
        // SAFETY: filedata[n] has `size` bytes, just allocated.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), vfs.filedata[n] as *mut u8, bytes.len())
        };
        let result = Self::load(&c_name, Some(vfs.as_ref()), Path::new(name));
        // SAFETY: frees what mj_makeEmptyFileVFS allocated.
        unsafe { ffi::mj_deleteVFS(vfs.as_mut()) };
        result
    }

    /// `mj_loadXML`; an error carries MuJoCo's own text and names `path`.
    fn load(c_path: &CStr, vfs: Option<&ffi::mjVFS>, path: &Path) -> Result<Model, MujocoError> {
        let mut err = vec![0 as c_char; 1000];
        let vfs_ptr = vfs.map_or(std::ptr::null(), |v| v as *const ffi::mjVFS);
        // SAFETY: valid C string, optional VFS, error buffer of the size given.
        let ptr = unsafe {
            ffi::mj_loadXML(c_path.as_ptr(), vfs_ptr, err.as_mut_ptr(), err.len() as i32)
        };
        match NonNull::new(ptr) {
            Some(ptr) => Ok(Model { ptr }),
            None => {
                // SAFETY: MuJoCo NUL-terminates the error text in the buffer.
                let msg = unsafe { CStr::from_ptr(err.as_ptr()) }
                    .to_string_lossy()
                    .trim()
                    .to_owned();
                Err(MujocoError::Load {
                    path: path.to_owned(),
                    message: if msg.is_empty() {
                        "unknown error".into()
                    } else {
                        msg
                    },
                })
            }
        }
    }

    /// The raw model, for reading fields the wrapper does not expose.
    pub fn raw(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is valid for the life of self.
        unsafe { self.ptr.as_ref() }
    }

    /// Number of position coordinates.
    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    /// Number of actuators.
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    /// Number of activation states.
    pub fn na(&self) -> usize {
        self.raw().na as usize
    }
    /// Number of bodies, including the world body.
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    /// Number of joints.
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    /// The fixed time step, s.
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    fn id(&self, obj: ffi::mjtObj, kind: &'static str, name: &str) -> Result<usize, MujocoError> {
        let unknown = || MujocoError::UnknownName {
            kind,
            name: name.to_owned(),
        };
        let c = CString::new(name).map_err(|_| unknown())?;
        // SAFETY: valid model and C string.
        let id = unsafe { ffi::mj_name2id(self.ptr.as_ptr(), obj as i32, c.as_ptr()) };
        usize::try_from(id).map_err(|_| unknown())
    }

    /// Index of a joint by name.
    pub fn joint_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjtObj__mjOBJ_JOINT, "joint", name)
    }
    /// Index of an actuator by name.
    pub fn actuator_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjtObj__mjOBJ_ACTUATOR, "actuator", name)
    }
    /// Index of a body by name.
    pub fn body_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjtObj__mjOBJ_BODY, "body", name)
    }

    /// Name of a body by index.
    pub fn body_name(&self, id: usize) -> Option<String> {
        // SAFETY: valid model; mj_id2name returns NULL or a NUL-terminated name.
        let p = unsafe {
            ffi::mj_id2name(self.ptr.as_ptr(), ffi::mjtObj__mjOBJ_BODY as i32, id as i32)
        };
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    /// Start of a joint's coordinates in `qpos`.
    pub fn joint_qpos_adr(&self, joint: usize) -> usize {
        self.slice_i32(self.raw().jnt_qposadr, self.njnt())[joint] as usize
    }
    /// Start of a joint's degrees of freedom in `qvel`.
    pub fn joint_dof_adr(&self, joint: usize) -> usize {
        self.slice_i32(self.raw().jnt_dofadr, self.njnt())[joint] as usize
    }
    /// Index in `act` of an actuator's activation (MuJoCo stores stateful
    /// actuators last: `id - (nu - na)`), or `None` for a stateless actuator.
    pub fn actuator_act_adr(&self, actuator: usize) -> Option<usize> {
        let first_stateful = self.nu() - self.na();
        actuator.checked_sub(first_stateful)
    }

    /// The joint an actuator drives, when its transmission is a joint.
    pub fn actuator_joint(&self, actuator: usize) -> Option<usize> {
        let m = self.raw();
        let ty = self
            .slice_i32(m.actuator_trntype, self.nu())
            .get(actuator)?;
        if *ty != ffi::mjtTrn__mjTRN_JOINT as i32 {
            return None;
        }
        usize::try_from(self.slice_i32(m.actuator_trnid, 2 * self.nu())[2 * actuator]).ok()
    }

    /// Whether a joint is a slide (prismatic) joint; `false` for a hinge.
    pub fn joint_is_slide(&self, joint: usize) -> bool {
        self.slice_i32(self.raw().jnt_type, self.njnt())[joint] == ffi::mjtJoint__mjJNT_SLIDE as i32
    }

    /// A per-body array of `width` numbers, e.g. `body_ipos` (width 3).
    pub fn body_array(&self, field: BodyField) -> &[f64] {
        let m = self.raw();
        let (ptr, width) = match field {
            BodyField::Pos => (m.body_pos, 3),
            BodyField::Quat => (m.body_quat, 4),
            BodyField::Ipos => (m.body_ipos, 3),
            BodyField::Iquat => (m.body_iquat, 4),
            BodyField::Mass => (m.body_mass, 1),
            BodyField::Inertia => (m.body_inertia, 3),
        };
        self.slice_f64(ptr, self.nbody() * width)
    }

    /// Joint axes in the body frame, 3 per joint.
    pub fn jnt_axis(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_axis, self.njnt() * 3)
    }
    /// Joint anchors in the body frame, 3 per joint.
    pub fn jnt_pos(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_pos, self.njnt() * 3)
    }
    /// The body each joint belongs to.
    pub fn jnt_bodyid(&self) -> &[i32] {
        self.slice_i32(self.raw().jnt_bodyid, self.njnt())
    }
    /// The parent of each body.
    pub fn body_parentid(&self) -> &[i32] {
        self.slice_i32(self.raw().body_parentid, self.nbody())
    }
    /// Armature (reflected rotor inertia) per degree of freedom, kg m^2.
    pub fn dof_armature(&self) -> &[f64] {
        self.slice_f64(self.raw().dof_armature, self.nv())
    }
    /// Actuator gear (6 per actuator; the first is the ratio for a joint).
    pub fn actuator_gear(&self) -> &[f64] {
        self.slice_f64(self.raw().actuator_gear, self.nu() * 6)
    }
    /// Actuator dynamics parameters (10 per actuator).
    pub fn actuator_dynprm(&self) -> &[f64] {
        self.slice_f64(self.raw().actuator_dynprm, self.nu() * ffi::mjNDYN as usize)
    }
    /// Actuator gain parameters (10 per actuator).
    pub fn actuator_gainprm(&self) -> &[f64] {
        self.slice_f64(
            self.raw().actuator_gainprm,
            self.nu() * ffi::mjNGAIN as usize,
        )
    }
    /// Actuator dynamics types (`mjtDyn`).
    pub fn actuator_dyntype(&self) -> &[i32] {
        self.slice_i32(self.raw().actuator_dyntype, self.nu())
    }
    /// Gravity vector, m/s^2.
    pub fn gravity(&self) -> [f64; 3] {
        self.raw().opt.gravity
    }
    /// The integrator (`mjtIntegrator`).
    pub fn integrator(&self) -> i32 {
        self.raw().opt.integrator
    }

    fn slice_f64(&self, ptr: *const f64, len: usize) -> &[f64] {
        if len == 0 {
            return &[];
        }
        // SAFETY: MuJoCo allocates each array with the length its header documents.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
    fn slice_i32(&self, ptr: *const i32, len: usize) -> &[i32] {
        if len == 0 {
            return &[];
        }
        // SAFETY: as slice_f64.
        unsafe { std::slice::from_raw_parts(ptr, len) }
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

/// The mutable simulation state of one model.
pub struct Data<'m> {
    model: &'m Model,
    ptr: NonNull<ffi::mjData>,
}

// SAFETY: an mjData is owned by one Data and only touched through &mut.
unsafe impl Send for Data<'_> {}

impl Drop for Data<'_> {
    fn drop(&mut self) {
        // SAFETY: allocated by mj_makeData, freed once.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) }
    }
}

macro_rules! data_slices {
    ($( $(#[$doc:meta])* $get:ident, $get_mut:ident, $field:ident, $len:expr; )*) => {
        $(
            $(#[$doc])*
            pub fn $get(&self) -> &[f64] {
                let len = $len(self.model);
                if len == 0 { return &[]; }
                // SAFETY: MuJoCo allocates the array with this length.
                unsafe { std::slice::from_raw_parts(self.raw().$field, len) }
            }
            $(#[$doc])*
            pub fn $get_mut(&mut self) -> &mut [f64] {
                let len = $len(self.model);
                if len == 0 { return &mut []; }
                // SAFETY: as above, and &mut self gives exclusive access.
                unsafe { std::slice::from_raw_parts_mut(self.raw_mut().$field, len) }
            }
        )*
    };
}

impl<'m> Data<'m> {
    /// Fresh data for a model, at the model's reference configuration.
    pub fn new(model: &'m Model) -> Data<'m> {
        // SAFETY: valid model.
        let ptr = unsafe { ffi::mj_makeData(model.ptr.as_ptr()) };
        Data {
            model,
            ptr: NonNull::new(ptr).expect("mj_makeData returned NULL: out of memory"),
        }
    }

    /// The model this data belongs to.
    pub fn model(&self) -> &'m Model {
        self.model
    }

    /// The raw data.
    pub fn raw(&self) -> &ffi::mjData {
        // SAFETY: valid for the life of self.
        unsafe { self.ptr.as_ref() }
    }
    fn raw_mut(&mut self) -> &mut ffi::mjData {
        // SAFETY: valid, and &mut self is exclusive.
        unsafe { self.ptr.as_mut() }
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    /// Resets to the reference configuration, zero velocity and activation.
    pub fn reset(&mut self) {
        // SAFETY: valid model and data.
        unsafe { ffi::mj_resetData(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    data_slices! {
        /// Joint positions.
        qpos, qpos_mut, qpos, |m: &Model| m.nq();
        /// Joint velocities.
        qvel, qvel_mut, qvel, |m: &Model| m.nv();
        /// Actuator activations (here: winding currents, A).
        act, act_mut, act, |m: &Model| m.na();
        /// Controls (here: motor voltages, V).
        ctrl, ctrl_mut, ctrl, |m: &Model| m.nu();
        /// Accelerations, from the last forward pass.
        qacc, qacc_mut, qacc, |m: &Model| m.nv();
        /// Activation derivatives, from the last forward pass.
        act_dot, act_dot_mut, act_dot, |m: &Model| m.na();
        /// Actuator forces (motor-side torques), from the last forward pass.
        actuator_force, actuator_force_mut, actuator_force, |m: &Model| m.nu();
        /// Actuator velocities (motor speeds), from the last forward pass.
        actuator_velocity, actuator_velocity_mut, actuator_velocity, |m: &Model| m.nu();
        /// Generalized actuator forces (joint torques), from the last forward pass.
        qfrc_actuator, qfrc_actuator_mut, qfrc_actuator, |m: &Model| m.nv();
        /// Bias forces c(q, qdot) + g(q), from the last forward pass.
        qfrc_bias, qfrc_bias_mut, qfrc_bias, |m: &Model| m.nv();
        /// Passive forces (joint damping, and Coulomb friction through
        /// [`friction`]), from the last forward pass.
        qfrc_passive, qfrc_passive_mut, qfrc_passive, |m: &Model| m.nv();
        /// Applied generalized forces (user input).
        qfrc_applied, qfrc_applied_mut, qfrc_applied, |m: &Model| m.nv();
        /// Inverse-dynamics result: the generalized force that gives `qacc`.
        qfrc_inverse, qfrc_inverse_mut, qfrc_inverse, |m: &Model| m.nv();
        /// Body positions in the world, 3 per body, from the last forward pass.
        xpos, xpos_mut, xpos, |m: &Model| 3 * m.nbody();
        /// Body orientations in the world, 9 per body (row-major), from the last forward pass.
        xmat, xmat_mut, xmat, |m: &Model| 9 * m.nbody();
        /// Body centres of mass in the world, 3 per body.
        xipos, xipos_mut, xipos, |m: &Model| 3 * m.nbody();
        /// Body principal-axes orientations in the world, 9 per body.
        ximat, ximat_mut, ximat, |m: &Model| 9 * m.nbody();
        /// Joint anchors in the world, 3 per joint.
        xanchor, xanchor_mut, xanchor, |m: &Model| 3 * m.njnt();
        /// Joint axes in the world, 3 per joint.
        xaxis, xaxis_mut, xaxis, |m: &Model| 3 * m.njnt();
    }

    /// Potential and kinetic energy (needs `<flag energy="enable"/>`), J.
    pub fn energy(&self) -> [f64; 2] {
        self.raw().energy
    }

    /// One time step with the model's integrator.
    pub fn step(&mut self) -> Result<(), MujocoError> {
        self.run_checked(|m, d| unsafe { ffi::mj_step(m, d) })
    }

    /// Forward dynamics at the current state, without integrating.
    pub fn forward(&mut self) -> Result<(), MujocoError> {
        self.run_checked(|m, d| unsafe { ffi::mj_forward(m, d) })
    }

    /// Inverse dynamics: `qfrc_inverse` for the current `qpos, qvel, qacc`.
    pub fn inverse(&mut self) -> Result<(), MujocoError> {
        self.run_checked(|m, d| unsafe { ffi::mj_inverse(m, d) })
    }

    /// The dense joint-space inertia matrix `M(q)` (armature included), row-major
    /// `nv x nv`, from the last forward pass.
    pub fn full_mass_matrix(&self) -> Vec<f64> {
        let nv = self.model.nv();
        let mut m = vec![0.0; nv * nv];
        // SAFETY: dst has nv*nv entries, qM was computed by the last forward pass.
        unsafe { ffi::mj_fullM(self.model.ptr.as_ptr(), m.as_mut_ptr(), self.raw().qM) };
        m
    }

    fn run_checked(
        &mut self,
        f: impl FnOnce(*const ffi::mjModel, *mut ffi::mjData),
    ) -> Result<(), MujocoError> {
        let before: Vec<i32> = self.raw().warning.iter().map(|w| w.number).collect();
        LAST_WARNING.with(|w| w.borrow_mut().take());
        let time = self.time();
        f(self.model.ptr.as_ptr(), self.ptr.as_ptr());
        let raised = self
            .raw()
            .warning
            .iter()
            .zip(&before)
            .any(|(w, b)| w.number > *b);
        if raised {
            let message = LAST_WARNING
                .with(|w| w.borrow_mut().take())
                .unwrap_or_else(|| "unspecified warning".into());
            return Err(MujocoError::Simulation { time, message });
        }
        Ok(())
    }
}
