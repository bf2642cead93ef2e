//! MuJoCo 2.2.2 as Debian 12 ships it (`libmujoco-dev`), the default.
//!
//! The library is opened at run time by its soname, `libmujoco.so.2.2.2`,
//! through the dynamic loader's search path, or from the file that
//! `ARMBOND_MUJOCO_2_2` names.

use std::sync::OnceLock;

use super::ffi;
use super::ffi::Mujoco22 as Api;

/// This module's version.
const VERSION: super::Version = super::Version::V2_2;

/// The library, opened once per process (the error is kept and repeated).
pub(super) fn open() -> Result<&'static Api, MujocoError> {
    static LIB: OnceLock<Result<&'static Api, MujocoError>> = OnceLock::new();
    open_once(&LIB, || {
        Ok(std::env::var_os("ARMBOND_MUJOCO_2_2").unwrap_or_else(|| "libmujoco.so.2.2.2".into()))
    })
}

/// Puts `bytes` into the VFS as file `name` (2.2: an empty file of the size,
/// then filled in place).
unsafe fn buffer_vfs(
    api: &Api,
    vfs: &mut ffi::mjVFS,
    name: &CStr,
    bytes: &[u8],
) -> Result<(), String> {
    let size = i32::try_from(bytes.len()).map_err(|_| "document too large".to_owned())?;
    // SAFETY: an initialised VFS; mj_makeEmptyFileVFS allocates `size` bytes.
    let status = unsafe { api.mj_makeEmptyFileVFS(vfs, name.as_ptr(), size) };
    if status != 0 {
        return Err(format!(
            "MuJoCo's virtual file system refused the file (code {status})"
        ));
    }
    let n = (vfs.nfile - 1) as usize;
    // SAFETY: filedata[n] has `size` bytes, just allocated.
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), vfs.filedata[n] as *mut u8, bytes.len())
    };
    Ok(())
}

/// `mj_fullM(m, dst, d->qM)`.
unsafe fn full_m(api: &Api, m: *const ffi::mjModel, d: *const ffi::mjData, dst: *mut f64) {
    // SAFETY: the caller's valid model and data, dst of nv*nv.
    unsafe { api.mj_fullM(m, dst, (*d).qM) }
}

/// 2.2 stores stateful actuators last: activation `id - (nu - na)`.
unsafe fn act_adr(m: &ffi::mjModel, actuator: usize) -> Option<usize> {
    let first_stateful = (m.nu - m.na) as usize;
    actuator.checked_sub(first_stateful)
}

/// One force output per actuator in 2.2.
fn outputs(m: &ffi::mjModel) -> usize {
    m.nu as usize
}

/// One force output per actuator in 2.2.
unsafe fn output_of(_m: &ffi::mjModel, actuator: usize) -> usize {
    actuator
}

/// No gravity compensation before 2.3.1.
unsafe fn gravcomp(_m: &ffi::mjModel, _body: usize) -> f64 {
    0.0
}

/// No `dcmotor` actuator before 3.7.
const DCMOTOR_DYN: Option<u32> = None;

/// `mjNEQDATA` in 2.2.2's `mjmodel.h`: numbers per equality constraint.
const NEQDATA: usize = 11;

include!("backend.rs");
