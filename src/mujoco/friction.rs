//! Smoothed Coulomb friction on joints, as MuJoCo passive forces.
//!
//! A model marked by the custom numeric
//! [`FRICTION_NUMERIC`] keeps, for
//! each joint, a Coulomb force `F` and a smoothing speed `v_s` in its `user`
//! numbers at the offset the numeric holds. MuJoCo (2.2 and 4.1 alike)
//! calls the global `mjcb_passive` at the end of `mj_passive`, in every stage of every step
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

pub use crate::robot::mjcf::FRICTION_NUMERIC;
