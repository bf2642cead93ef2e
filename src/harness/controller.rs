//! The controller both engines share, per joint: for a joint with a DC-motor
//! drive, a voltage of back-EMF feed-forward on the reference speed plus PD
//! feedback, clamped to the supply; for a joint without, a PD torque (or
//! force), clamped to the URDF's effort limit. It is evaluated once per time
//! step on the state at the start of the step and held for the step
//! (zero-order hold), on either engine alike.

use std::sync::Arc;

use super::trajectory::Reference;
use crate::robot::Robot;

/// Gains and limit of one joint's loop.
#[derive(Debug, Clone, PartialEq)]
pub struct JointGains {
    /// Proportional gain, V/rad (drive) or N m/rad, N/m (torque).
    pub kp: f64,
    /// Derivative gain, V s/rad (drive) or N m s/rad, N s/m (torque).
    pub kd: f64,
    /// Feed-forward on the reference speed: `Ke N` for a drive (V s/rad), 0 otherwise.
    pub feedforward: f64,
    /// The command is clamped to +- this (supply voltage, or effort limit).
    pub limit: f64,
}

/// One loop per joint, in the robot's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller {
    /// Per joint.
    pub joints: Vec<JointGains>,
    /// Gravity compensation, when set: the torque that holds the robot
    /// against gravity at the measured coordinates, from the robot's own
    /// description (the same for both engines), added to every loop.
    pub gravity: Option<GravityCompensation>,
}

/// What gravity compensation needs: the robot and gravity, m/s^2.
#[derive(Debug, Clone, PartialEq)]
pub struct GravityCompensation {
    /// The robot description (shared, read-only).
    pub robot: Arc<Robot>,
    /// Gravity along world -z, m/s^2.
    pub gravity: f64,
    /// Per joint: command per unit torque (1 for a torque source, the
    /// drive's `R / (N Kt)` V per N m for a DC motor).
    pub per_torque: Vec<f64>,
}

impl GravityCompensation {
    /// The torque (force) on each joint that balances gravity at `q`:
    /// `sum over bodies of m g dz_c/dq`, from subtree masses and moments
    /// ([`Robot::gravity_torques`], `O(bodies)`).
    pub fn torques(&self, q: &[f64], out: &mut [f64]) {
        self.robot.gravity_torques(q, self.gravity, out);
    }
}

/// The bandwidth of the default loops, rad/s: 2 Hz, slow against every
/// electromechanical mode a drive here has (above 100 rad/s) and fast
/// enough to follow a sweep of a few seconds.
pub const DEFAULT_BANDWIDTH: f64 = 2.0 * std::f64::consts::PI * 2.0;

impl Controller {
    /// Commands for the references `r` at coordinates `q` and speeds `qd`.
    pub fn command_into(&self, r: &[Reference], q: &[f64], qd: &[f64], out: &mut [f64]) {
        match &self.gravity {
            Some(gc) => gc.torques(q, out),
            None => out.fill(0.0),
        }
        for (k, g) in self.joints.iter().enumerate() {
            let hold = self
                .gravity
                .as_ref()
                .map_or(0.0, |gc| gc.per_torque[k] * out[k]);
            let u =
                hold + g.feedforward * r[k].qd + g.kp * (r[k].q - q[k]) + g.kd * (r[k].qd - qd[k]);
            out[k] = u.clamp(-g.limit, g.limit);
        }
    }

    /// Commands as a new vector.
    pub fn command(&self, r: &[Reference], q: &[f64], qd: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.joints.len()];
        self.command_into(r, q, qd, &mut out);
        out
    }

    /// Default loops for a robot at coordinates `q0` under gravity `gravity`:
    /// gravity compensation from the robot's description plus critically
    /// damped PD at [`DEFAULT_BANDWIDTH`] on each joint's own inertia there
    /// (the diagonal of the mass matrix, rotor included, with a floor of
    /// 1e-6 of the largest so a near-massless joint stays stable). Without
    /// the compensation a light distal joint would sag by radians at this
    /// bandwidth. A drive's torque gains become voltage gains through its
    /// steady torque per volt, `N Kt / R`.
    pub fn default_for(robot: &Robot, q0: &[f64], gravity: f64) -> Controller {
        let m = robot.mass_matrix(q0);
        let n = robot.joints.len();
        let largest = (0..n).map(|k| m[(k, k)]).fold(0.0f64, f64::max);
        let w = DEFAULT_BANDWIDTH;
        let joints = robot
            .joints
            .iter()
            .enumerate()
            .map(|(k, j)| {
                let inertia = m[(k, k)].max(1e-6 * largest);
                let (kp, kd) = (inertia * w * w, 2.0 * inertia * w);
                match &j.drive {
                    Some(d) => {
                        let per_volt = d.gear_ratio * d.motor.torque_constant / d.motor.resistance;
                        JointGains {
                            kp: kp / per_volt,
                            kd: kd / per_volt,
                            feedforward: d.motor.back_emf_constant * d.gear_ratio,
                            limit: d.voltage_limit,
                        }
                    }
                    None => JointGains {
                        kp,
                        kd,
                        feedforward: 0.0,
                        limit: j.effort.unwrap_or(f64::INFINITY),
                    },
                }
            })
            .collect();
        let per_torque = robot
            .joints
            .iter()
            .map(|j| {
                j.drive.as_ref().map_or(1.0, |d| {
                    d.motor.resistance / (d.gear_ratio * d.motor.torque_constant)
                })
            })
            .collect();
        Controller {
            joints,
            gravity: Some(GravityCompensation {
                robot: Arc::new(robot.clone()),
                gravity,
                per_torque,
            }),
        }
    }
}
