//! Inverse dynamics from the bond graph equal `mj_inverse` along a trajectory,
//! and `converge` shows MuJoCo's integrators at their orders against the bond
//! graph's reference solution.

use armbond::arm::motions::Motion;
use armbond::arm::params::{ArmParams, Integrator, LoadMode};
use armbond::harness::analysis::{convergence, inverse_dynamics, inverse_max_relative};

#[test]
fn inverse_dynamics_agree_with_mj_inverse_in_every_mode() {
    let p = ArmParams::builtin();
    for mode in LoadMode::ALL {
        let s = armbond::arm::scenario(&p, &p, mode, &Default::default()).unwrap();
        let rows = inverse_dynamics(&s, Motion::Both.name(), 50, &Default::default()).unwrap();
        let rel = inverse_max_relative(&rows);
        assert!(rel < 1e-9, "{mode}: {rel:e}");
        assert!(
            rows.iter().any(|r| r.tau_mujoco[0].abs() > 0.1),
            "the torques are not trivial"
        );
    }
}

#[test]
fn mujoco_rk4_and_euler_converge_at_their_orders() {
    let p = ArmParams::builtin();
    for (integrator, dt, expected) in [
        (Integrator::Rk4, 1.6e-3, 4.0),
        (Integrator::Euler, 1e-4, 1.0),
    ] {
        let mut q = p.clone();
        q.simulation.integrator = integrator;
        let s = armbond::arm::scenario(&q, &q, LoadMode::Harvest, &Default::default()).unwrap();
        let rows = convergence(&s, Motion::V.name(), dt, 2, 1e-12, &Default::default()).unwrap();
        for r in &rows[1..] {
            let (oq, oi) = (r.order_q.unwrap(), r.order_i.unwrap());
            assert!(
                (oq - expected).abs() < 0.5 && (oi - expected).abs() < 0.5,
                "{integrator} dt {}: orders {oq}, {oi}",
                r.dt
            );
        }
    }
}
