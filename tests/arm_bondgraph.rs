//! The arm's bond graph against MuJoCo on the same URDF: the generalized
//! inertia it implies equals `mj_fullM` (armature included), its gravity
//! torques equal `qfrc_bias` at rest, and with velocity its Coriolis and
//! centrifugal torques agree too, at 100 random poses in every load mode.

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self};
use armbond::mujoco::{Data, Model};
use armbond::robot::bondgraph::RobotGraph as ArmGraph;
use nalgebra::{Matrix2, Vector2};

mod common;
use common::Rng;

/// Joint accelerations of the bond graph at angles q, speeds qd, zero
/// currents, with external joint torques tau.
fn qdd(arm: &ArmGraph, q: [f64; 2], qd: [f64; 2], tau: [f64; 2]) -> Vector2<f64> {
    let mut x = arm.rest_state(&q);
    for (k, j) in arm.joints.iter().enumerate() {
        x[j.momentum_state] = qd[k] / j.momentum_factor;
    }
    let mut u = vec![0.0; arm.model.n_inputs()];
    arm.inputs_into(&[0.0, 0.0], &tau, &mut u);
    let mut ws = arm.model.workspace();
    let mut dx = vec![0.0; x.len()];
    arm.model.evaluate(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
    Vector2::from_fn(|k, _| dx[arm.joints[k].momentum_state] * arm.joints[k].momentum_factor)
}

/// M and bias c + g of the bond graph: M^-1 column k = qdd(e_k) - qdd(0).
fn bond_graph_dynamics(arm: &ArmGraph, q: [f64; 2], qd: [f64; 2]) -> (Matrix2<f64>, Vector2<f64>) {
    let free = qdd(arm, q, qd, [0.0, 0.0]);
    let minv = Matrix2::from_columns(&[
        qdd(arm, q, qd, [1.0, 0.0]) - free,
        qdd(arm, q, qd, [0.0, 1.0]) - free,
    ]);
    let m = minv.try_inverse().unwrap();
    (m, -(m * free))
}

fn mujoco_dynamics(model: &Model, q: [f64; 2], qd: [f64; 2]) -> (Matrix2<f64>, Vector2<f64>) {
    let mut d = Data::new(model);
    let (j5, j6) = (
        model.joint_id("joint5").unwrap(),
        model.joint_id("joint6").unwrap(),
    );
    let (a5, a6) = (model.joint_qpos_adr(j5), model.joint_qpos_adr(j6));
    let (v5, v6) = (model.joint_dof_adr(j5), model.joint_dof_adr(j6));
    d.qpos_mut()[a5] = q[0];
    d.qpos_mut()[a6] = q[1];
    d.qvel_mut()[v5] = qd[0];
    d.qvel_mut()[v6] = qd[1];
    d.forward().unwrap();
    let full = d.full_mass_matrix();
    let nv = model.nv();
    let idx = [v5, v6];
    let m = Matrix2::from_fn(|r, c| full[idx[r] * nv + idx[c]]);
    let bias = Vector2::new(d.qfrc_bias()[v5], d.qfrc_bias()[v6]);
    (m, bias)
}

#[test]
fn paper_states_are_named() {
    let p = ArmParams::builtin();
    let arm = arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap();
    let state = |n: &str| arm::bondgraph::state(&arm, n);
    let names: Vec<&str> = arm.model.states().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(state("p1").map(|i| names[i]), Some("rod5.I3"), "{names:?}");
    assert_eq!(state("p5").map(|i| names[i]), Some("rod6.I3"));
    assert_eq!(state("p65").map(|i| names[i]), Some("joint5.winding"));
    assert_eq!(state("p74").map(|i| names[i]), Some("joint6.winding"));
    // The four paper states plus the two angles, nothing else.
    assert_eq!(arm.model.n_states(), 6, "{names:?}");
    // Only the two joint accelerations are solved for at each evaluation.
    assert_eq!(arm.model.n_unknowns(), 2);
    assert!(arm.model.algebraic_loops().is_empty());
}

#[test]
fn inertia_gravity_and_bias_equal_mujoco_at_random_poses() {
    let p = ArmParams::builtin();
    let mut rng = Rng(0x9E3779B97F4A7C15);
    for mode in LoadMode::ALL {
        let arm = arm::bondgraph::for_mode(&p, mode).unwrap();
        let mj = Model::from_xml_str(&arm::mjcf_for_mode(&p, mode).unwrap(), "arm.xml").unwrap();
        let (mut worst_m, mut worst_g, mut worst_c) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..100 {
            let q = [rng.range(4.0), rng.range(4.0)];
            let qd = [rng.range(2.0), rng.range(2.0)];
            let (mb, gb) = bond_graph_dynamics(&arm, q, [0.0, 0.0]);
            let (mm, gm) = mujoco_dynamics(&mj, q, [0.0, 0.0]);
            worst_m = worst_m.max((mb - mm).abs().max() / mm.abs().max());
            worst_g = worst_g.max((gb - gm).abs().max() / gm.abs().max().max(1e-3));
            let (_, cb) = bond_graph_dynamics(&arm, q, qd);
            let (_, cm) = mujoco_dynamics(&mj, q, qd);
            worst_c = worst_c.max((cb - cm).abs().max() / cm.abs().max().max(1e-3));
        }
        eprintln!("{mode}: M {worst_m:.2e}, gravity {worst_g:.2e}, bias {worst_c:.2e}");
        assert!(worst_m < 1e-12, "{mode}: M differs by {worst_m:e} relative");
        assert!(
            worst_g < 1e-12,
            "{mode}: gravity torque differs by {worst_g:e} relative"
        );
        assert!(
            worst_c < 1e-12,
            "{mode}: bias torque differs by {worst_c:e} relative"
        );
    }
}
