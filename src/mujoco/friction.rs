//! Smoothed Coulomb friction on joints, as MuJoCo passive forces.
//!
//! A model marked by the custom numeric
//! [`FRICTION_NUMERIC`] keeps, for
//! each joint, a Coulomb force `F` and a smoothing speed `v_s` in its `user`
//! numbers at the offset the numeric holds. MuJoCo 2.2 calls the global
//! `mjcb_passive` at the end of `mj_passive`, in every stage of every step
//! and in `mj_inverse`; this callback adds
//!
//! ```text
//! qfrc_passive[dof] += -F tanh(qvel[dof] / v_s)
//! ```
//!
//! for every joint with `F > 0` and `v_s > 0`. The data live in the model, so
//! the callback is the same for every model and safe under parallel cases;
//! a model without the numeric (any MJCF not written by armbond) is left
//! alone. Cost: the numerics' names are compared once per call (a model has
//! a handful), then O(joints).

use std::ffi::CStr;

use super::ffi;
pub use crate::robot::mjcf::FRICTION_NUMERIC;

/// The offset of `F` in each joint's `user` numbers, or `None` when the
/// model is not marked (or the mark does not fit its `user` size).
///
/// # Safety
/// `m` is a valid compiled model.
unsafe fn offset(m: &ffi::mjModel) -> Option<usize> {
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

/// The `mjcb_passive` callback.
///
/// # Safety
/// Called by MuJoCo with a valid model and data.
pub unsafe extern "C" fn passive(m: *const ffi::mjModel, d: *mut ffi::mjData) {
    // SAFETY: MuJoCo passes valid pointers; joint and dof indices come from
    // the model and are in range.
    unsafe {
        let m = &*m;
        let d = &mut *d;
        let Some(off) = offset(m) else { return };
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
