//! A single DC motor in MuJoCo, built through the project's own URDF to MJCF
//! converter, reproduces the analytic response of
//! `L di/dt = V - R i - Ke w`, `J dw/dt = Kt i - b w`.
//!
//! Tolerance: for a stable linear system, RK4's error per step is about
//! `(h |lambda|)^5 / 120` of the state, and the transient lasts about
//! `1 / (h |lambda|)` steps, so the global error is about
//! `(h |lambda|_max)^4 / 120` of the state's size. The tests allow ten times that.

use std::path::Path;

use armbond::mujoco::dc_motor::DcMotor;
use armbond::mujoco::{Data, Model};
use armbond::robot::{Drive, DriveFile, Integrator, Robot, SimOptions};
use nalgebra::{Matrix2, Vector2};

const MOTOR: DcMotor = DcMotor {
    inductance: 5.4e-3,
    resistance: 2.3,
    back_emf_constant: 0.39,
    torque_constant: 0.39,
};
const ROTOR_INERTIA: f64 = 7.2e-7;
const H: f64 = 1e-4;
const V: f64 = 12.0;

fn motor_model(link_inertia: f64, damping: f64) -> Model {
    let urdf = format!(
        r#"<robot name="motor_test">
  <link name="base"/>
  <link name="shaft">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1"/>
      <inertia ixx="{link_inertia}" ixy="0" ixz="0" iyy="{link_inertia}" iyz="0" izz="{link_inertia}"/></inertial>
  </link>
  <joint name="shaft_joint" type="continuous">
    <parent link="base"/><child link="shaft"/><axis xyz="0 0 1"/>
    <dynamics damping="{damping}" friction="0"/>
  </joint>
</robot>"#
    );
    let options = SimOptions {
        model_name: "motor_test".into(),
        timestep: H,
        integrator: Integrator::Rk4,
        gravity: 0.0,
        implicit: Vec::new(),
    };
    let drives = DriveFile {
        path: "drives.toml".into(),
        joints: [(
            "shaft_joint".to_owned(),
            Drive {
                motor: MOTOR,
                rotor_inertia: ROTOR_INERTIA,
                gear_ratio: 1.0,
                voltage_limit: 24.0,
            },
        )]
        .into_iter()
        .collect(),
        friction: Default::default(),
    };
    let robot = Robot::from_urdf_str(&urdf, Path::new("motor_test.urdf"), Some(&drives)).unwrap();
    let xml = armbond::robot::mjcf::write(&robot, &options);
    Model::from_xml_str(&xml, "motor_test.xml").unwrap()
}

/// Simulates `steps` steps at voltage V, returning (t, i, w) after each.
fn simulate(m: &Model, steps: usize) -> Vec<(f64, f64, f64)> {
    let mut d = Data::new(m);
    d.ctrl_mut()[0] = V;
    (0..steps)
        .map(|_| {
            d.step().unwrap();
            (d.time(), d.act()[0], d.qvel()[0])
        })
        .collect()
}

#[test]
fn steady_speed_and_full_transient_match_the_analytic_solution() {
    let (j_link, b) = (1e-3, 1e-3);
    let m = motor_model(j_link, b);
    let j = j_link + ROTOR_INERTIA; // armature = Je N^2 with N = 1
    let (l, r, ke, kt) = (
        MOTOR.inductance,
        MOTOR.resistance,
        MOTOR.back_emf_constant,
        MOTOR.torque_constant,
    );
    let a = Matrix2::new(-r / l, -ke / l, kt / j, -b / j);
    let w_ss = kt * V / (r * b + kt * ke);
    let x_ss = Vector2::new(b * w_ss / kt, w_ss);
    let lambda_max = a
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    let tol_rel = 10.0 * (H * lambda_max).powi(4) / 120.0;
    // 0.6 s: 50 slow time constants, so the transient has decayed below 1e-20
    // and what is left at the end is the equilibrium, which RK4 keeps exactly.
    let run = simulate(&m, 6000);
    let exact: Vec<Vector2<f64>> = run
        .iter()
        .map(|&(t, _, _)| x_ss - (a * t).exp() * x_ss)
        .collect();
    // The state's size: the largest magnitude each component reaches.
    let scale = exact
        .iter()
        .fold(Vector2::zeros(), |s: Vector2<f64>, x| s.sup(&x.abs()));
    let mut worst = 0.0f64;
    for (&(_, i, w), x) in run.iter().zip(&exact) {
        worst = worst.max(((i - x[0]) / scale[0]).abs());
        worst = worst.max(((w - x[1]) / scale[1]).abs());
    }
    assert!(
        worst <= tol_rel,
        "worst relative error {worst:e} > {tol_rel:e}"
    );
    let (_, i_end, w_end) = *run.last().unwrap();
    assert!(
        ((w_end - w_ss) / w_ss).abs() < 1e-9,
        "steady speed {w_end} vs {w_ss}"
    );
    assert!(
        ((i_end - x_ss[0]) / x_ss[0]).abs() < 1e-9,
        "steady current {i_end} vs {}",
        x_ss[0]
    );
}

#[test]
fn locked_rotor_current_rises_with_the_electrical_time_constant() {
    // A rotor of 1e6 kg m^2 barely turns: back-EMF stays below 1e-6 V here.
    let m = motor_model(1e6, 0.0);
    let tau = MOTOR.inductance / MOTOR.resistance;
    let steps = (tau / H).round() as usize;
    let run = simulate(&m, steps * 5);
    let tol = 10.0 * (H / tau).powi(4) / 120.0 + 1e-6; // + back-EMF bound, relative to V/R
    for &(t, i, w) in &run {
        let exact = V / MOTOR.resistance * (1.0 - (-t / tau).exp());
        assert!(
            ((i - exact) / (V / MOTOR.resistance)).abs() <= tol,
            "t = {t}: i = {i}, exact {exact}"
        );
        assert!(MOTOR.back_emf_constant * w < 1e-6);
    }
    // The time constant read off the response, tau = -t / ln(1 - i R / V), is L/R.
    for &(t, i, _) in &run[steps / 2..2 * steps] {
        let tau_seen = -t / (1.0 - i * MOTOR.resistance / V).ln();
        assert!(
            ((tau_seen - tau) / tau).abs() < 1e-6,
            "t = {t}: tau {tau_seen} vs L/R = {tau}"
        );
    }
}

#[test]
fn the_motor_clamps_the_voltage_to_its_control_range() {
    let m = motor_model(1e6, 0.0);
    let mut d = Data::new(&m);
    d.ctrl_mut()[0] = 1000.0; // beyond the 24 V limit
    for _ in 0..2000 {
        d.step().unwrap();
    }
    // 0.2 s = 85 electrical time constants: i = 24 V / R, not 1000 V / R.
    assert!(
        (d.act()[0] - 24.0 / MOTOR.resistance).abs() < 1e-6,
        "i = {}",
        d.act()[0]
    );
}
