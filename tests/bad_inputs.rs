//! Bad input gives a clear error naming the file and the element or field,
//! never a panic, and the CLI exits non-zero without writing output.

use std::path::Path;
use std::process::Command;

use armbond::arm::mjcf::{MjcfError, MjcfOptions, convert_file, convert_str};
use armbond::arm::params::{ArmParams, BUILTIN_TOML};
use armbond::mujoco::{Model, MujocoError};

fn options() -> MjcfOptions {
    MjcfOptions::for_arm(&ArmParams::builtin(), "test")
}

fn one_link_urdf(inertial: &str, joint: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/><link name="arm">{inertial}</link>
<joint name="{joint}" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/></joint></robot>"#
    )
}

const GOOD_INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#;

fn element_error(urdf: &str, opts: &MjcfOptions) -> (String, String) {
    match convert_str(urdf, Path::new("bad.urdf"), opts) {
        Err(MjcfError::Element {
            path,
            element,
            message,
        }) => {
            assert_eq!(path, Path::new("bad.urdf"));
            (element, message)
        }
        other => panic!("expected an element error, got {other:?}"),
    }
}

fn single_motor_options() -> MjcfOptions {
    let mut o = options();
    o.motors.truncate(1);
    o.motors[0].joint = "joint5".into();
    o
}

#[test]
fn malformed_urdf_names_the_file() {
    let err = convert_str(
        "<robot name='x'><link name=",
        Path::new("broken.urdf"),
        &options(),
    )
    .unwrap_err();
    assert!(matches!(err, MjcfError::Urdf { .. }));
    assert!(err.to_string().contains("broken.urdf"), "{err}");
}

#[test]
fn malformed_mjcf_gives_mujocos_message_and_the_name() {
    let err = Model::from_xml_str("<mujoco><worldbody><body>", "broken.xml")
        .err()
        .unwrap();
    assert!(matches!(err, MujocoError::Load { .. }));
    let text = err.to_string();
    assert!(
        text.contains("broken.xml") && text.len() > "MuJoCo could not load broken.xml: ".len(),
        "{text}"
    );
}

#[test]
fn link_without_inertial_names_the_link() {
    let (element, message) = element_error(&one_link_urdf("", "joint5"), &single_motor_options());
    assert_eq!(element, "link \"arm\"");
    assert!(message.contains("inertial"), "{message}");
}

#[test]
fn impossible_inertia_names_the_link() {
    let bad = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/></inertial>"#;
    let (element, message) = element_error(&one_link_urdf(bad, "joint5"), &single_motor_options());
    assert_eq!(element, "link \"arm\"");
    assert!(message.contains("triangle"), "{message}");
    let indefinite = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="2" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#;
    let (_, message) = element_error(
        &one_link_urdf(indefinite, "joint5"),
        &single_motor_options(),
    );
    assert!(message.contains("positive definite"), "{message}");
}

#[test]
fn motor_on_an_unknown_joint_names_both() {
    let mut o = single_motor_options();
    o.motors[0].joint = "joint7".into();
    let (element, message) = element_error(&one_link_urdf(GOOD_INERTIAL, "joint5"), &o);
    assert_eq!(element, "actuator \"motor5\"");
    assert!(message.contains("joint7"), "{message}");
}

#[test]
fn unknown_names_in_a_loaded_model_are_errors() {
    let xml =
        armbond::arm::mjcf_for_mode(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle)
            .unwrap();
    let m = Model::from_xml_str(&xml, "arm.xml").unwrap();
    let err = m.joint_id("joint7").unwrap_err();
    assert_eq!(err.to_string(), "the model has no joint named `joint7`");
    assert!(m.actuator_id("motor9").is_err());
}

#[test]
fn zero_or_negative_timestep_is_rejected_by_the_converter() {
    for dt in [0.0, -1e-3, f64::NAN] {
        let mut o = single_motor_options();
        o.timestep = dt;
        let (element, message) = element_error(&one_link_urdf(GOOD_INERTIAL, "joint5"), &o);
        assert_eq!(element, "option");
        assert!(message.contains("time step"), "{message}");
    }
}

#[test]
fn missing_files_name_the_path() {
    let err = convert_file(Path::new("/nonexistent/arm.urdf"), &options()).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/arm.urdf"), "{err}");
    let err = Model::from_file(Path::new("/nonexistent/arm.xml"))
        .err()
        .unwrap();
    assert!(err.to_string().contains("/nonexistent/arm.xml"), "{err}");
}

fn armbond(args: &[&str], dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the armbond binary runs")
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("armbond-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn cli_rejects_a_bad_parameter_file_and_writes_nothing() {
    let dir = temp_dir("cli-params");
    let bad = BUILTIN_TOML.replacen(
        r#"value = 0.11, unit = "kg""#,
        r#"value = -0.11, unit = "kg""#,
        1,
    );
    std::fs::write(dir.join("bad.toml"), bad).unwrap();
    let out = armbond(
        &["simulate", "--params", "bad.toml", "--out-dir", "out"],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.toml") && stderr.contains("rod6.mass"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.join("out").exists(), "no output directory on error");
}

#[test]
fn cli_rejects_a_missing_urdf_and_writes_nothing() {
    let dir = temp_dir("cli-urdf");
    let out = armbond(
        &["mjcf", "--urdf", "missing.urdf", "--out-dir", "out"],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("missing.urdf"), "{stderr}");
    assert!(!dir.join("out").exists());
}

#[test]
fn mujoco_warnings_become_errors_with_the_time() {
    let xml =
        armbond::arm::mjcf_for_mode(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle)
            .unwrap();
    let m = Model::from_xml_str(&xml, "arm.xml").unwrap();
    let mut d = armbond::mujoco::Data::new(&m);
    d.step().unwrap();
    d.qvel_mut()[0] = f64::NAN;
    match d.step() {
        Err(MujocoError::Simulation { time, message }) => {
            assert!(time > 0.0, "{time}");
            assert!(
                message.to_lowercase().contains("qvel") || message.contains("Nan"),
                "{message}"
            );
        }
        other => panic!("expected a simulation warning, got {:?}", other.err()),
    }
}
