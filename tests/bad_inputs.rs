//! Bad input gives a clear error naming the file and the element or field,
//! never a panic, and the CLI exits non-zero without writing output.

use std::path::Path;
use std::process::Command;

use armbond::arm::params::{ArmParams, BUILTIN_TOML};
use armbond::mujoco::{Model, MujocoError};
use armbond::robot::{DriveFile, Robot, RobotError};

fn one_link_urdf(inertial: &str, joint: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/><link name="arm">{inertial}</link>
<joint name="{joint}" type="continuous"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/></joint></robot>"#
    )
}

const GOOD_INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#;

fn read(urdf: &str) -> Result<Robot, RobotError> {
    Robot::from_urdf_str(urdf, Path::new("bad.urdf"), None)
}

fn element_error(urdf: &str) -> (String, String) {
    match read(urdf) {
        Err(RobotError::Element {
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

/// A URDF with one joint of the given type and extra joint XML.
fn joint_urdf(ty: &str, extra: &str) -> String {
    format!(
        r#"<robot name="r"><link name="base"/><link name="arm">{GOOD_INERTIAL}</link>
<joint name="j" type="{ty}"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>{extra}</joint></robot>"#
    )
}

#[test]
fn malformed_urdf_names_the_file() {
    let err = read("<robot name='x'><link name=").unwrap_err();
    assert!(matches!(err, RobotError::Parse { .. }));
    assert!(err.to_string().contains("bad.urdf"), "{err}");
}

#[test]
fn floating_and_planar_joints_are_refused_naming_the_joint() {
    for ty in ["floating", "planar"] {
        let (element, message) = element_error(&joint_urdf(ty, ""));
        assert_eq!(element, "joint \"j\"");
        assert!(message.contains("fixed-base"), "{ty}: {message}");
    }
}

#[test]
fn mimic_joints_are_refused_naming_the_joint() {
    let (element, message) = element_error(&joint_urdf(
        "revolute",
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="k" multiplier="2"/>"#,
    ));
    assert_eq!(element, "joint \"j\"");
    assert!(message.contains("mimic"), "{message}");
}

#[test]
fn coulomb_friction_is_refused_rather_than_ignored() {
    let (element, message) = element_error(&joint_urdf(
        "continuous",
        r#"<dynamics damping="0.1" friction="0.5"/>"#,
    ));
    assert_eq!(element, "joint \"j\"");
    assert!(message.contains("Coulomb"), "{message}");
}

#[test]
fn inconsistent_limits_are_refused() {
    let (element, message) = element_error(&joint_urdf(
        "revolute",
        r#"<limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
    ));
    assert_eq!(element, "joint \"j\"");
    assert!(message.contains("lower"), "{message}");
    let (_, message) = element_error(&joint_urdf(
        "prismatic",
        r#"<limit lower="0" upper="0.1" effort="-1" velocity="1"/>"#,
    ));
    assert!(message.contains("effort"), "{message}");
}

#[test]
fn non_finite_origin_is_refused_when_read() {
    let urdf = joint_urdf("continuous", "")
        .replace("<axis", r#"<origin xyz="inf 0 0" rpy="0 0 0"/><axis"#);
    let (element, message) = element_error(&urdf);
    assert_eq!(element, "joint \"j\"");
    assert!(message.contains("finite"), "{message}");
}

#[test]
fn zero_axis_is_refused() {
    let urdf =
        joint_urdf("continuous", "").replace(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#);
    let (_, message) = element_error(&urdf);
    assert!(message.contains("axis"), "{message}");
}

#[test]
fn link_without_inertial_names_the_link() {
    let (element, message) = element_error(&one_link_urdf("", "joint5"));
    assert_eq!(element, "link \"arm\"");
    assert!(message.contains("inertial"), "{message}");
}

#[test]
fn impossible_inertia_names_the_link() {
    let bad = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/></inertial>"#;
    let (element, message) = element_error(&one_link_urdf(bad, "joint5"));
    assert_eq!(element, "link \"arm\"");
    assert!(message.contains("triangle"), "{message}");
    let indefinite = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="2" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>"#;
    let (_, message) = element_error(&one_link_urdf(indefinite, "joint5"));
    assert!(message.contains("positive definite"), "{message}");
}

#[test]
fn drive_on_an_unknown_joint_names_both_files() {
    let drives = armbond::arm::drives_toml(&ArmParams::builtin())
        .replace("[joint.joint6]", "[joint.joint7]");
    let d = DriveFile::from_toml_str(&drives, Path::new("drives.toml")).unwrap();
    let err = Robot::from_urdf_str(
        &one_link_urdf(GOOD_INERTIAL, "joint5"),
        Path::new("one.urdf"),
        Some(&d),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("drives.toml") && text.contains("joint7") && text.contains("one.urdf"),
        "{text}"
    );
}

#[test]
fn drive_file_with_a_wrong_unit_names_the_field() {
    let drives = armbond::arm::drives_toml(&ArmParams::builtin()).replacen(
        "unit = \"ohm\"",
        "unit = \"mohm\"",
        1,
    );
    let err = DriveFile::from_toml_str(&drives, Path::new("drives.toml")).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("drives.toml") && text.contains("resistance"),
        "{text}"
    );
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
fn missing_files_name_the_path() {
    let err = Robot::from_urdf_file(Path::new("/nonexistent/arm.urdf"), None).unwrap_err();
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
