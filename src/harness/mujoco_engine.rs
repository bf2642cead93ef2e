//! The MuJoCo side of the harness: the arm's MJCF in MuJoCo 2.2 with its
//! DC-motor actuators, behind the [`Engine`] trait.

use super::engine::{Engine, EngineError, JointState, Sample};
use crate::mujoco::{Data, Model};

/// Names of the joints and their motors, in the harness's order (V, VI).
pub const JOINTS: [&str; 2] = ["joint5", "joint6"];
/// Actuator names, in the harness's order.
pub const MOTORS: [&str; 2] = ["motor5", "motor6"];

struct Index {
    qpos: [usize; 2],
    dof: [usize; 2],
    act: [usize; 2],
    ctrl: [usize; 2],
}

/// A MuJoCo model of the arm and its state.
pub struct MujocoEngine<'m> {
    data: Data<'m>,
    index: Index,
}

impl<'m> MujocoEngine<'m> {
    /// Wraps a model with joints `joint5`, `joint6` and DC motors `motor5`, `motor6`.
    pub fn new(model: &'m Model) -> Result<Self, EngineError> {
        let mut index = Index {
            qpos: [0; 2],
            dof: [0; 2],
            act: [0; 2],
            ctrl: [0; 2],
        };
        for k in 0..2 {
            let j = model.joint_id(JOINTS[k])?;
            let a = model.actuator_id(MOTORS[k])?;
            index.qpos[k] = model.joint_qpos_adr(j);
            index.dof[k] = model.joint_dof_adr(j);
            index.ctrl[k] = a;
            let not_motor = || {
                EngineError::Model(format!(
                    "actuator `{}` is not a user-dynamics DC motor (dyntype=\"user\")",
                    MOTORS[k]
                ))
            };
            crate::mujoco::dc_motor::motor_of(model, a).ok_or_else(not_motor)?;
            index.act[k] = model.actuator_act_adr(a).ok_or_else(not_motor)?;
        }
        Ok(MujocoEngine {
            data: Data::new(model),
            index,
        })
    }

    /// The MuJoCo data, for checks beyond the trait.
    pub fn data(&mut self) -> &mut Data<'m> {
        &mut self.data
    }

    fn set_ctrl(&mut self, u: [f64; 2]) {
        let ctrl = self.data.ctrl_mut();
        for k in 0..2 {
            ctrl[self.index.ctrl[k]] = u[k];
        }
    }
}

impl Engine for MujocoEngine<'_> {
    fn name(&self) -> &'static str {
        "mujoco"
    }

    fn reset(&mut self, q: [f64; 2]) -> Result<(), EngineError> {
        self.data.reset();
        let adr = self.index.qpos;
        let qpos = self.data.qpos_mut();
        for (k, qk) in q.into_iter().enumerate() {
            qpos[adr[k]] = qk;
        }
        Ok(())
    }

    fn state(&self) -> JointState {
        let (qpos, qvel, act) = (self.data.qpos(), self.data.qvel(), self.data.act());
        let ix = &self.index;
        JointState {
            t: self.data.time(),
            q: std::array::from_fn(|k| qpos[ix.qpos[k]]),
            qd: std::array::from_fn(|k| qvel[ix.dof[k]]),
            i: std::array::from_fn(|k| act[ix.act[k]]),
        }
    }

    fn evaluate(&mut self, u: [f64; 2]) -> Result<Sample, EngineError> {
        self.set_ctrl(u);
        self.data.forward()?;
        let s = self.state();
        let ix = &self.index;
        let qacc = self.data.qacc();
        let frc = self.data.qfrc_actuator();
        let armature = self.data.model().dof_armature();
        let qdd: [f64; 2] = std::array::from_fn(|k| qacc[ix.dof[k]]);
        // The gearbox output torque on the link: the actuator's joint torque
        // N Kt i less what accelerates the rotor (the armature Je N^2).
        let tau: [f64; 2] = std::array::from_fn(|k| frc[ix.dof[k]] - armature[ix.dof[k]] * qdd[k]);
        Ok(Sample::new(s, qdd, u, tau))
    }

    fn step(&mut self, u: [f64; 2]) -> Result<(), EngineError> {
        self.set_ctrl(u);
        self.data.step()?;
        Ok(())
    }

    fn timestep(&self) -> f64 {
        self.data.model().timestep()
    }
}
