//! MuJoCo 4.1.0, the current release, from the PyPI wheel
//! `mujoco-core==4.1.0` (`scripts/setup.sh` installs it).
//!
//! The library is opened at run time from the file that `ARMBOND_MUJOCO_4_1`
//! names, or else from the installed wheel: `python3` is asked where the
//! `mujoco` package is (`importlib.util.find_spec`, which imports nothing)
//! and `libmujoco.so.4.1.0` is taken from there.

use std::sync::OnceLock;

use super::ffi41 as ffi;
use super::ffi41::Mujoco41 as Api;

/// This module's version.
const VERSION: super::Version = super::Version::V4_1;

/// The library's file name inside the wheel.
const LIBRARY: &str = "libmujoco.so.4.1.0";

/// Where the library is: `ARMBOND_MUJOCO_4_1`, or the installed wheel.
pub(super) fn locate() -> Result<std::ffi::OsString, String> {
    if let Some(p) = std::env::var_os("ARMBOND_MUJOCO_4_1") {
        return Ok(p);
    }
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import importlib.util as u; s = u.find_spec('mujoco'); \
             print(s.submodule_search_locations[0] if s else '')",
        ])
        .stderr(std::process::Stdio::null())
        .output()
        .map_err(|e| format!("python3, asked where the mujoco wheel is, did not run: {e}"))?;
    let dir = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    if !out.status.success() || dir.is_empty() {
        return Err("python3 finds no `mujoco` package: \
                    `python3 -m pip install --no-deps mujoco-core==4.1.0`, \
                    or set ARMBOND_MUJOCO_4_1 to the library's path"
            .into());
    }
    let lib = std::path::Path::new(&dir).join(LIBRARY);
    if !lib.is_file() {
        return Err(format!(
            "the `mujoco` package at {dir} has no {LIBRARY} (another version?): \
             `python3 -m pip install --no-deps mujoco-core==4.1.0`, \
             or set ARMBOND_MUJOCO_4_1 to the library's path"
        ));
    }
    Ok(lib.into_os_string())
}

/// The library, opened once per process (the error is kept and repeated).
pub(super) fn open() -> Result<&'static Api, MujocoError> {
    static LIB: OnceLock<Result<&'static Api, MujocoError>> = OnceLock::new();
    open_once(&LIB, locate)
}

/// Puts `bytes` into the VFS as file `name` (copied by MuJoCo).
unsafe fn buffer_vfs(
    api: &Api,
    vfs: &mut ffi::mjVFS,
    name: &CStr,
    bytes: &[u8],
) -> Result<(), String> {
    let size = i32::try_from(bytes.len()).map_err(|_| "document too large".to_owned())?;
    // SAFETY: an initialised VFS; MuJoCo copies `size` bytes from the buffer.
    let status = unsafe { api.mj_addBufferVFS(vfs, name.as_ptr(), bytes.as_ptr().cast(), size) };
    if status != 0 {
        return Err(format!(
            "MuJoCo's virtual file system refused the file (code {status})"
        ));
    }
    Ok(())
}

/// `mj_fullM(m, d, dst)` (the 4.x form reads the factor from `d`).
unsafe fn full_m(api: &Api, m: *const ffi::mjModel, d: *const ffi::mjData, dst: *mut f64) {
    // SAFETY: the caller's valid model and data, dst of nv*nv.
    unsafe { api.mj_fullM(m, d, dst) }
}

/// The actuator's `actuator_actadr` (-1 when stateless).
unsafe fn act_adr(m: &ffi::mjModel, actuator: usize) -> Option<usize> {
    // SAFETY: the caller's model and an actuator index in range.
    usize::try_from(unsafe { *m.actuator_actadr.add(actuator) }).ok()
}

/// The number of force outputs (`nout`).
fn outputs(m: &ffi::mjModel) -> usize {
    m.nout as usize
}

/// The actuator's first force output (`actuator_outadr`).
unsafe fn output_of(m: &ffi::mjModel, actuator: usize) -> usize {
    // SAFETY: the caller's model and an actuator index in range.
    unsafe { *m.actuator_outadr.add(actuator) as usize }
}

/// The body's `gravcomp`.
unsafe fn gravcomp(m: &ffi::mjModel, body: usize) -> f64 {
    // SAFETY: the caller's model and a body index in range.
    unsafe { *m.body_gravcomp.add(body) }
}

/// MuJoCo's own `dcmotor` actuator.
const DCMOTOR_DYN: Option<u32> = Some(ffi::mjDYN_DCMOTOR);

/// `mjNEQDATA` in 4.1.0's `mjmodel.h`: numbers per equality constraint.
const NEQDATA: usize = 12;

include!("backend.rs");
