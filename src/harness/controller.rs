//! The voltage controller both engines share: back-EMF feed-forward on the
//! reference speed plus PD feedback on the joint angle, clamped to the supply.
//! It is evaluated once per time step on the state at the start of the step
//! and held for the step (zero-order hold), on either engine alike.

use super::trajectory::Reference;
use crate::arm::params::ArmParams;

/// Gains and limits of the controller, per joint.
#[derive(Debug, Clone, PartialEq)]
pub struct VoltageController {
    /// Proportional gain, V/rad.
    pub kp: f64,
    /// Derivative gain, V s/rad.
    pub kd: f64,
    /// Back-EMF feed-forward per joint: `Ke * N`, V s/rad.
    pub feedforward: [f64; 2],
    /// Supply voltage: the output is clamped to +- this, V.
    pub limit: f64,
}

impl VoltageController {
    /// The controller of the parameter file.
    pub fn from_params(p: &ArmParams) -> VoltageController {
        let ke = p.motor.back_emf_constant;
        VoltageController {
            kp: p.controller.kp,
            kd: p.controller.kd,
            feedforward: [ke * p.joint5.gear_ratio, ke * p.joint6.gear_ratio],
            limit: p.motor.supply_voltage,
        }
    }

    /// Motor voltages for the measured angles and speeds.
    pub fn voltages(&self, r: &[Reference; 2], q: [f64; 2], qd: [f64; 2]) -> [f64; 2] {
        std::array::from_fn(|k| {
            let u = self.feedforward[k] * r[k].qd
                + self.kp * (r[k].q - q[k])
                + self.kd * (r[k].qd - qd[k]);
            u.clamp(-self.limit, self.limit)
        })
    }
}
