//! The MuJoCo side of the harness: a robot's MJCF in MuJoCo 2.2 with its
//! DC-motor and torque actuators, behind the [`Engine`] trait.

use super::engine::{Engine, EngineError, JointState, Mismatch, Sample, refill};
use crate::mujoco::{Data, LinearlyImplicit, Model};
use crate::robot::{Follower, Joint, Robot, actuator_name};

struct JointIndex {
    /// The MuJoCo joint.
    id: usize,
    qpos: usize,
    dof: usize,
    ctrl: usize,
    /// The activation (winding current) of a DC motor.
    act: Option<usize>,
}

/// A mimic joint's place in MuJoCo: its coordinate's address, and the
/// follower it is.
struct FollowerIndex {
    qpos: usize,
    follower: Follower,
}

/// The MuJoCo joint of `j`'s name, which must be a hinge where `j` turns
/// and a slide where it slides; the mismatch names the joint.
fn joint_of_kind(model: &Model, j: &Joint) -> Result<usize, EngineError> {
    let id = model.joint_id(&j.name)?;
    if model.joint_is_slide(id) == j.kind.is_rotational() {
        return Err(Mismatch::JointKind {
            joint: j.name.clone(),
            mjcf: if model.joint_is_slide(id) {
                "slide"
            } else {
                "hinge"
            },
            robot: j.kind,
        }
        .into());
    }
    Ok(id)
}

/// A MuJoCo model of a robot and its state.
pub struct MujocoEngine<'m> {
    data: Data<'m>,
    index: Vec<JointIndex>,
    followers: Vec<FollowerIndex>,
    /// With the linearly implicit Euler: the scheme on the MuJoCo joints
    /// whose own dissipation each step takes implicitly; `None`: MuJoCo's
    /// own step.
    implicit: Option<LinearlyImplicit>,
    /// Whether `data` holds the forward pass at its state and controls (set
    /// by `evaluate_into`), so MuJoCo's own step can skip its forward pass
    /// ([`Data::step_after_forward`]): the harness evaluates and then steps
    /// at every step, and the forward pass is most of a step's cost.
    forward_current: bool,
}

impl<'m> MujocoEngine<'m> {
    /// Wraps a model made from `robot`: each joint must exist with the
    /// robot's type and axis, and its actuator (named by
    /// [`actuator_name`]) must act on it and be a DC motor exactly where the
    /// robot has a drive. Anything else is an error naming the joint.
    pub fn new(model: &'m Model, robot: &Robot) -> Result<Self, EngineError> {
        let mut index = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let id = joint_of_kind(model, j)?;
            let motor = actuator_name(&j.name);
            let a = model.actuator_id(&motor)?;
            if model.actuator_joint(a) != Some(id) {
                return Err(Mismatch::Actuator {
                    actuator: motor,
                    joint: j.name.clone(),
                }
                .into());
            }
            let is_motor = crate::mujoco::dc_motor::motor_of(model, a).is_some()
                || model.actuator_native_dcmotor(a);
            let act = model.actuator_act_adr(a);
            match (&j.drive, is_motor, act) {
                (Some(_), true, Some(_)) | (None, false, None) => {}
                (Some(_), _, _) => {
                    return Err(Mismatch::NotMotor {
                        actuator: motor,
                        joint: j.name.clone(),
                    }
                    .into());
                }
                (None, _, _) => {
                    return Err(Mismatch::Dynamics {
                        actuator: motor,
                        joint: j.name.clone(),
                    }
                    .into());
                }
            }
            index.push(JointIndex {
                id,
                qpos: model.joint_qpos_adr(id),
                dof: model.joint_dof_adr(id),
                ctrl: a,
                act,
            });
        }
        let mut followers = Vec::with_capacity(robot.followers.len());
        for f in &robot.followers {
            let id = joint_of_kind(model, &f.joint)?;
            followers.push(FollowerIndex {
                qpos: model.joint_qpos_adr(id),
                follower: f.clone(),
            });
        }
        Ok(MujocoEngine {
            data: Data::new(model),
            index,
            followers,
            implicit: None,
            forward_current: false,
        })
    }

    /// The same engine stepping by the linearly implicit Euler in the own
    /// dissipation of the robot's joints `joints` (indices into the
    /// robot's joints), in place of the model's integrator: what the bond
    /// graph steps with [`crate::robot::Integrator::LinearlyImplicitEuler`].
    pub fn stepping_implicit(mut self, joints: &[usize]) -> Result<Self, EngineError> {
        let ids = joints
            .iter()
            .map(|&k| {
                self.index.get(k).map(|ix| ix.id).ok_or_else(|| {
                    EngineError::Implicit(format!(
                        "joint #{k} is to be taken implicitly, but the robot has {} joints",
                        self.index.len()
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.implicit = Some(LinearlyImplicit::new(
            ids,
            crate::bondgraph::integrate::IMPLICIT_REFRESH_STEPS,
        ));
        Ok(self)
    }

    /// The MuJoCo data, for checks beyond the trait.
    pub fn data(&mut self) -> &mut Data<'m> {
        // The caller may change the state.
        self.forward_current = false;
        &mut self.data
    }

    /// The joints' coordinates, speeds and actuator states into `q`, `qd`,
    /// `i`.
    fn joint_state(&self, q: &mut Vec<f64>, qd: &mut Vec<f64>, i: &mut Vec<f64>) {
        let (qpos, qvel, act) = (self.data.qpos(), self.data.qvel(), self.data.act());
        refill(q, self.index.iter().map(|ix| qpos[ix.qpos]));
        refill(qd, self.index.iter().map(|ix| qvel[ix.dof]));
        refill(
            i,
            self.index.iter().map(|ix| ix.act.map_or(0.0, |a| act[a])),
        );
    }

    fn set_ctrl(&mut self, u: &[f64]) {
        let ctrl = self.data.ctrl_mut();
        for (ix, &v) in self.index.iter().zip(u) {
            if ctrl[ix.ctrl].to_bits() != v.to_bits() {
                self.forward_current = false;
            }
            ctrl[ix.ctrl] = v;
        }
    }
}

impl Engine for MujocoEngine<'_> {
    fn name(&self) -> &'static str {
        "mujoco"
    }

    fn n_joints(&self) -> usize {
        self.index.len()
    }

    fn reset(&mut self, q: &[f64]) -> Result<(), EngineError> {
        self.data.reset();
        self.forward_current = false;
        if let Some(scheme) = &mut self.implicit {
            scheme.restart();
        }
        let qpos = self.data.qpos_mut();
        for (ix, &qk) in self.index.iter().zip(q) {
            qpos[ix.qpos] = qk;
        }
        // Mimic joints start where their constraints hold them.
        for f in &self.followers {
            qpos[f.qpos] = f.follower.coordinate(q[f.follower.leader]);
        }
        Ok(())
    }

    fn state_into(&self, out: &mut JointState) {
        out.t = self.data.time();
        self.joint_state(&mut out.q, &mut out.qd, &mut out.i);
    }

    fn evaluate_into(&mut self, u: &[f64], out: &mut Sample) -> Result<(), EngineError> {
        self.set_ctrl(u);
        self.forward_current = false;
        self.data.forward()?;
        self.forward_current = true;
        out.t = self.data.time();
        self.joint_state(&mut out.q, &mut out.qd, &mut out.i);
        let qacc = self.data.qacc();
        let frc = self.data.qfrc_actuator();
        let armature = self.data.model().dof_armature();
        refill(&mut out.qdd, self.index.iter().map(|ix| qacc[ix.dof]));
        // The torque on the link: the actuator's joint torque less what
        // accelerates the rotor (the armature Je N^2; 0 without a drive).
        refill(
            &mut out.tau,
            self.index
                .iter()
                .zip(&out.qdd)
                .map(|(ix, a)| frc[ix.dof] - armature[ix.dof] * a),
        );
        out.finish(u);
        Ok(())
    }

    fn step(&mut self, u: &[f64]) -> Result<(), EngineError> {
        self.set_ctrl(u);
        // Taken before stepping: the step changes the state.
        let current = std::mem::take(&mut self.forward_current);
        match &mut self.implicit {
            Some(scheme) if current => scheme.step_after_forward(&mut self.data)?,
            Some(scheme) => scheme.step(&mut self.data)?,
            None => {
                if !(current && self.data.step_after_forward()?) {
                    self.data.step()?;
                }
            }
        }
        Ok(())
    }

    fn timestep(&self) -> f64 {
        self.data.model().timestep()
    }
}
