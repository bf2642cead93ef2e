//! The arm's bond graph run through the harness: the joint V response with
//! gravity off matches the closed-form motor + gearbox + load solution, the
//! energy ledger balances over the 12 s motion, and in matched mode (same
//! scheme, same step) it agrees with MuJoCo to near round-off.

use armbond::arm::motions::Motion;
use armbond::arm::params::{ArmParams, Integrator, LoadMode};
use armbond::arm::{self};
use armbond::bondgraph::reference::linear_exact;
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::engine::{self, Engine};
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::mujoco::Model;
use nalgebra::{DMatrix, DVector};

#[test]
fn joint_v_without_gravity_is_the_analytic_motor_gearbox_load() {
    let mut p = ArmParams::builtin();
    p.gravity = 0.0;
    let arm = arm::bondgraph::for_mode(&p, LoadMode::Idle).unwrap();
    // Joint VI at 0 is an equilibrium of the gravity-free arm turning about
    // joint V (rod 6's centre of mass lies on the line through joint VI's
    // axis, and its principal axes are aligned with joint V's): it stays
    // there, which the test checks, so joint V sees a constant inertia.
    let (r5, r6) = (&p.rod5, &p.rod6);
    let n = p.joint5.gear_ratio;
    let j_load = r5.inertia.izz
        + r5.mass * r5.com_distance.powi(2)
        + r6.inertia.iyy
        + r6.mass * (r5.length + r6.com_distance).powi(2);
    let j_eq = j_load + p.motor.rotor_inertia * n * n;
    let (l, r, k) = (
        p.motor.inductance,
        p.motor.resistance,
        p.motor.torque_constant,
    );
    let v = 6.0;
    // States (i, w): L i' = V - R i - k N w; J_eq w' = N k i.
    let a = DMatrix::from_row_slice(2, 2, &[-r / l, -k * n / l, n * k / j_eq, 0.0]);
    let exact = linear_exact(a, DVector::from_vec(vec![v / l, 0.0]), vec![0.0, 0.0]);
    let mut eng = BondGraphEngine::new(&arm, Scheme::Adaptive(1e-12), 1e-3).unwrap();
    eng.reset(&[0.0, 0.0]).unwrap();
    let mut worst = [0.0f64; 2];
    for step in 1..=300 {
        eng.step(&[v, 0.0]).unwrap();
        let s = eng.state();
        let x = exact(step as f64 * 1e-3);
        worst[0] = worst[0].max((s.i[0] - x[0]).abs() / (v / r));
        worst[1] = worst[1].max((s.qd[0] - x[1]).abs() / (v / (k * n)));
        assert!(
            s.q[1].abs() < 1e-12 && s.qd[1].abs() < 1e-12,
            "joint VI moved: {:?}",
            s
        );
    }
    assert!(
        worst[0] < 1e-9 && worst[1] < 1e-9,
        "relative errors (current, speed) {worst:?}"
    );
}

#[test]
fn energy_ledger_balances_over_the_twelve_second_motion() {
    let p = ArmParams::builtin();
    let c = arm::controller(&p);
    for mode in LoadMode::ALL {
        let arm = arm::bondgraph::for_mode(&p, mode).unwrap();
        let mut eng = BondGraphEngine::new(
            &arm,
            Scheme::Fixed(p.simulation.integrator),
            p.simulation.timestep,
        )
        .unwrap();
        let run = engine::run(
            &mut eng,
            &Motion::Both.trajectory(&p),
            &c,
            1000,
            &Default::default(),
        )
        .unwrap();
        let ledger = eng.ledger().unwrap();
        let energy = arm.summarize(&ledger);
        // The energy supplied: what the two voltage sources deliver (the
        // gravity sources' share is work against gravity, counted apart).
        let supplied: f64 = energy.joints.iter().map(|j| j.electrical_in).sum();
        assert!(
            ledger.residual().abs() <= 1e-9 * supplied.abs(),
            "{mode}: {energy}"
        );
        // The paper's E(t) (integral of p5 + p6, trapezoidal in the harness)
        // equals the mechanical energy delivered: the kinetic energy of the
        // links plus the work against gravity, to the quadrature's accuracy:
        // trapezoidal at dt = 1e-4 s is O(dt^2); measured 1.3e-8 relative.
        let links: f64 = energy.bodies.iter().map(|b| b.kinetic).sum();
        let e = run.last().unwrap().e;
        assert!(
            (e - links - energy.gravity_work).abs() < 1e-6 * energy.gravity_work.abs(),
            "{mode}: E = {e}, {energy}"
        );
    }
}

fn matched(mode: LoadMode, motion: Motion, integrator: Integrator) -> (f64, f64) {
    let mut p = ArmParams::builtin();
    p.simulation.integrator = integrator;
    let c = arm::controller(&p);
    let traj = motion.trajectory(&p);
    let model = Model::from_xml_str(&arm::mjcf_for_mode(&p, mode).unwrap(), "arm.xml").unwrap();
    let mut mj = MujocoEngine::new(&model, &arm::robot(&p, mode).unwrap()).unwrap();
    let a = engine::run(&mut mj, &traj, &c, 1, &Default::default()).unwrap();
    let arm_graph = arm::bondgraph::for_mode(&p, mode).unwrap();
    let mut bg =
        BondGraphEngine::new(&arm_graph, Scheme::Fixed(integrator), p.simulation.timestep).unwrap();
    let b = engine::run(&mut bg, &traj, &c, 1, &Default::default()).unwrap();
    let dq = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| (0..2).map(move |k| (x.q[k] - y.q[k]).abs()))
        .fold(0.0, f64::max);
    let di = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| (0..2).map(move |k| (x.i[k] - y.i[k]).abs()))
        .fold(0.0, f64::max);
    (dq, di)
}

#[test]
fn matched_mode_agrees_with_mujoco_to_near_round_off() {
    for integrator in [Integrator::Rk4, Integrator::Euler] {
        let (dq, di) = matched(LoadMode::Harvest, Motion::Both, integrator);
        eprintln!("harvest both {integrator}: max |dq| {dq:.2e} rad, max |di| {di:.2e} A");
        assert!(dq < 1e-9, "{integrator}: max |dq| = {dq:e} rad");
        assert!(di < 1e-9, "{integrator}: max |di| = {di:e} A");
    }
}

/// Regression: `step` may start from the rates `evaluate` just computed; the
/// result must be the same, bit for bit, as a step that evaluates afresh.
#[test]
fn stepping_from_evaluated_rates_changes_nothing() {
    let p = ArmParams::builtin();
    let arm = arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap();
    for integrator in [Integrator::Rk4, Integrator::Euler] {
        let mut a =
            BondGraphEngine::new(&arm, Scheme::Fixed(integrator), p.simulation.timestep).unwrap();
        let mut b =
            BondGraphEngine::new(&arm, Scheme::Fixed(integrator), p.simulation.timestep).unwrap();
        a.reset(&[p.joint5.start, p.joint6.start]).unwrap();
        b.reset(&[p.joint5.start, p.joint6.start]).unwrap();
        for k in 0..500 {
            let u = [3.0 + (k as f64 * 0.01).sin(), -2.0];
            a.evaluate(&u).unwrap();
            a.step(&u).unwrap();
            b.step(&u).unwrap();
        }
        assert_eq!(a.state(), b.state(), "{integrator}");
    }
}
