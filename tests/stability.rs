//! The up-front step check (`bondgraph::stability`) against closed forms:
//! the stability limits of RK4 and of the semi-implicit Euler on models
//! whose modes are known exactly, and the commands that refuse a step above
//! the limit before running.

use std::path::Path;

use armbond::bondgraph::file;
use armbond::bondgraph::integrate::{IntegrateError, Integrator, Rk4, SemiImplicitEuler};
use armbond::bondgraph::simulate::System;
use armbond::bondgraph::stability::{StepStability, check_step, suggested_step};

mod common;
use common::{armbond, quick_bench, temp_dir};

/// RK4's stability interval on the negative real axis: the root of
/// `1 + z + z^2/2 + z^3/6 + z^4/24 = -1`... that is, `|R(-x)| = 1` at
/// x = 2.785293563405282 (Hairer and Wanner, Solving ODEs II, IV.2).
const RK4_REAL: f64 = 2.785_293_563_405_282;
/// RK4's interval on the imaginary axis: `|R(iy)| = 1` at y = 2 sqrt 2.
const RK4_IMAGINARY: f64 = 2.0 * std::f64::consts::SQRT_2;

fn rk4(h: f64) -> Result<Box<dyn Integrator>, IntegrateError> {
    Ok(Box::new(Rk4::new(h)?))
}
fn euler(h: f64) -> Result<Box<dyn Integrator>, IntegrateError> {
    Ok(Box::new(SemiImplicitEuler::new(h)?))
}

fn check(
    model: &str,
    make: &dyn Fn(f64) -> Result<Box<dyn Integrator>, IntegrateError>,
    h: f64,
) -> StepStability {
    let mf = file::parse(model, Path::new("test.toml")).unwrap();
    let mut sys = System::new(&mf.model);
    check_step(&mut sys, make, 0.0, &mf.initial, h).unwrap()
}

/// A capacitor discharging through a resistor: one real mode -1/(RC),
/// RC = 1 ms.
const RC: &str = r#"
[[element]]
name = "n"
kind = "0"
[[element]]
name = "cap"
kind = "C"
value = 1e-3
[[element]]
name = "res"
kind = "R"
value = 1.0
[[bond]]
name = "a"
from = "n"
to = "cap"
[[bond]]
name = "b"
from = "n"
to = "res"
[initial]
"#;

/// A mass on a spring: modes +-i w, w = 1/sqrt(I C) = 1000 rad/s.
const SPRING_MASS: &str = r#"
[[element]]
name = "j"
kind = "1"
[[element]]
name = "mass"
kind = "I"
value = 1e-3
[[element]]
name = "spring"
kind = "C"
value = 1e-3
[[bond]]
name = "a"
from = "j"
to = "mass"
[[bond]]
name = "b"
from = "j"
to = "spring"
[initial]
"#;

/// The limit found lies above the true one by about
/// `GROWTH_TOLERANCE / slope` (see its documentation: `shift`, relative),
/// plus the bisection's stopping ratio of 1e-4; the differences are exact
/// on a linear model.
fn assert_limit(c: &StepStability, expected: f64, shift: f64) {
    assert!(!c.is_stable(), "{c:?}");
    let limit = c.limit.expect("a limit is found");
    let rel = limit / expected - 1.0;
    assert!(
        rel > -1e-4 && rel < shift + 1e-4,
        "limit {limit:e} s against {expected:e} s (relative {rel:e})"
    );
}

#[test]
fn rk4_limit_on_a_real_mode_is_2_785_over_the_rate() {
    let c = check(RC, &rk4, 3e-3);
    assert!((c.fastest_rate - 1e3).abs() < 1e-6, "{c:?}");
    assert_limit(&c, RK4_REAL / 1e3, 2.5e-4);
    // Just inside the limit the step is stable.
    assert!(check(RC, &rk4, 0.99 * RK4_REAL / 1e3).is_stable());
}

#[test]
fn euler_limit_on_a_real_mode_is_2_over_the_rate() {
    // With no momentum to take a new value from, the charge's update reads
    // only the old state: explicit Euler's |1 + h lambda| <= 1.
    assert_limit(&check(RC, &euler, 3e-3), 2.0 / 1e3, 5e-4);
}

#[test]
fn rk4_limit_on_an_undamped_oscillator_is_2_sqrt_2_over_w() {
    assert_limit(&check(SPRING_MASS, &rk4, 4e-3), RK4_IMAGINARY / 1e3, 1.5e-4);
    assert!(check(SPRING_MASS, &rk4, 2.8e-3).is_stable());
}

#[test]
fn euler_on_an_undamped_oscillator_is_symplectic_with_limit_2_over_w() {
    // The spring's charge is updated with the new flow, so on the I-C pair
    // the semi-implicit Euler is symplectic: amplification exactly 1 up to
    // h w = 2, then real eigenvalues and growth.
    let inside = check(SPRING_MASS, &euler, 1.9e-3);
    assert!(inside.is_stable(), "{inside:?}");
    assert!((inside.amplification - 1.0).abs() < 1e-9, "{inside:?}");
    assert_limit(&check(SPRING_MASS, &euler, 2.1e-3), 2.0 / 1e3, 1e-6);
}

#[test]
fn suggested_steps_are_half_the_limit_rounded_down_to_1_2_5() {
    assert_eq!(suggested_step(2.806e-3), 1e-3);
    assert_eq!(suggested_step(4.5e-3), 2e-3);
    assert_eq!(suggested_step(1.2e-2), 5e-3);
    // The decimal a user types, not 5.0 x 10^-17 (5.0000000000000005e-17).
    assert_eq!(suggested_step(1.9e-16), 5e-17);
    assert_eq!(format!("{:e}", suggested_step(1.9e-16)), "5e-17");
}

#[test]
fn graph_simulate_refuses_a_step_above_the_limit_before_running() {
    let dir = temp_dir("graph");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/dc_motor_gearbox.toml");
    let out = armbond(
        &[
            "graph",
            model.to_str().unwrap(),
            "--dot",
            "m.dot",
            "--simulate",
            "5",
            "--integrator",
            "rk4",
            "--dt",
            "0.01",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("RK4 at a step of 1e-2 s is unstable")
            && stderr.contains("stability limit here is about 2.8")
            && stderr.contains("use a step of at most 1e-3 s"),
        "{stderr}"
    );
}

#[test]
fn simulate_refuses_an_unstable_parameter_file_step_and_writes_nothing() {
    // The arm at RK4 3e-3 s (the electromechanical mode near 1200 1/s has
    // its limit near 2.5e-3 s) and at Euler 1e-3 s (limit near 3e-4 s).
    let dir = temp_dir("params");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("timestep = "))
        .unwrap()
        .to_owned();
    for (dt, integrator, limit) in [("3e-3", "RK4", "2.4"), ("1e-3", "Euler", "3.0")] {
        let edited = text.replace(&line, &line.replace("1.0e-4", dt)).replace(
            "integrator = \"RK4\"",
            &format!("integrator = \"{integrator}\""),
        );
        std::fs::write(dir.join("p.toml"), edited).unwrap();
        let out = armbond(
            &[
                "simulate",
                "--params",
                "p.toml",
                "--mode",
                "idle",
                "--out-dir",
                "out",
            ],
            &dir,
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(&format!("{integrator} at a step of"))
                && stderr.contains(&format!("stability limit here is about {limit}")),
            "{stderr}"
        );
        assert!(!dir.join("out").exists(), "nothing written");
    }
}

#[test]
fn spectral_radius_of_known_matrices() {
    use armbond::bondgraph::stability::spectral_radius;
    use nalgebra::DMatrix;
    // The nilpotent Jacobian that hung nalgebra's Schur decomposition.
    let nil = DMatrix::from_row_slice(
        4,
        4,
        &[
            0.0, 0.0, 0.0, -4.20285, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 166.7, 0.0, 0.0,
        ],
    );
    assert_eq!(spectral_radius(&nil), 0.0);
    // A rotation scaled by 0.9: complex pair of modulus 0.9.
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let rot = DMatrix::from_row_slice(2, 2, &[0.9 * c, -0.9 * s, 0.9 * s, 0.9 * c]);
    assert!((spectral_radius(&rot) - 0.9).abs() < 1e-12);
    // A Jordan block at 1 (a free joint's position under a step): radius 1
    // though its powers grow linearly.
    let jordan = DMatrix::from_row_slice(2, 2, &[1.0, 1e-3, 0.0, 1.0]);
    assert!((spectral_radius(&jordan) - 1.0).abs() < 1e-10);
    // Non-normal with a dominant real eigenvalue 3.
    let upper = DMatrix::from_row_slice(3, 3, &[3.0, 100.0, 0.0, 0.0, -2.0, 5.0, 0.0, 0.0, 0.5]);
    assert!((spectral_radius(&upper) - 3.0).abs() < 1e-10);
}

#[test]
fn a_huge_gear_ratio_leaves_the_winding_rotor_oscillation_as_the_fastest_mode() {
    // As N grows the load decouples from the motor (it is reflected as
    // J / N^2), and the fastest mode tends to the winding-rotor
    // oscillation, sqrt(K^2 / (L Je)) = 6254.6 1/s with Table 3's motor:
    // far inside RK4's interval at 1e-4 s. A gear ratio of 1e12 was once
    // refused here as an unstable step, limit 3.5e-6 s: the unknown's rate
    // was read back from its implicit row, whose coefficients scale as N^2
    // (1e24), and the round-off made the one-step map look like it grew
    // by 599. The rate is now the solved unknown itself.
    use armbond::arm::params::{ArmParams, LoadMode};
    let mut p = ArmParams::builtin();
    let m = &p.motor;
    let expected =
        (m.torque_constant * m.back_emf_constant / (m.inductance * m.rotor_inertia)).sqrt();
    for n in [1e6, 1e9, 1e12] {
        p.joint5.gear_ratio = n;
        p.joint6.gear_ratio = n;
        let g = armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap();
        let mut system = System::new(&g.model);
        let x0 = g.rest_state(&[p.joint5.start, p.joint6.start]);
        let c = check_step(&mut system, &rk4, 0.0, &x0, 1e-4).unwrap();
        eprintln!(
            "N = {n:e}: fastest mode {:e} 1/s, expected {expected:e}",
            c.fastest_rate
        );
        assert!(
            (c.fastest_rate - expected).abs() <= 1e-6 * expected,
            "N = {n:e}: fastest mode {} 1/s, expected {expected}",
            c.fastest_rate
        );
        assert!(c.is_stable(), "N = {n:e}: {c:?}");
    }
}

/// A mass driven by a force input `u`, nothing else: a free mass, whose
/// open model allows any step.
const DRIVEN_MASS: &str = r#"
[[input]]
name = "u"
[[element]]
name = "drive"
kind = "Se"
input = "u"
[[element]]
name = "j"
kind = "1"
[[element]]
name = "mass"
kind = "I"
value = 2.0
[[bond]]
name = "a"
from = "drive"
to = "j"
[[bond]]
name = "b"
from = "j"
to = "mass"
"#;

/// Under velocity feedback `u = -kd v` held over each step, one step maps
/// the speed `v -> (1 - h kd / m) v` exactly, by RK4 and by the
/// semi-implicit Euler alike (the force is constant over the step, so
/// every stage agrees): stable up to `h = 2 m / kd`, where the open model
/// has no limit, and below RK4's continuous-time limit of 2.785 m / kd,
/// because the command is held, not re-evaluated at the stages.
#[test]
fn a_loop_closed_by_feedback_held_over_the_step_has_its_own_limit() {
    use armbond::bondgraph::stability::check_step_with;
    let mf = file::parse(DRIVEN_MASS, Path::new("driven_mass.toml")).unwrap();
    let (m, kd) = (2.0, 4000.0);
    let limit = 2.0 * m / kd;
    let feedback = |x: &[f64], u: &mut [f64]| u[0] = -kd * x[0] / m;
    for make in [&rk4 as &dyn Fn(f64) -> _, &euler] {
        let mut sys = System::new(&mf.model);
        let open = check_step(&mut sys, make, 0.0, &mf.initial, 10.0 * limit).unwrap();
        assert!(open.is_stable(), "{open:?}");
        let mut closed = |h| check_step_with(&mut sys, make, 0.0, &mf.initial, h, Some(&feedback));
        let below = closed(0.9 * limit).unwrap();
        assert!(below.is_stable(), "{below:?}");
        let above = closed(5.0 * limit).unwrap();
        assert!(!above.is_stable(), "{above:?}");
        let found = above.limit.expect("a limit");
        // Bisection to 1e-4 and the growth tolerance: the amplification
        // h kd / m - 1 rises with slope 2 in h / limit past the limit.
        assert!(
            (found / limit - 1.0).abs() < 1e-3,
            "limit {found} against 2 m / kd = {limit}"
        );
        assert_eq!(suggested_step(found), 5e-4);
        assert_eq!(sys.inputs(), &[0.0], "the check leaves the inputs as found");
    }
}

/// A planar chain of `n` links, 0.3 m and 1 kg each, on parallel
/// horizontal axes (every joint lifts what is beyond it), effort limits
/// out of the way.
fn planar_chain(n: usize) -> String {
    let mut s = format!("<robot name=\"chain{n}\">\n<link name=\"base\"/>\n");
    for k in 0..n {
        s += &format!(
            "<link name=\"l{k}\"><inertial><origin xyz=\"0.15 0 0\"/><mass value=\"1\"/><inertia ixx=\"0.001\" iyy=\"0.0075\" izz=\"0.0075\" ixy=\"0\" ixz=\"0\" iyz=\"0\"/></inertial></link>\n"
        );
        let (parent, x) = if k == 0 {
            ("base".to_owned(), 0.0)
        } else {
            (format!("l{}", k - 1), 0.3)
        };
        s += &format!(
            "<joint name=\"j{k}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"l{k}\"/><origin xyz=\"{x} 0 0\"/><axis xyz=\"0 1 0\"/><limit lower=\"-3\" upper=\"3\" effort=\"1e7\" velocity=\"10\"/></joint>\n"
        );
    }
    s + "</robot>\n"
}

/// The default PD on a coupled chain: each joint's derivative gain is tuned
/// on its own inertia (the mass matrix's diagonal) but acts on the far
/// smaller one it sees with the joints beyond it free, a mode near
/// 3.6e3 1/s that RK4 at 1 ms does not hold, though the open chain's modes
/// are slow. The open-model check passed it; MuJoCo went to NaN at 30 ms
/// (checked here with the loop run in MuJoCo alone), and with effort limits
/// the cases failed "beyond round-off". The closed-loop check refuses a
/// given 1 ms with the step to use, and without `--dt` that step is taken,
/// with a note, and every case passes.
#[test]
fn the_step_check_closes_the_controllers_loop() {
    use armbond::harness::controller::Controller;
    use armbond::harness::engine;
    use armbond::harness::mujoco_engine::MujocoEngine;
    use armbond::harness::trajectory::default_sweeps;
    use armbond::robot::{Integrator, Robot, SimOptions};
    let dir = temp_dir("closed-loop-step");
    let urdf = dir.join("chain4.urdf");
    std::fs::write(&urdf, planar_chain(4)).unwrap();
    let robot = Robot::from_urdf_file(&urdf, None).unwrap();
    let motions = default_sweeps(&robot);
    let q0 = motions[0].1.start();
    let controller = Controller::default_for(&robot, &q0, 9.80665);
    let ctx = armbond::run::RunContext::default();
    let mujoco_run = |dt: f64| {
        let options = SimOptions {
            model_name: "chain4".into(),
            timestep: dt,
            integrator: Integrator::Rk4,
            gravity: 9.80665,
            implicit: Vec::new(),
        };
        let xml = armbond::robot::mjcf::write(&robot, &options);
        let model = armbond::mujoco::Model::from_xml_str(&xml, "chain4").unwrap();
        let mut mj = MujocoEngine::new(&model, &robot).unwrap();
        engine::run(&mut mj, &motions[0].1, &controller, 100, &ctx).map(|_| ())
    };
    let diverged = mujoco_run(1e-3).expect_err("MuJoCo's own run at 1 ms diverges");
    assert!(diverged.to_string().contains("unstable"), "{diverged}");
    mujoco_run(2e-4).expect("MuJoCo at the step the check names");

    let u = urdf.to_str().unwrap();
    let out = armbond(
        &[
            "verify",
            "--urdf",
            u,
            "--dt",
            "1e-3",
            "--no-rrd",
            "--no-plots",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("RK4 at a step of 1e-3 s is unstable")
            && stderr.contains("under its controller")
            && stderr.contains("use a step of at most 2e-4 s"),
        "{stderr}"
    );
    let out = armbond(&["verify", "--urdf", u, "--no-rrd", "--no-plots"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stderr}{stdout}");
    assert!(
        stderr.contains("the default step of 1e-3 s is unstable for this robot")
            && stderr.contains("using 2e-4 s"),
        "{stderr}"
    );
    assert!(stdout.contains("10 of 10 cases pass"), "{stdout}");
}

/// A fingertip of 1e-7 kg m^2 about its hinge with the damping of a
/// whole finger (1 N m s/rad, as published hands have): its own decay,
/// 1e7 1/s, is the fastest mode, and the refusal names the joint, the
/// damping and the inertia it moves (the others free), not only a rate.
#[test]
fn a_step_refused_for_a_joints_own_damping_names_the_joint_and_its_inertia() {
    let dir = temp_dir("stiff_tip");
    let urdf = dir.join("tip.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="tip"><link name="base"/>
<link name="palm"><inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="0.5"/>
<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
<link name="tip"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/>
<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>
<joint name="wrist" type="continuous"><parent link="base"/><child link="palm"/><axis xyz="0 0 1"/></joint>
<joint name="finger" type="continuous"><parent link="palm"/><child link="tip"/>
<origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><dynamics damping="1"/></joint></robot>"#,
    )
    .unwrap();
    let u = urdf.to_str().unwrap();
    // verify at 1 ms: refused (exit 2), its standard error.
    let refused = || {
        let out = armbond(
            &[
                "verify",
                "--urdf",
                u,
                "--dt",
                "1e-3",
                "--no-rrd",
                "--no-plots",
            ],
            &dir,
        );
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        stderr
    };
    let stderr = refused();
    let source = stderr
        .split("its source: ")
        .nth(1)
        .unwrap_or_else(|| panic!("no source named: {stderr}"));
    assert!(
        source.starts_with("joint `finger`'s damping 1e0 N m s/rad on the "),
        "{source}"
    );
    // With the wrist free the tip turns about its own centre: it moves
    // 1e-7 kg m^2 less the little the palm takes back, and decays at
    // 1 / that.
    let number = |after: &str| -> f64 {
        source
            .split(after)
            .nth(1)
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let inertia = number("on the ");
    let rate = number("decays at ");
    assert!((0.9e-7..=1e-7).contains(&inertia), "{source}");
    assert!((rate * inertia - 1.0).abs() < 1e-3, "{source}");
    assert!(!source.contains("smoothing_speed"), "{source}");
    // Coulomb friction instead: its slope at rest, F / v_s, is the
    // damping, and the smoothing speed (an assumption) is the lever named.
    let text = std::fs::read_to_string(&urdf)
        .unwrap()
        .replace(r#"damping="1""#, r#"friction="0.1""#);
    std::fs::write(&urdf, text).unwrap();
    let stderr = refused();
    assert!(
        stderr.contains("its source: joint `finger`'s Coulomb friction 1e-1 N m smoothed over 1e-1 rad/s (slope 1.000e0 N m s/rad at rest)")
            && stderr.contains("[friction] smoothing_speed sets it"),
        "{stderr}"
    );
    // At the default step (no --dt), the friction and then the damping
    // are taken implicitly at 1 ms, by the linearly implicit Euler in
    // both engines, with a note naming the joint; every case passes.
    let default_step = |what: &str| {
        let out = armbond(&["verify", "--urdf", u, "--no-rrd", "--no-plots"], &dir);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(0), "{what}: {stderr}");
        assert!(
            stderr.contains("RK4 at the default step of 1e-3 s is unstable for this robot (commands zero; its source: joint `finger`'s ")
                && stderr.contains("taking the damping and friction of joint `finger` implicitly instead, by the linearly implicit Euler")
                && !stderr.contains("using 1e-"),
            "{what}: {stderr}"
        );
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(stdout.contains("6 of 6 cases pass"), "{what}: {stdout}");
    };
    default_step("friction");
    let text = std::fs::read_to_string(&urdf)
        .unwrap()
        .replace(r#"friction="0.1""#, r#"damping="1""#);
    std::fs::write(&urdf, &text).unwrap();
    default_step("damping");
    // `bench` times the robot as verify steps it: with the linearly
    // implicit Euler taking the finger implicitly (RK4 and the
    // semi-implicit Euler, unstable at its step, are not timed).
    let report = quick_bench(&dir, &["--urdf", u]);
    let name = std::path::Path::new(u)
        .file_stem()
        .unwrap()
        .to_str()
        .unwrap();
    let rows: Vec<&serde_json::Value> = report["steps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["model"] == name)
        .collect();
    assert_eq!(rows.len(), 1, "{report}");
    assert_eq!(rows[0]["integrator"], "linearly-implicit-euler", "{report}");
    assert!(rows[0]["mujoco_us"].as_f64().unwrap() > 0.0, "{report}");
    assert!(rows[0]["bondgraph_us"].as_f64().unwrap() > 0.0, "{report}");
    // The scheme chosen with the step: the user's, kept.
    let out = armbond(
        &[
            "verify",
            "--urdf",
            u,
            "--dt",
            "1e-3",
            "--integrator",
            "linearly-implicit-euler",
            "--no-rrd",
            "--no-plots",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("unstable"), "{stderr}");
}

/// The linearly implicit Euler computes the inverse inertias `G` of its
/// implicit joints every `IMPLICIT_REFRESH_STEPS` steps and is stable
/// while the true `G` stays within a factor 2 of the one used (the
/// eigenvalues of `G_used^-1 G_true` in (0, 2)). On the published robots
/// that take the most joints implicitly, at 20 random poses each, moving
/// every joint by 1e-2 rad (more than twice what a default sweep moves a
/// joint in one refresh window, 4.4e-3 rad) keeps those eigenvalues below
/// 1.2, far from 2 (the side where a stiff mode's amplification `1 -
/// lambda` leaves (-1, 1)). The low side is no threat: an eigenvalue near
/// 0 (icub_reduced reaches 0.13 near a wrist singularity) only slows that
/// mode's decay within the window. 2.5e-2 rad (what a window five times
/// longer would allow) already takes icub_reduced's past 2 at some poses,
/// which is why the window is not longer.
#[test]
fn the_implicit_refresh_window_keeps_the_inverse_inertias_within_the_stable_factor() {
    use armbond::bondgraph::integrate::IMPLICIT_REFRESH_STEPS;
    use armbond::harness::scenario::stiff_joints;
    use armbond::harness::trajectory::{SWEEP_DURATION, SWEEP_RAMP, SWEEP_STROKE};
    use armbond::robot::Robot;
    let h = 1e-3;
    let window = IMPLICIT_REFRESH_STEPS as f64 * h;
    let sweep_speed = SWEEP_STROKE.0 / (SWEEP_DURATION - SWEEP_RAMP);
    let moved = 1e-2;
    assert!(moved >= 2.0 * sweep_speed * window, "{sweep_speed} rad/s");
    let mut rng = common::Rng(0xB0A7_5EED);
    for rel in [
        "tiago_description/robots/tiago_dual.urdf",
        "tiago_description/robots/tiago.urdf",
        "talos_data/robots/talos_full_v2.urdf",
        "icub_description/robots/icub_reduced.urdf",
    ] {
        let robot = Robot::from_urdf_file(&common::published(rel), None).unwrap();
        let rest: Vec<f64> = robot.joints.iter().map(|j| j.rest()).collect();
        let s = stiff_joints(&robot, &rest, h);
        assert!(!s.is_empty(), "{rel}");
        let block = |q: &[f64]| {
            let g = robot.mass_matrix(q).try_inverse().unwrap();
            nalgebra::DMatrix::from_fn(s.len(), s.len(), |i, j| g[(s[i], s[j])])
        };
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for _ in 0..20 {
            let q = rng.pose(&robot);
            let moved_q: Vec<f64> = q
                .iter()
                .map(|x| x + moved * if rng.next() < 0.5 { 1.0 } else { -1.0 })
                .collect();
            let used = block(&q);
            let truth = block(&moved_q);
            // G_used^-1 G_true is similar to the symmetric
            // L^-1 G_true L^-T, G_used = L L^T.
            let l_inv = used.cholesky().unwrap().l().try_inverse().unwrap();
            let a = &l_inv * truth * l_inv.transpose();
            let a = (&a + a.transpose()) * 0.5;
            for e in a.symmetric_eigenvalues().iter() {
                lo = lo.min(*e);
                hi = hi.max(*e);
            }
        }
        eprintln!(
            "{rel}: {} joints implicit, eigenvalues {lo:.3} to {hi:.3}",
            s.len()
        );
        assert!(lo > 0.0 && hi < 1.5, "{rel}: {lo} to {hi}");
    }
}

/// The bench's second scheme, tried beside a robot's own, is listed as not
/// timed when it does not hold. A wheel of 1e-3 kg m^2 about its axle with
/// damping 2.4 N m s/rad decays at 2400 1/s: at 1 ms that is `h b / I` =
/// 2.4, inside RK4's real stability interval (2.785) and outside the
/// explicit Euler's (2), so the scenario keeps RK4 at 1 ms and the bond
/// graph's semi-implicit Euler (its damping explicit) diverges. MuJoCo's
/// Euler integrates damping implicitly and would hold: the failure is the
/// bond graph's, and the row says so.
#[test]
fn a_scheme_beside_the_robots_own_that_diverges_is_listed_as_untimed() {
    let dir = temp_dir("untimed");
    let urdf = dir.join("wheel.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="wheel"><link name="base"/>
<link name="wheel"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
<joint name="axle" type="continuous"><parent link="base"/><child link="wheel"/>
<axis xyz="0 0 1"/><limit effort="1" velocity="10"/><dynamics damping="2.4"/></joint></robot>"#,
    )
    .unwrap();
    let report = quick_bench(&dir, &["--urdf", urdf.to_str().unwrap()]);
    let of = |key: &str| -> Vec<&serde_json::Value> {
        report[key]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["model"] == "wheel")
            .collect()
    };
    let timed = of("steps");
    assert_eq!(timed.len(), 1, "{report}");
    assert_eq!(timed[0]["integrator"], "rk4", "{report}");
    let untimed = of("untimed");
    assert_eq!(untimed.len(), 1, "{report}");
    assert_eq!(untimed[0]["integrator"], "euler", "{report}");
    let reason = untimed[0]["reason"].as_str().unwrap();
    assert!(reason.contains("bond graph"), "{reason}");
}
