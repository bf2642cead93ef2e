//! DC-motor actuators with electrical dynamics, as MuJoCo user dynamics.
//!
//! An actuator `<general dyntype="user" dynprm="L R Ke" gaintype="fixed"
//! gainprm="Kt" biastype="none" gear="N" ...>` on a joint has the winding
//! current `i` as its activation and the voltage `V` as its control:
//!
//! ```text
//! L di/dt = V - R i - Ke w_m,    w_m = actuator_velocity = N qdot,
//! motor torque = Kt i (actuator_force),  joint torque = N Kt i.
//! ```
//!
//! MuJoCo (2.2 and 4.1 alike) calls the global `mjcb_act_dyn` for `di/dt`;
//! each version's hook is installed when its library is opened. The engine clamps
//! only its own copy of `ctrl` to `ctrlrange`, so the callback clamps the
//! voltage itself. The constants live in the actuator's own parameters, so an
//! MJCF file is self-contained.

/// Index of the inductance L (H) in `dynprm`.
pub const DYNPRM_INDUCTANCE: usize = 0;
/// Index of the resistance R (ohm) in `dynprm`.
pub const DYNPRM_RESISTANCE: usize = 1;
/// Index of the back-EMF constant Ke (V s/rad) in `dynprm`.
pub const DYNPRM_BACK_EMF: usize = 2;

/// The constants of one DC motor as stored in an actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotor {
    /// Inductance, H.
    pub inductance: f64,
    /// Resistance, ohm.
    pub resistance: f64,
    /// Back-EMF constant, V s/rad.
    pub back_emf_constant: f64,
    /// Torque constant, N m/A.
    pub torque_constant: f64,
}

impl DcMotor {
    /// `di/dt` for voltage `v`, current `i` and motor speed `w`.
    #[inline]
    pub fn current_rate(&self, v: f64, i: f64, w: f64) -> f64 {
        (v - self.resistance * i - self.back_emf_constant * w) / self.inductance
    }
}

/// Reads the motor constants of actuator `id` from a model, or `None` when
/// the actuator is not a user-dynamics DC motor.
pub fn motor_of(model: &super::Model, id: usize) -> Option<DcMotor> {
    if id >= model.nu() || !model.actuator_user_dynamics(id) {
        return None;
    }
    let dyn_prm = &model.actuator_dynprm()[id * super::ffi::mjNDYN as usize..];
    let gain_prm = &model.actuator_gainprm()[id * super::ffi::mjNGAIN as usize..];
    Some(DcMotor {
        inductance: dyn_prm[DYNPRM_INDUCTANCE],
        resistance: dyn_prm[DYNPRM_RESISTANCE],
        back_emf_constant: dyn_prm[DYNPRM_BACK_EMF],
        torque_constant: gain_prm[0],
    })
}
