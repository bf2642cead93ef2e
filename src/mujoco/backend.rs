// The safe wrapper over one MuJoCo version's bindings, written once and
// included by each version's module (`v22.rs`, `v41.rs`). The including
// module provides, before the `include!`:
//
// - `ffi`: the version's bindings, and `Api`, its table of functions;
// - `VERSION`: the [`Version`] this is;
// - `fn open() -> Result<&'static Api, MujocoError>`: the library, opened and
//   its hooks installed once per process (through `open_once`);
// - `unsafe fn buffer_vfs(api, vfs, name, bytes) -> Result<(), String>`: a
//   document put into an initialised VFS under `name`;
// - `unsafe fn full_m(api, m, d, dst)`: `mj_fullM` in that version's form;
// - `unsafe fn act_adr(m, actuator) -> Option<usize>`: the actuator's first
//   activation, `None` when stateless;
// - `fn outputs(m) -> usize`: the length of the per-force-output arrays
//   (`actuator_force`, `actuator_velocity`, `actuator_gear`), one per
//   actuator for joint transmissions;
// - `unsafe fn output_of(m, actuator) -> usize`: the actuator's first entry
//   in those arrays;
// - `unsafe fn gravcomp(m, body) -> f64`: the body's gravity compensation
//   (0 before 2.3.1, which has none);
// - `DCMOTOR_DYN: Option<u32>`: the `mjtDyn` of MuJoCo's own `dcmotor`
//   actuator, `None` before 3.7;
// - `NEQDATA: usize`: `mjNEQDATA`, the numbers per equality constraint.
//
// Field names are the same in both versions for everything read here; a
// field that moved would fail to compile in one of the two modules.

use std::ffi::{CStr, CString, c_char};
use std::path::Path;
use std::ptr::NonNull;

use super::{BodyField, Integrator, JointType, MujocoError};

/// A compiled model of this version. Immutable once loaded.
pub(super) struct Model {
    api: &'static Api,
    ptr: NonNull<ffi::mjModel>,
}

// SAFETY: an mjModel is never written after loading; MuJoCo reads it from
// many threads in its own samples. The function table is immutable.
unsafe impl Send for Model {}
// SAFETY: as above, only shared reads.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: the pointer came from mj_loadXML and is dropped once.
        unsafe { self.api.mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl Model {
    /// `mj_loadXML` of a file already checked by the caller.
    pub(super) fn from_c_path(c_path: &CStr, path: &Path) -> Result<Model, MujocoError> {
        let api = open()?;
        Self::load(api, c_path, None, path)
    }

    /// Loads a document held in memory; `name` decides the parser (".urdf"
    /// suffix for URDF) and names it in errors.
    pub(super) fn from_xml_str(xml: &str, name: &str) -> Result<Model, MujocoError> {
        let api = open()?;
        let load_err = |message: String| MujocoError::Load {
            version: VERSION,
            path: name.into(),
            message,
        };
        let c_name = CString::new(name).map_err(|_| load_err("name contains NUL".into()))?;
        // The 2.2 VFS is about 2 MB: keep it on the heap.
        // SAFETY: mjVFS is plain data (ints, chars, raw pointers); all-zero is
        // a valid state for mj_defaultVFS to initialise.
        let mut vfs: Box<ffi::mjVFS> = unsafe { Box::new_zeroed().assume_init() };
        // SAFETY: vfs is valid memory of the right type.
        unsafe { api.mj_defaultVFS(vfs.as_mut()) };
        // SAFETY: an initialised VFS; buffer_vfs copies the bytes.
        if let Err(e) = unsafe { buffer_vfs(api, vfs.as_mut(), &c_name, xml.as_bytes()) } {
            // SAFETY: frees what the VFS holds, once.
            unsafe { api.mj_deleteVFS(vfs.as_mut()) };
            return Err(load_err(e));
        }
        let result = Self::load(api, &c_name, Some(vfs.as_ref()), Path::new(name));
        // SAFETY: frees what the VFS holds, once.
        unsafe { api.mj_deleteVFS(vfs.as_mut()) };
        result
    }

    /// `mj_loadXML`; an error carries MuJoCo's own text and names `path`.
    fn load(
        api: &'static Api,
        c_path: &CStr,
        vfs: Option<&ffi::mjVFS>,
        path: &Path,
    ) -> Result<Model, MujocoError> {
        let mut err = vec![0 as c_char; 1000];
        let vfs_ptr = vfs.map_or(std::ptr::null(), |v| v as *const ffi::mjVFS);
        // SAFETY: valid C string, optional VFS, error buffer of the size given.
        let ptr =
            unsafe { api.mj_loadXML(c_path.as_ptr(), vfs_ptr, err.as_mut_ptr(), err.len() as i32) };
        match NonNull::new(ptr) {
            Some(ptr) => Ok(Model { api, ptr }),
            None => {
                // SAFETY: MuJoCo NUL-terminates the error text in the buffer.
                let msg = unsafe { CStr::from_ptr(err.as_ptr()) }
                    .to_string_lossy()
                    .trim()
                    .to_owned();
                Err(MujocoError::Load {
                    version: VERSION,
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

    fn raw(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is valid for the life of self.
        unsafe { self.ptr.as_ref() }
    }

    pub(super) fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub(super) fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub(super) fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub(super) fn na(&self) -> usize {
        self.raw().na as usize
    }
    pub(super) fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub(super) fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    pub(super) fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    fn id(&self, obj: ffi::mjtObj, kind: &'static str, name: &str) -> Result<usize, MujocoError> {
        let unknown = || MujocoError::UnknownName {
            kind,
            name: name.to_owned(),
        };
        let c = CString::new(name).map_err(|_| unknown())?;
        // SAFETY: valid model and C string.
        let id = unsafe { self.api.mj_name2id(self.ptr.as_ptr(), obj as i32, c.as_ptr()) };
        usize::try_from(id).map_err(|_| unknown())
    }

    pub(super) fn joint_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjOBJ_JOINT, "joint", name)
    }
    pub(super) fn actuator_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjOBJ_ACTUATOR, "actuator", name)
    }
    pub(super) fn body_id(&self, name: &str) -> Result<usize, MujocoError> {
        self.id(ffi::mjOBJ_BODY, "body", name)
    }

    pub(super) fn body_name(&self, id: usize) -> Option<String> {
        self.name_of(ffi::mjOBJ_BODY, id)
    }
    pub(super) fn joint_name(&self, id: usize) -> Option<String> {
        self.name_of(ffi::mjOBJ_JOINT, id)
    }
    fn name_of(&self, obj: ffi::mjtObj, id: usize) -> Option<String> {
        // SAFETY: valid model; mj_id2name returns NULL or a NUL-terminated name.
        let p = unsafe {
            self.api
                .mj_id2name(self.ptr.as_ptr(), obj as i32, id as i32)
        };
        // SAFETY: non-NULL, NUL-terminated, owned by the model.
        (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }

    pub(super) fn joint_qpos_adr(&self, joint: usize) -> usize {
        self.slice_i32(self.raw().jnt_qposadr, self.njnt())[joint] as usize
    }
    pub(super) fn joint_dof_adr(&self, joint: usize) -> usize {
        self.slice_i32(self.raw().jnt_dofadr, self.njnt())[joint] as usize
    }
    pub(super) fn actuator_act_adr(&self, actuator: usize) -> Option<usize> {
        if actuator >= self.nu() {
            return None;
        }
        // SAFETY: a valid model and an actuator index in range.
        unsafe { act_adr(self.raw(), actuator) }
    }

    pub(super) fn actuator_joint(&self, actuator: usize) -> Option<usize> {
        let m = self.raw();
        let ty = self
            .slice_i32(m.actuator_trntype, self.nu())
            .get(actuator)?;
        if *ty != ffi::mjTRN_JOINT as i32 {
            return None;
        }
        usize::try_from(self.slice_i32(m.actuator_trnid, 2 * self.nu())[2 * actuator]).ok()
    }

    pub(super) fn joint_is_slide(&self, joint: usize) -> bool {
        self.slice_i32(self.raw().jnt_type, self.njnt())[joint] == ffi::mjJNT_SLIDE as i32
    }

    pub(super) fn body_array(&self, field: BodyField) -> &[f64] {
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

    /// Writes bodies' masses (kg) and principal moments of inertia (in
    /// each body's `body_iquat` frame, kg m^2) into the compiled model, then
    /// recomputes what MuJoCo's compiler derived from them (`mj_setConst`:
    /// inverse weights, mean inertia, lengths at `qpos0`; the subtree
    /// masses come with every forward pass). The caller checks the indices
    /// and values.
    pub(super) fn set_body_mass_properties(&mut self, bodies: &[(usize, f64, [f64; 3])]) {
        let n = self.nbody();
        // SAFETY: MuJoCo allocates body_mass with nbody entries and
        // body_inertia with 3 nbody, and &mut self is exclusive.
        let (mass, inertia) = unsafe {
            let m = self.ptr.as_mut();
            (
                std::slice::from_raw_parts_mut(m.body_mass, n),
                std::slice::from_raw_parts_mut(m.body_inertia, 3 * n),
            )
        };
        for (b, m, i) in bodies {
            mass[*b] = *m;
            inertia[3 * b..3 * b + 3].copy_from_slice(i);
        }
        // SAFETY: valid model; the scratch data is made for it and freed once.
        unsafe {
            let d = self.api.mj_makeData(self.ptr.as_ptr());
            assert!(!d.is_null(), "mj_makeData returned NULL: out of memory");
            self.api.mj_setConst(self.ptr.as_ptr(), d);
            self.api.mj_deleteData(d);
        }
    }

    pub(super) fn jnt_axis(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_axis, self.njnt() * 3)
    }
    pub(super) fn jnt_pos(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_pos, self.njnt() * 3)
    }
    pub(super) fn jnt_bodyid(&self) -> &[i32] {
        self.slice_i32(self.raw().jnt_bodyid, self.njnt())
    }
    pub(super) fn body_parentid(&self) -> &[i32] {
        self.slice_i32(self.raw().body_parentid, self.nbody())
    }
    pub(super) fn dof_armature(&self) -> &[f64] {
        self.slice_f64(self.raw().dof_armature, self.nv())
    }
    pub(super) fn equalities(&self) -> Vec<super::Equality> {
        let m = self.raw();
        let n = m.neq.max(0) as usize;
        let types = self.slice_i32(m.eq_type, n);
        let obj1 = self.slice_i32(m.eq_obj1id, n);
        let obj2 = self.slice_i32(m.eq_obj2id, n);
        let data = self.slice_f64(m.eq_data, n * NEQDATA);
        (0..n)
            .map(|i| {
                // mjEQ_JOINT is 2 in every version's mjtEq.
                if types[i] == 2 {
                    let c = &data[i * NEQDATA..i * NEQDATA + 5];
                    super::Equality::Joint {
                        joint1: obj1[i] as usize,
                        joint2: usize::try_from(obj2[i]).ok(),
                        polycoef: [c[0], c[1], c[2], c[3], c[4]],
                    }
                } else {
                    super::Equality::Other(types[i])
                }
            })
            .collect()
    }
    pub(super) fn joint_friction(&self, joint: usize) -> Option<(f64, f64)> {
        let m = self.raw();
        if joint >= self.njnt() {
            return None;
        }
        // SAFETY: a valid model; the offset fits its `user` size (checked by
        // friction_offset) and the joint is in range.
        unsafe {
            let off = friction_offset(m)?;
            let user = m.jnt_user.add(joint * m.nuser_jnt as usize + off);
            let (force, speed) = (*user, *user.add(1));
            (force > 0.0 && speed > 0.0).then_some((force, speed))
        }
    }
    pub(super) fn actuator_gear(&self) -> &[f64] {
        self.slice_f64(self.raw().actuator_gear, outputs(self.raw()) * 6)
    }
    pub(super) fn actuator_dynprm(&self) -> &[f64] {
        self.slice_f64(self.raw().actuator_dynprm, self.nu() * ffi::mjNDYN as usize)
    }
    pub(super) fn actuator_gainprm(&self) -> &[f64] {
        self.slice_f64(
            self.raw().actuator_gainprm,
            self.nu() * ffi::mjNGAIN as usize,
        )
    }
    pub(super) fn actuator_user_dynamics(&self, actuator: usize) -> bool {
        self.slice_i32(self.raw().actuator_dyntype, self.nu())
            .get(actuator)
            .is_some_and(|&t| t == ffi::mjDYN_USER as i32)
    }
    pub(super) fn joint_type(&self, joint: usize) -> JointType {
        match self.slice_i32(self.raw().jnt_type, self.njnt())[joint] as u32 {
            ffi::mjJNT_HINGE => JointType::Hinge,
            ffi::mjJNT_SLIDE => JointType::Slide,
            ffi::mjJNT_BALL => JointType::Ball,
            _ => JointType::Free,
        }
    }
    pub(super) fn joint_limited(&self, joint: usize) -> bool {
        // SAFETY: njnt entries (mjtByte in 2.2, bool in 4.1: the cast reads either).
        #[allow(clippy::unnecessary_cast)]
        unsafe {
            *self.raw().jnt_limited.add(joint) as u8 != 0
        }
    }
    pub(super) fn jnt_range(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_range, 2 * self.njnt())
    }
    pub(super) fn jnt_stiffness(&self) -> &[f64] {
        self.slice_f64(self.raw().jnt_stiffness, self.njnt())
    }
    pub(super) fn body_jntnum(&self) -> &[i32] {
        self.slice_i32(self.raw().body_jntnum, self.nbody())
    }
    pub(super) fn body_jntadr(&self) -> &[i32] {
        self.slice_i32(self.raw().body_jntadr, self.nbody())
    }
    pub(super) fn dof_damping(&self) -> &[f64] {
        self.slice_f64(self.raw().dof_damping, self.nv())
    }
    pub(super) fn dof_frictionloss(&self) -> &[f64] {
        self.slice_f64(self.raw().dof_frictionloss, self.nv())
    }
    pub(super) fn ntendon(&self) -> usize {
        self.raw().ntendon as usize
    }
    pub(super) fn neq(&self) -> usize {
        self.raw().neq as usize
    }
    pub(super) fn body_gravcomp(&self, body: usize) -> f64 {
        // SAFETY: a valid model and a body index below nbody.
        unsafe { gravcomp(self.raw(), body) }
    }
    pub(super) fn actuator_native_dcmotor(&self, actuator: usize) -> bool {
        DCMOTOR_DYN.is_some_and(|dcmotor| {
            self.slice_i32(self.raw().actuator_dyntype, self.nu())
                .get(actuator)
                .is_some_and(|&t| t == dcmotor as i32)
        })
    }
    pub(super) fn gravity(&self) -> [f64; 3] {
        self.raw().opt.gravity
    }
    pub(super) fn integrator(&self) -> Integrator {
        match self.raw().opt.integrator as u32 {
            ffi::mjINT_EULER => Integrator::Euler,
            ffi::mjINT_RK4 => Integrator::Rk4,
            other => Integrator::Other(other as i32),
        }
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

/// The mutable simulation state of one model of this version.
pub(super) struct Data<'m> {
    model: &'m Model,
    ptr: NonNull<ffi::mjData>,
}

// SAFETY: an mjData is owned by one Data and only touched through &mut.
unsafe impl Send for Data<'_> {}

impl Drop for Data<'_> {
    fn drop(&mut self) {
        // SAFETY: allocated by mj_makeData, freed once.
        unsafe { self.model.api.mj_deleteData(self.ptr.as_ptr()) }
    }
}

macro_rules! data_slices {
    ($( $get:ident, $get_mut:ident, $field:ident, $len:expr; )*) => {
        $(
            pub(super) fn $get(&self) -> &[f64] {
                let len = $len(self.model);
                if len == 0 { return &[]; }
                // SAFETY: MuJoCo allocates the array with this length.
                unsafe { std::slice::from_raw_parts(self.raw().$field, len) }
            }
            pub(super) fn $get_mut(&mut self) -> &mut [f64] {
                let len = $len(self.model);
                if len == 0 { return &mut []; }
                // SAFETY: as above, and &mut self gives exclusive access.
                unsafe { std::slice::from_raw_parts_mut(self.raw_mut().$field, len) }
            }
        )*
    };
}

impl<'m> Data<'m> {
    pub(super) fn new(model: &'m Model) -> Data<'m> {
        // SAFETY: valid model.
        let ptr = unsafe { model.api.mj_makeData(model.ptr.as_ptr()) };
        Data {
            model,
            ptr: NonNull::new(ptr).expect("mj_makeData returned NULL: out of memory"),
        }
    }

    fn raw(&self) -> &ffi::mjData {
        // SAFETY: valid for the life of self.
        unsafe { self.ptr.as_ref() }
    }
    fn raw_mut(&mut self) -> &mut ffi::mjData {
        // SAFETY: valid, and &mut self is exclusive.
        unsafe { self.ptr.as_mut() }
    }

    pub(super) fn time(&self) -> f64 {
        self.raw().time
    }

    pub(super) fn set_time(&mut self, t: f64) {
        self.raw_mut().time = t;
    }

    pub(super) fn reset(&mut self) {
        // SAFETY: valid model and data.
        unsafe {
            self.model
                .api
                .mj_resetData(self.model.ptr.as_ptr(), self.ptr.as_ptr())
        }
    }

    data_slices! {
        qpos, qpos_mut, qpos, |m: &Model| m.nq();
        qvel, qvel_mut, qvel, |m: &Model| m.nv();
        act, act_mut, act, |m: &Model| m.na();
        ctrl, ctrl_mut, ctrl, |m: &Model| m.nu();
        qacc, qacc_mut, qacc, |m: &Model| m.nv();
        qacc_warmstart, qacc_warmstart_mut, qacc_warmstart, |m: &Model| m.nv();
        act_dot, act_dot_mut, act_dot, |m: &Model| m.na();
        actuator_force, actuator_force_mut, actuator_force, |m: &Model| outputs(m.raw());
        actuator_velocity, actuator_velocity_mut, actuator_velocity, |m: &Model| outputs(m.raw());
        qfrc_actuator, qfrc_actuator_mut, qfrc_actuator, |m: &Model| m.nv();
        qfrc_bias, qfrc_bias_mut, qfrc_bias, |m: &Model| m.nv();
        qfrc_passive, qfrc_passive_mut, qfrc_passive, |m: &Model| m.nv();
        qfrc_applied, qfrc_applied_mut, qfrc_applied, |m: &Model| m.nv();
        qfrc_inverse, qfrc_inverse_mut, qfrc_inverse, |m: &Model| m.nv();
        xpos, xpos_mut, xpos, |m: &Model| 3 * m.nbody();
        xmat, xmat_mut, xmat, |m: &Model| 9 * m.nbody();
        xipos, xipos_mut, xipos, |m: &Model| 3 * m.nbody();
        ximat, ximat_mut, ximat, |m: &Model| 9 * m.nbody();
        xanchor, xanchor_mut, xanchor, |m: &Model| 3 * m.njnt();
        xaxis, xaxis_mut, xaxis, |m: &Model| 3 * m.njnt();
    }

    pub(super) fn energy(&self) -> [f64; 2] {
        self.raw().energy
    }

    pub(super) fn step(&mut self) -> Result<(), MujocoError> {
        let api = self.model.api;
        // SAFETY: valid model and data.
        self.run_checked(|m, d| unsafe { api.mj_step(m, d) })
    }

    /// `mj_step` without its `mj_forward`, for a caller that has just made
    /// that forward pass at the current state and controls: the checks of
    /// positions, speeds and accelerations, in `mj_step`'s order, then
    /// `mj_Euler` or `mj_RungeKutta(4)`. `Ok(false)` (nothing done) when
    /// the model's options make `mj_step` do more: an integrator other than
    /// Euler and RK4, or an enable flag other than override and energy
    /// (which change what the forward pass computes, not what the step
    /// adds).
    pub(super) fn step_after_forward(&mut self) -> Result<bool, MujocoError> {
        let opt = &self.model.raw().opt;
        let plain = ffi::mjENBL_OVERRIDE | ffi::mjENBL_ENERGY;
        let rk4 = match opt.integrator as u32 {
            ffi::mjINT_EULER => false,
            ffi::mjINT_RK4 => true,
            _ => return Ok(false),
        };
        if opt.enableflags as u32 & !plain != 0 {
            return Ok(false);
        }
        let api = self.model.api;
        // SAFETY: valid model and data.
        self.run_checked(|m, d| unsafe {
            api.mj_checkPos(m, d);
            api.mj_checkVel(m, d);
            api.mj_checkAcc(m, d);
            if rk4 {
                api.mj_RungeKutta(m, d, 4);
            } else {
                api.mj_Euler(m, d);
            }
        })?;
        Ok(true)
    }

    pub(super) fn forward(&mut self) -> Result<(), MujocoError> {
        let api = self.model.api;
        // SAFETY: valid model and data.
        self.run_checked(|m, d| unsafe { api.mj_forward(m, d) })
    }

    pub(super) fn inverse(&mut self) -> Result<(), MujocoError> {
        let api = self.model.api;
        // SAFETY: valid model and data.
        self.run_checked(|m, d| unsafe { api.mj_inverse(m, d) })
    }

    pub(super) fn full_mass_matrix(&self) -> Vec<f64> {
        let nv = self.model.nv();
        let mut dst = vec![0.0; nv * nv];
        // SAFETY: dst has nv*nv entries; qM was computed by the last forward pass.
        unsafe {
            full_m(
                self.model.api,
                self.model.ptr.as_ptr(),
                self.ptr.as_ptr(),
                dst.as_mut_ptr(),
            )
        };
        dst
    }

    fn run_checked(
        &mut self,
        f: impl FnOnce(*const ffi::mjModel, *mut ffi::mjData),
    ) -> Result<(), MujocoError> {
        // A copy of the counters, not a vector: this runs at every step.
        let before = self.raw().warning.map(|w| w.number);
        super::take_warning();
        let time = self.time();
        f(self.model.ptr.as_ptr(), self.ptr.as_ptr());
        let raised = self
            .raw()
            .warning
            .iter()
            .zip(&before)
            .any(|(w, b)| w.number > *b);
        if raised {
            let message = super::take_warning().unwrap_or_else(|| "unspecified warning".into());
            let message = name_dof(self.model, message);
            return Err(MujocoError::Simulation { time, message });
        }
        Ok(())
    }
}

/// MuJoCo's warning with the joint of the degree of freedom it names by
/// index only (`Inertia matrix is too close to singular at DOF 22`): the
/// joint whose first dof is the last at or below it. `O(joints)`.
fn name_dof(m: &Model, message: String) -> String {
    let Some(rest) = message.split("at DOF ").nth(1) else {
        return message;
    };
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    let Ok(dof) = digits.parse::<usize>() else {
        return message;
    };
    let joint = (0..m.njnt())
        .filter(|&j| m.joint_dof_adr(j) <= dof)
        .max_by_key(|&j| m.joint_dof_adr(j));
    let Some((j, name)) = joint.and_then(|j| Some((j, m.joint_name(j)?))) else {
        return message;
    };
    let points = if message.contains("too close to singular") {
        point_masses_beyond(m, j)
    } else {
        String::new()
    };
    format!("{message} (DOF {dof} is joint `{name}`{points})")
}

/// A body whose radius of gyration, `sqrt(I_max / m)`, is below this is a
/// point mass for [`point_masses_beyond`], m: a millimetre, where a
/// modelled link is centimetres across (icub's head, 1.34 kg with 1e-10
/// kg m^2, reads 9 um).
pub(super) const POINT_MASS_GYRATION: f64 = 1e-3;

/// `; every body it moves is a point mass ...` when every body with mass
/// in joint `j`'s subtree has a radius of gyration below
/// [`POINT_MASS_GYRATION`] (a URDF's zero inertias), naming them: such
/// masses can line up so that the joints beyond take up its motion and it
/// moves no inertia, which is what MuJoCo's factorization reports. Empty
/// otherwise. `O(bodies)`.
fn point_masses_beyond(m: &Model, j: usize) -> String {
    let Some(&root) = m.jnt_bodyid().get(j) else {
        return String::new();
    };
    let (parent, mass, inertia) = (
        m.body_parentid(),
        m.body_array(BodyField::Mass),
        m.body_array(BodyField::Inertia),
    );
    // MuJoCo numbers a body after its parent, so one pass marks the
    // subtree.
    let mut inside = vec![false; m.nbody()];
    let mut named = Vec::new();
    for b in 0..m.nbody() {
        inside[b] = b == root as usize
            || (b > 0 && usize::try_from(parent[b]).is_ok_and(|p| p < b && inside[p]));
        if !inside[b] || mass[b] <= 0.0 {
            continue;
        }
        let most = inertia[3 * b..3 * b + 3].iter().fold(0.0f64, |a, v| a.max(*v));
        if (most / mass[b]).sqrt() >= POINT_MASS_GYRATION {
            return String::new();
        }
        named.push(format!(
            "`{}` ({:e} kg, {most:e} kg m^2)",
            m.body_name(b).unwrap_or_else(|| format!("#{b}")),
            mass[b]
        ));
    }
    if named.is_empty() {
        return String::new();
    }
    format!(
        "; every body it moves is a point mass, with no rotational inertia of its own to speak of: {}, so at some poses it moves almost no inertia (its axis through the masses, or the joints beyond it taking up its motion): the model's inertial data, not the step",
        named.join(", ")
    )
}

/// The `mjcb_act_dyn` hook: `di/dt` of the DC motor of actuator `id`
/// ([`super::dc_motor`]), the voltage clamped to `ctrlrange` here because
/// MuJoCo clamps only its own copy of `ctrl`.
///
/// # Safety
/// Called by MuJoCo with a valid model, data and actuator index.
unsafe extern "C" fn act_dyn(m: *const ffi::mjModel, d: *const ffi::mjData, id: i32) -> f64 {
    use super::dc_motor::{DYNPRM_BACK_EMF, DYNPRM_INDUCTANCE, DYNPRM_RESISTANCE};
    // SAFETY: MuJoCo passes valid pointers and an actuator index in range.
    unsafe {
        let m = &*m;
        let d = &*d;
        let id = id as usize;
        let prm = m.actuator_dynprm.add(id * ffi::mjNDYN as usize);
        let inductance = *prm.add(DYNPRM_INDUCTANCE);
        let Some(act) = act_adr(m, id) else {
            return 0.0;
        };
        if inductance <= 0.0 {
            // Not one of ours (or an invalid model): no dynamics.
            return 0.0;
        }
        let resistance = *prm.add(DYNPRM_RESISTANCE);
        let back_emf = *prm.add(DYNPRM_BACK_EMF);
        let mut v = *d.ctrl.add(id);
        // mjtByte in 2.2, bool in 4.1: the cast reads either.
        #[allow(clippy::unnecessary_cast)]
        let limited = *m.actuator_ctrllimited.add(id) as u8 != 0;
        if limited {
            let lo = *m.actuator_ctrlrange.add(2 * id);
            let hi = *m.actuator_ctrlrange.add(2 * id + 1);
            v = v.clamp(lo, hi);
        }
        let i = *d.act.add(act);
        let w = *d.actuator_velocity.add(output_of(m, id));
        (v - resistance * i - back_emf * w) / inductance
    }
}

/// The offset of `F` in each joint's `user` numbers, or `None` when the
/// model is not marked by [`super::friction::FRICTION_NUMERIC`] (or the mark
/// does not fit its `user` size).
///
/// # Safety
/// `m` is a valid compiled model.
unsafe fn friction_offset(m: &ffi::mjModel) -> Option<usize> {
    use super::friction::FRICTION_NUMERIC;
    // SAFETY: the caller's model; indices below its counts.
    unsafe {
        for i in 0..m.nnumeric.max(0) as usize {
            let name = CStr::from_ptr(m.names.add(*m.name_numericadr.add(i) as usize));
            if name.to_bytes() != FRICTION_NUMERIC.as_bytes() || *m.numeric_size.add(i) < 1 {
                continue;
            }
            let off = *m.numeric_data.add(*m.numeric_adr.add(i) as usize);
            let fits = off >= 0.0 && off.fract() == 0.0 && off + 2.0 <= m.nuser_jnt as f64;
            return fits.then_some(off as usize);
        }
        None
    }
}

/// The `mjcb_passive` hook: smoothed Coulomb friction ([`super::friction`]).
///
/// # Safety
/// Called by MuJoCo with a valid model and data.
unsafe extern "C" fn passive(m: *const ffi::mjModel, d: *mut ffi::mjData) {
    // SAFETY: MuJoCo passes valid pointers; joint and dof indices come from
    // the model and are in range.
    unsafe {
        let m = &*m;
        let d = &mut *d;
        let Some(off) = friction_offset(m) else {
            return;
        };
        let stride = m.nuser_jnt as usize;
        for j in 0..m.njnt.max(0) as usize {
            let user = m.jnt_user.add(j * stride + off);
            let (force, speed) = (*user, *user.add(1));
            if force > 0.0 && speed > 0.0 {
                let dof = *m.jnt_dofadr.add(j) as usize;
                *d.qfrc_passive.add(dof) -= force * (*d.qvel.add(dof) / speed).tanh();
            }
        }
    }
}

/// The library, opened once per process from where `locate` says (the
/// error is kept and repeated).
fn open_once(
    cell: &'static std::sync::OnceLock<Result<&'static Api, MujocoError>>,
    locate: impl FnOnce() -> Result<std::ffi::OsString, String>,
) -> Result<&'static Api, MujocoError> {
    cell.get_or_init(|| {
        let path = locate().map_err(|reason| MujocoError::Missing {
            version: VERSION,
            reason,
        })?;
        open_at(&path)
    })
    .clone()
}

/// Opens the library at `path` local to itself (`RTLD_LOCAL`, and
/// `RTLD_DEEPBIND` so that its references to its own exported symbols, the
/// hooks among them, bind inside it even when another MuJoCo is loaded),
/// checks `mj_version()` and installs the hooks.
fn open_at(path: &std::ffi::OsStr) -> Result<&'static Api, MujocoError> {
    use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};
    /// glibc's `RTLD_DEEPBIND` (`<dlfcn.h>`); libloading does not name it.
    const RTLD_DEEPBIND: std::ffi::c_int = 0x0008;
    let missing = |reason: String| MujocoError::Missing {
        version: VERSION,
        reason,
    };
    // SAFETY: loading MuJoCo runs no initialisers with preconditions.
    let lib = unsafe { Library::open(Some(path), RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND) }
        .map_err(|e| missing(e.to_string()))?;
    // SAFETY: the three globals have these types in every version's header
    // (`mujoco.h`: `mju_user_warning`, `mjcb_act_dyn`, `mjcb_passive`).
    unsafe {
        let warning = lib
            .get::<*mut Option<unsafe extern "C" fn(*const c_char)>>(b"mju_user_warning\0")
            .map_err(|e| missing(e.to_string()))?;
        let act = lib
            .get::<*mut ffi::mjfAct>(b"mjcb_act_dyn\0")
            .map_err(|e| missing(e.to_string()))?;
        let passive_hook = lib
            .get::<*mut ffi::mjfGeneric>(b"mjcb_passive\0")
            .map_err(|e| missing(e.to_string()))?;
        let (warning, act, passive_hook) = (*warning, *act, *passive_hook);
        let api = Api::from_library(libloading::Library::from(lib))
            .map_err(|e| missing(e.to_string()))?;
        let found = api.mj_version();
        if found != VERSION.code() {
            return Err(MujocoError::Version {
                version: VERSION,
                found,
            });
        }
        // The hooks are written once, before this library loads any model;
        // the functions stored are thread-safe.
        *warning = Some(super::record_warning);
        *act = Some(act_dyn);
        *passive_hook = Some(passive);
        Ok(Box::leak(Box::new(api)))
    }
}
