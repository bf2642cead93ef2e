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
use common::{armbond, temp_dir};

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
