//! Coulomb friction as published (`<dynamics friction>`), smoothed as
//! `-F tanh(qd / v_s)` and applied alike by both engines: in MuJoCo by its
//! passive-force callback from the joint's `user` numbers, in the bond graph
//! by a nonlinear R on the joint's 1-junction. MuJoCo's passive force is the
//! law to the last bit at any speed; matched runs agree to round-off; the
//! bond graph's inverse dynamics equal `mj_inverse`'s.

use std::path::{Path, PathBuf};

use armbond::harness::analysis::{inverse_dynamics, inverse_max_relative};
use armbond::harness::compare::Tolerances;
use armbond::harness::scenario::{STANDARD_GRAVITY, Scenario, UrdfSettings};
use armbond::harness::verify::{self, Comparison};
use armbond::mujoco::{Data, Model};
use armbond::robot::{FRICTION_SMOOTHING_SPEED, Integrator, Robot, SimOptions};

fn urdf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/friction.urdf")
}

#[test]
fn mujoco_applies_the_smoothed_law_exactly() {
    let robot = Robot::from_urdf_file(&urdf(), None).unwrap();
    let f: Vec<_> = robot.joints.iter().map(|j| j.friction.unwrap()).collect();
    assert_eq!((f[0].force, f[1].force), (0.6, 2.5));
    assert_eq!(f[0].speed, FRICTION_SMOOTHING_SPEED);
    let xml = armbond::robot::mjcf::write(
        &robot,
        &SimOptions {
            model_name: "friction".into(),
            timestep: 1e-3,
            integrator: Integrator::Rk4,
            gravity: STANDARD_GRAVITY,
            implicit: Vec::new(),
        },
    );
    assert!(xml.contains(r#"user="0.6 0.1""#), "{xml}");
    let m = Model::from_xml_str(&xml, "friction.xml").unwrap();
    let mut d = Data::new(&m);
    // Below, at and well above the smoothing speed, both signs.
    for qd in [0.0, 0.01, -0.05, 0.1, -0.3, 2.0, -7.0] {
        d.qvel_mut().copy_from_slice(&[qd, 0.5 * qd]);
        d.forward().unwrap();
        let passive = d.qfrc_passive().to_vec();
        let want = [-0.4 * qd + f[0].torque(qd), f[1].torque(0.5 * qd)];
        assert_eq!(passive, want, "qd {qd}");
        if qd.abs() >= 2.0 {
            // The Coulomb regime: within 1e-8 of F.
            assert!((want[1].abs() - 2.5).abs() < 1e-8 * 2.5, "{want:?}");
        }
    }
}

#[test]
fn friction_verifies_to_round_off_and_inverse_dynamics_agree() {
    let s =
        Scenario::from_urdf(&urdf(), None, &UrdfSettings::default(), &Default::default()).unwrap();
    let tol = Tolerances::builtin();
    let mut worst = 0.0f64;
    for case in verify::matrix(&s, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(&s, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
        worst = r
            .signals
            .iter()
            .filter(|x| x.signal.starts_with("q."))
            .map(|x| x.max_abs)
            .fold(worst, f64::max);
    }
    eprintln!("friction: worst matched |dq| {worst:.2e}");
    assert!(worst < 1e-12, "{worst:e}");
    let rows = inverse_dynamics(&s, "all_joints", 10, &Default::default()).unwrap();
    let rel = inverse_max_relative(&rows);
    eprintln!("friction: inverse dynamics {rel:.2e} relative");
    assert!(rel < 1e-9, "{rel:e}");
    // The friction's share of the torque is not small along the motion.
    let (robot, mut share) = (s.trusted(), 0.0f64);
    for r in &rows {
        for (k, j) in robot.joints.iter().enumerate() {
            let c = j.friction.unwrap().torque(r.qd[k]).abs();
            share = share.max(c / r.tau_mujoco[k].abs().max(1e-9));
        }
    }
    assert!(share > 0.2, "friction's largest share of a torque {share}");
}

#[test]
fn negative_or_infinite_friction_is_refused_naming_the_joint() {
    let text = std::fs::read_to_string(urdf()).unwrap();
    for bad in ["-0.6", "inf"] {
        let t = text.replace(r#"friction="0.6""#, &format!(r#"friction="{bad}""#));
        let err = Robot::from_urdf_str(&t, Path::new("bad.urdf"), None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("joint \"j1\"") && err.contains("friction must be finite and >= 0"),
            "{err}"
        );
    }
}

#[test]
fn export_refuses_friction_saying_why() {
    let s =
        Scenario::from_urdf(&urdf(), None, &UrdfSettings::default(), &Default::default()).unwrap();
    let err = armbond::robot::export::export(s.bond_graph(), &[])
        .unwrap_err()
        .to_string();
    assert!(err.contains("joint `j1` has Coulomb friction"), "{err}");
}

#[test]
fn a_drive_file_sets_the_smoothing_speed_and_both_engines_use_it() {
    let dir = std::env::temp_dir().join(format!("armbond-friction-speed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let drives = dir.join("drives.toml");
    let text = r#"[friction]
smoothing_speed = { value = 0.03, unit = "rad/s", source = "a stall test (for this test)" }
linear_smoothing_speed = { value = 0.02, unit = "m/s", source = "an assumption (for this test)" }
"#;
    std::fs::write(&drives, text).unwrap();
    let d = armbond::robot::DriveFile::load(&drives).unwrap();
    let robot = Robot::from_urdf_file(&urdf(), Some(&d)).unwrap();
    // j1 is revolute, j2 prismatic: each takes its own.
    let speeds: Vec<f64> = robot
        .joints
        .iter()
        .map(|j| j.friction.unwrap().speed)
        .collect();
    assert_eq!(speeds, [0.03, 0.02]);
    // MuJoCo reads it from the MJCF and applies the law with it.
    let options = SimOptions {
        model_name: "friction".into(),
        timestep: 1e-3,
        integrator: Integrator::Rk4,
        gravity: STANDARD_GRAVITY,
        implicit: Vec::new(),
    };
    let xml = armbond::robot::mjcf::write(&robot, &options);
    assert!(
        xml.contains(r#"user="0.6 0.03""#) && xml.contains(r#"user="2.5 0.02""#),
        "{xml}"
    );
    let m = Model::from_xml_str(&xml, "friction.xml").unwrap();
    let mut d = Data::new(&m);
    d.qvel_mut().copy_from_slice(&[0.0, 0.02]);
    d.forward().unwrap();
    let f = robot.joints[1].friction.unwrap();
    assert_eq!(d.qfrc_passive()[1], f.torque(0.02));
    // Five times the default's slope: another force at 0.02 m/s.
    assert!((f.torque(0.02) - (-2.5 * (0.02f64 / FRICTION_SMOOTHING_SPEED).tanh())).abs() > 0.5);
    // And the matched cases still agree.
    let s = Scenario::from_urdf(
        &urdf(),
        Some(&drives),
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    let tol = Tolerances::builtin();
    for case in verify::matrix(&s, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(&s, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
    }
    // A wrong unit names the file and the field.
    let bad = text.replace(r#"unit = "rad/s""#, r#"unit = "m/s""#);
    let err = armbond::robot::DriveFile::from_toml_str(&bad, Path::new("drives.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("drives.toml")
            && err.contains("friction.smoothing_speed")
            && err.contains("rad/s"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
