//! Bad input gives a clear error naming the file and the element or field,
//! never a panic, and the CLI exits non-zero without writing output.

use std::path::{Path, PathBuf};
use std::process::Command;

use armbond::arm::params::{ArmParams, BUILTIN_TOML};
use armbond::mujoco::{Model, MujocoError};
use armbond::robot::{DriveFile, Robot, RobotError};

mod common;
use common::{armbond, armbond_within, in_dir, set_value, temp_dir};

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
fn a_mimic_of_a_joint_the_file_does_not_have_is_ignored_with_a_note_naming_both() {
    // As in a published hand whose mirrored copy kept the other side's
    // names: the joint follows nothing, so it is read as independent (as
    // MuJoCo's URDF import and Pinocchio's default read every <mimic>).
    let robot = read(&joint_urdf(
        "revolute",
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="k" multiplier="2"/>"#,
    ))
    .unwrap();
    assert_eq!(robot.joints.len(), 1);
    assert!(robot.followers.is_empty());
    assert!(
        robot
            .notes
            .iter()
            .any(|n| n.contains("joint \"j\"") && n.contains("\"k\"") && n.contains("independent")),
        "{:?}",
        robot.notes
    );
}

#[test]
fn a_mimic_of_a_fixed_joint_is_refused_naming_both() {
    let urdf = format!(
        r#"<robot name="r"><link name="base"/><link name="plate"/><link name="arm">{GOOD_INERTIAL}</link>
<joint name="weld" type="fixed"><parent link="base"/><child link="plate"/></joint>
<joint name="j" type="revolute"><parent link="plate"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="weld"/></joint></robot>"#
    );
    let (element, message) = element_error(&urdf);
    assert_eq!(element, "joint \"j\"");
    assert!(
        message.contains("\"weld\"") && message.contains("fixed"),
        "{message}"
    );
}

#[test]
fn coulomb_friction_is_read_not_ignored() {
    // It was refused; it is modelled now (tests/friction.rs), and a value
    // no friction can have is refused there.
    let robot = read(&joint_urdf(
        "continuous",
        r#"<dynamics damping="0.1" friction="0.5"/>"#,
    ))
    .unwrap();
    let f = robot.joints[0].friction.expect("friction read");
    assert_eq!(f.force, 0.5);
    assert_eq!(robot.joints[0].damping, 0.1);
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
    // Moments that break the triangle inequality are read with a note
    // (tests/links_as_published.rs verifies them); an indefinite tensor is
    // refused.
    let unphysical = r#"<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="3"/></inertial>"#;
    let robot = Robot::from_urdf_str(
        &one_link_urdf(unphysical, "joint5"),
        Path::new("one.urdf"),
        None,
    )
    .unwrap();
    assert!(
        robot
            .notes
            .iter()
            .any(|n| n.starts_with("link \"arm\"") && n.contains("triangle")),
        "{:?}",
        robot.notes
    );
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
fn drive_constants_whose_products_overflow_name_the_joint_and_fields() {
    // Each constant alone is finite and positive; what the simulation makes
    // of them is not. These used to surface as "the time step must be
    // positive and finite, got 0 s" or a singular system at t = 0.
    let drives = armbond::arm::drives_toml(&ArmParams::builtin());
    for (field, value, derived, named) in [
        (
            "resistance",
            "1e308",
            "electrical rate",
            "resistance 1e308 ohm",
        ),
        (
            "torque_constant",
            "1e308",
            "torque per ampere",
            "torque_constant 1e308",
        ),
        (
            "back_emf_constant",
            "1e308",
            "back EMF per joint speed",
            "back_emf_constant 1e308",
        ),
        (
            "gear_ratio",
            "1e308",
            "reflected rotor inertia",
            "gear_ratio 1e308",
        ),
        (
            "rotor_inertia",
            "1e308",
            "reflected rotor inertia",
            "rotor_inertia 1e308",
        ),
        (
            "supply_voltage",
            "1e308",
            "stall torque",
            "supply_voltage 1e308",
        ),
        (
            "inductance",
            "1e-310",
            "electrical rate",
            "inductance 1e-310",
        ),
    ] {
        let text = set_value(&drives, field, "[joint.joint5]", value);
        let err = DriveFile::from_toml_str(&text, Path::new("drives.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("drives.toml: joint.joint5: the ")
                && msg.contains(derived)
                && msg.contains(named)
                && msg.contains("not a finite positive number"),
            "{field} = {value}: {msg}"
        );
    }
    // A tiny rotor is no rotor: finite products, accepted.
    let text = set_value(&drives, "rotor_inertia", "[joint.joint5]", "1e-200");
    DriveFile::from_toml_str(&text, Path::new("drives.toml")).unwrap();
}

#[test]
fn an_inductance_of_1e_30_is_refused_by_its_time_constant_not_a_step_count_overflow() {
    // R / L = 2.3e30 1/s: the default step would be 1e-31 s. It used to be
    // taken, and the run refused as "18446744073709551615 steps" (a
    // saturated cast). Now the drive is named with its constants.
    let dir = temp_dir("tiny-inductance");
    let p = ArmParams::builtin();
    let mode = armbond::arm::params::LoadMode::Unload;
    std::fs::write(dir.join("arm.urdf"), armbond::arm::urdf::generate(&p, mode)).unwrap();
    let drives = set_value(
        &armbond::arm::drives_toml(&p),
        "inductance",
        "[joint.joint5]",
        "1e-30",
    );
    std::fs::write(dir.join("drives.toml"), drives).unwrap();
    let out = armbond(
        &[
            "verify",
            "--urdf",
            "arm.urdf",
            "--drives",
            "drives.toml",
            "--no-rrd",
            "--no-plots",
            "--out",
            "run",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("joint `joint5`")
            && stderr.contains("resistance / inductance is 2.300e30 1/s")
            && stderr.contains("inductance 1e-30 H")
            && stderr.contains("below the finest step chosen without --dt (1e-5 s)")
            && !stderr.contains("18446744073709551615"),
        "{stderr}"
    );
    assert!(!dir.join("run").exists());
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

#[test]
fn cli_rejects_a_bad_parameter_file_and_writes_nothing() {
    let dir = temp_dir("cli-params");
    let bad = BUILTIN_TOML.replacen(
        r#"value = 0.11, unit = "kg""#,
        r#"value = -0.11, unit = "kg""#,
        1,
    );
    std::fs::write(dir.join("bad.toml"), bad).unwrap();
    let (code, out) = in_dir(
        &dir,
        &[
            "simulate",
            "--params",
            "@bad.toml",
            "--out-dir",
            "@out",
            "--out",
            "@run",
        ],
    );
    let stderr = out.stderr();
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("bad.toml") && stderr.contains("rod6.mass"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!dir.join("out").exists(), "no output directory on error");
    assert!(!dir.join("run").exists(), "no run directory on error");
}

#[test]
fn cli_rejects_a_missing_urdf_and_writes_nothing() {
    let dir = temp_dir("cli-urdf");
    let (code, out) = in_dir(
        &dir,
        &["mjcf", "--urdf", "@missing.urdf", "--out-dir", "@out"],
    );
    let stderr = out.stderr();
    assert_eq!(code, 2, "{stderr}");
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

// Regressions from the hardening issue's table, each named after what broke.

#[test]
fn missing_file_error_names_the_os_error_once() {
    // It printed "No such file or directory (os error 2): No such file or
    // directory (os error 2)": the cause was in the message and the chain.
    let dir = temp_dir("missing-once");
    for args in [
        &["simulate", "--params", "@missing.toml", "--out", "@run"][..],
        &["graph", "@missing.toml", "--dot", "@m.dot"][..],
        &["verify", "--urdf", "@missing.urdf", "--out", "@run"][..],
    ] {
        let (code, out) = in_dir(&dir, args);
        let stderr = out.stderr();
        assert_eq!(code, 2, "{stderr}");
        assert_eq!(stderr.matches("os error 2").count(), 1, "{stderr}");
    }
}

/// `armbond simulate --mjcf` on this MJCF text (idle mode, joint V's
/// motion), in process: the exit code and standard error.
fn simulate_mjcf(dir: &Path, xml: &str) -> (u8, String) {
    std::fs::write(dir.join("model.xml"), xml).unwrap();
    let (code, out) = in_dir(
        dir,
        &[
            "simulate",
            "--mjcf",
            "@model.xml",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--out-dir",
            "@out",
            "--out",
            "@run",
        ],
    );
    (code, out.stderr())
}

#[test]
fn mjcf_with_timestep_zero_is_an_error_not_a_capacity_overflow_panic() {
    let dir = temp_dir("mjcf-dt0");
    let xml =
        armbond::arm::mjcf_for_mode(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle)
            .unwrap()
            .replace(r#"timestep="0.0001""#, r#"timestep="0""#);
    let (code, stderr) = simulate_mjcf(&dir, &xml);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        !stderr.contains("panicked") && stderr.contains("time step"),
        "{stderr}"
    );
    assert!(!dir.join("out").exists());
}

#[test]
fn mjcf_with_the_motors_joints_swapped_is_refused() {
    // It ran to q = -2175 degrees with exit 0.
    let dir = temp_dir("mjcf-swapped");
    let xml =
        armbond::arm::mjcf_for_mode(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle)
            .unwrap()
            .replace(
                r#"name="motor5" joint="joint5""#,
                r#"name="motor5" joint="JOINT_B""#,
            )
            .replace(
                r#"name="motor6" joint="joint6""#,
                r#"name="motor6" joint="joint5""#,
            )
            .replace(r#"joint="JOINT_B""#, r#"joint="joint6""#);
    let (code, stderr) = simulate_mjcf(&dir, &xml);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("does not act on joint"), "{stderr}");
}

/// A serial chain `n` links deep, one `continuous` joint each.
fn deep_urdf(n: usize) -> String {
    let mut s = String::from(r#"<robot name="deep"><link name="l0"/>"#);
    for k in 1..=n {
        s.push_str(&format!(
            r#"<link name="l{k}"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link><joint name="j{k}" type="continuous"><parent link="l{}"/><child link="l{k}"/><origin xyz="0.01 0 0"/><axis xyz="0 0 1"/></joint>"#,
            k - 1
        ));
    }
    s.push_str("</robot>");
    s
}

#[test]
fn urdf_nested_20000_deep_is_refused_not_a_stack_overflow() {
    let err = read(&deep_urdf(20_000)).unwrap_err().to_string();
    assert!(err.contains("deeper than 1000"), "{err}");
}

#[test]
fn urdf_with_a_hundred_thousand_stray_links_gives_a_short_message() {
    // It printed a 25 MB one-line message naming every root.
    let mut s = String::from(r#"<robot name="r"><link name="base"/>"#);
    for k in 0..100_000 {
        s.push_str(&format!(r#"<link name="stray{k}"/>"#));
    }
    s.push_str("</robot>");
    let err = read(&s).unwrap_err().to_string();
    assert!(
        err.len() < 300 && err.contains("100001 root links"),
        "{}",
        err.len()
    );
}

#[test]
fn urdf_with_an_infinite_origin_is_refused_by_mjcf_not_only_by_simulate() {
    let dir = temp_dir("inf-origin");
    std::fs::write(
        dir.join("inf.urdf"),
        joint_urdf("continuous", "")
            .replace("<axis", r#"<origin xyz="inf 0 0" rpy="0 0 0"/><axis"#),
    )
    .unwrap();
    let out = armbond(&["mjcf", "--urdf", "inf.urdf", "--out-dir", "out"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("inf.urdf") && stderr.contains("finite"),
        "{stderr}"
    );
    assert!(!dir.join("out").exists());
}

#[test]
fn two_verify_runs_into_one_rrd_dir_both_succeed_with_intact_files() {
    // Both used the temporary name <case>.rrd.partial: one failed and some
    // recordings were corrupt. Temporaries are now unique per process.
    let dir = temp_dir("concurrent");
    let args = [
        "verify",
        "--mode",
        "idle",
        "--motion",
        "v",
        "--drive",
        "closed",
        "--rrd-dir",
        "viz",
        "--plots-dir",
        "plots",
        "--log-hz",
        "5",
    ];
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args(args)
            .current_dir(&dir)
            .output()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(spawn);
        let b = s.spawn(spawn);
        (a.join().unwrap().unwrap(), b.join().unwrap().unwrap())
    });
    for out in [&a, &b] {
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for sub in ["viz", "plots"] {
        let names: Vec<String> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names.len(), 1, "{sub}: {names:?}");
        assert!(!names[0].contains("partial"), "{names:?}");
    }
    let rrd = std::fs::read(dir.join("viz/idle-v-closed-matched.rrd")).unwrap();
    // A complete recording starts with rerun's stream header.
    assert!(rrd.len() > 1000 && rrd.starts_with(b"RRF"), "{}", rrd.len());
    let png = std::fs::read(dir.join("plots/idle-v-closed-matched.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}

#[test]
fn graph_of_dev_zero_is_refused_by_size_not_killed_for_memory() {
    let dir = temp_dir("dev-zero");
    let (code, out) = in_dir(&dir, &["graph", "/dev/zero", "--dot", "@out.dot"]);
    let stderr = out.stderr();
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("limit"), "{stderr}");
    assert!(!dir.join("out.dot").exists());
}

#[test]
fn model_file_with_nan_initial_empty_or_inf_source_is_an_error_and_keeps_the_old_dot() {
    // They exited 0 printing NaN, built a graph of nothing, or replaced the
    // DOT of the previous good run before failing.
    let dir = temp_dir("model-nan");
    let good = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/dc_motor_gearbox.toml"),
    )
    .unwrap();
    std::fs::write(dir.join("m.toml"), &good).unwrap();
    let (code, out) = in_dir(&dir, &["graph", "@m.toml", "--dot", "@m.dot"]);
    assert_eq!(code, 0, "{}", out.stderr());
    let dot = std::fs::read(dir.join("m.dot")).unwrap();
    let bad = [
        String::new(),
        good.replacen("V = 12.0", "V = inf", 1),
        format!("{good}\n[initial]\nwinding = nan\n"),
    ];
    for text in bad {
        std::fs::write(dir.join("m.toml"), &text).unwrap();
        let (code, out) = in_dir(
            &dir,
            &["graph", "@m.toml", "--dot", "@m.dot", "--simulate", "0.1"],
        );
        let stderr = out.stderr();
        assert_eq!(code, 2, "{text}\n{stderr}");
        assert_eq!(
            std::fs::read(dir.join("m.dot")).unwrap(),
            dot,
            "the old DOT stays"
        );
    }
}

#[test]
fn out_of_range_study_sizes_are_refused_up_front() {
    // paper --sensitivity 2 evaluated a gear ratio of -20; nan skipped the
    // study silently; converge --levels 40 and sweep --points 1e11 ran for
    // hours or aborted on allocation; --log-hz 1e9 wrote 197 MB.
    let dir = temp_dir("study-sizes");
    for (args, expect) in [
        (&["paper", "--sensitivity", "2"][..], "[0, 1)"),
        (&["paper", "--sensitivity", "nan"][..], "[0, 1)"),
        (&["converge", "--levels", "40"][..], "at most 8"),
        (&["sweep", "--points", "100000000000"][..], "from 2 to 1000"),
        (
            &["verify", "--log-hz", "1e9"][..],
            "above the simulation rate",
        ),
    ] {
        let out = armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
    }
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(left.is_empty(), "nothing written: {left:?}");
}

#[test]
fn json_dash_writes_the_report_to_standard_output() {
    // It wrote a file named `-`.
    let dir = temp_dir("json-dash");
    let out = armbond(
        &[
            "verify",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--drive",
            "closed",
            "--json",
            "-",
            "--no-rrd",
            "--no-plots",
        ],
        &dir,
    );
    assert!(out.status.success());
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is the JSON");
    assert_eq!(report["pass"], true);
    assert!(!dir.join("-").exists());
}

#[test]
fn unstable_bond_graph_step_is_named_as_instability_not_only_singular() {
    // RK4 at 3e-3 s diverged and was reported as "implicit system singular".
    use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
    use armbond::harness::engine::Engine;
    let p = ArmParams::builtin();
    let g = armbond::arm::bondgraph::for_mode(&p, armbond::arm::params::LoadMode::Idle).unwrap();
    let mut e =
        BondGraphEngine::new(&g, Scheme::Fixed(armbond::robot::Integrator::Rk4), 3e-3).unwrap();
    e.reset(&[0.0, 0.0]).unwrap();
    let err = (0..10_000)
        .find_map(|_| e.step(&[24.0, 24.0]).err())
        .expect("diverges")
        .to_string();
    assert!(err.contains("unstable") && err.contains("0.003 s"), "{err}");
}

#[test]
fn simulate_with_a_directory_as_the_last_target_writes_no_csv() {
    // It overwrote the earlier CSVs before failing: a mixed set.
    let dir = temp_dir("sim-last-dir");
    std::fs::create_dir_all(dir.join("out/sim_mujoco_harvest_both.csv")).unwrap();
    let out = armbond(
        &["simulate", "--engine", "mujoco", "--out-dir", "out"],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("is a directory"), "{stderr}");
    assert_eq!(std::fs::read_dir(dir.join("out")).unwrap().count(), 1);
}

#[test]
fn sigterm_while_writing_recordings_leaves_no_partial_file() {
    // A SIGTERM during `verify` left a stale `.rrd.partial` behind.
    let dir = temp_dir("sigterm");
    let mut child = Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(["verify", "--rrd-dir", "viz", "--no-plots"])
        .current_dir(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until recordings are being written (a file in the staging
    // directory, which is made before the cases run), then interrupt.
    let viz = dir.join("viz");
    let writing = || {
        std::fs::read_dir(&viz)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with(".armbond-staging")
                    && std::fs::read_dir(e.path()).is_ok_and(|mut d| d.next().is_some())
            })
    };
    let started = std::time::Instant::now();
    while !writing() {
        assert!(
            started.elapsed().as_secs() < 300,
            "no recording after 300 s"
        );
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    // An interrupted run removes the `viz` it made, so it may be gone.
    let names: Vec<String> = std::fs::read_dir(&viz)
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    let left: Vec<&String> = names
        .iter()
        .filter(|n| n.contains("partial") || n.contains("staging") || n.contains(".lock"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    // Interrupted (130), or it finished first (0); never a crash.
    assert!(matches!(status.code(), Some(130) | Some(0)), "{status:?}");
    if status.code() == Some(130) {
        // An interrupted run publishes the cases it finished, whole, with a
        // report marked incomplete, or (none finished) nothing at all: no
        // empty run directory, `results/` or `viz` left behind.
        let reports: Vec<PathBuf> = std::fs::read_dir(dir.join("results"))
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name() != "latest")
            .map(|e| e.path().join("report.json"))
            .filter(|p| p.is_file())
            .collect();
        if names.is_empty() {
            assert!(!viz.exists(), "the recording directory it made stayed");
            assert!(
                reports.is_empty() && !dir.join("results").exists(),
                "{reports:?}"
            );
        } else {
            assert_eq!(reports.len(), 1, "{reports:?}");
            let r: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&reports[0]).unwrap()).unwrap();
            let finished: Vec<String> = r["cases"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| format!("{}.rrd", c["name"].as_str().unwrap()))
                .collect();
            let mut names = names.clone();
            names.sort();
            let mut finished = finished;
            finished.sort();
            assert_eq!(names, finished, "the recordings are the finished cases'");
            assert_eq!(r["incomplete"]["finished"], finished.len());
        }
    }
}

/// Interrupted with SIGINT once its first case has finished, `verify`
/// keeps what it finished: the cases' recordings and plots, and a report
/// marked incomplete that lists the cases not finished, and says so; exit
/// 130. (A second signal stops it at once and keeps nothing, as every
/// other command does at the first: not tested, as two signals cannot be
/// timed against the run's end here.)
#[test]
fn an_interrupted_verify_keeps_the_cases_it_finished_in_a_report_marked_incomplete() {
    use std::io::{BufRead, BufReader};
    let dir = temp_dir("interrupted");
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/tree.urdf");
    // A step a hundred times finer than the default: seconds per case, so
    // the signal lands while cases are still to run.
    let start = |out: &str| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args(["verify", "--dt", "1e-5", "--out", out, "--urdf"])
            .arg(&urdf)
            .current_dir(&dir)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Standard error is a pipe: one line per finished case.
        let mut err = BufReader::new(child.stderr.take().unwrap());
        let mut said = String::new();
        loop {
            let mut line = String::new();
            if err.read_line(&mut line).unwrap() == 0 {
                panic!("verify ended before a case finished: {said}");
            }
            said.push_str(&line);
            if line.starts_with("case ") {
                break;
            }
        }
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
        let mut stdout = String::new();
        std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
        let status = child.wait().unwrap();
        (status, said + &rest, stdout)
    };
    let (status, stderr, stdout) = start("kept");
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("keeping the finished ones"), "{stderr}");
    assert!(stdout.contains("INCOMPLETE: interrupted after"), "{stdout}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("kept/report.json")).unwrap())
            .unwrap();
    let finished = r["cases"].as_array().unwrap().len();
    let not = r["incomplete"]["not_finished"].as_array().unwrap().len();
    assert!(finished >= 1 && not >= 1, "{finished} finished, {not} not");
    assert_eq!(r["incomplete"]["cases"], finished + not);
    assert_eq!(r["pass"], false);
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("kept/run.json")).unwrap()).unwrap();
    assert_eq!(run["pass"], false);
    let rrds = std::fs::read_dir(dir.join("kept/rrd")).unwrap().count();
    assert_eq!(rrds, finished, "one recording per finished case");
}

/// `armbond graph --simulate T` on the motor model file with these options:
/// its exit code and standard error.
fn simulate_motor(dir: &Path, t: &str, options: &[&str]) -> (Option<i32>, String) {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/dc_motor_gearbox.toml");
    let mut args = vec![
        "graph",
        model.to_str().unwrap(),
        "--dot",
        "m.dot",
        "--simulate",
        t,
    ];
    args.extend_from_slice(options);
    let out = armbond(&args, dir);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn graph_simulate_for_a_billion_seconds_is_refused_up_front_or_stops_at_the_step_budget() {
    // `graph --simulate 1e9` and stiff models under DOPRI5 ran for hours.
    let dir = temp_dir("sim-budget");
    let (code, stderr) = simulate_motor(&dir, "1e9", &["--integrator", "rk4"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("1.000e13 steps") && stderr.contains("--max-steps"),
        "{stderr}"
    );
    let (code, stderr) = simulate_motor(&dir, "1e9", &["--max-steps", "2000"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("step budget of 2000 steps"), "{stderr}");
}

#[test]
fn rk4_diverging_on_a_stiff_model_file_is_refused_with_the_limit_and_a_step() {
    // RK4 at --dt 0.01 on the motor (L/R = 2.3 ms) went to 1e196 and then
    // inf, and exited 0 printing it. It is now refused before the run, with
    // the stability limit (2.8e-3 s, from the step's own amplification) and
    // a step to use.
    let dir = temp_dir("sim-diverge");
    let (code, stderr) = simulate_motor(&dir, "5", &["--integrator", "rk4", "--dt", "0.01"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("is unstable for this model")
            && stderr.contains("stability limit here is about 2.8")
            && stderr.contains("use a step of at most 1e-3 s"),
        "{stderr}"
    );
    // The same model at a stable step runs.
    let (code, stderr) = simulate_motor(&dir, "0.5", &["--integrator", "rk4", "--dt", "1e-4"]);
    assert_eq!(code, Some(0), "{stderr}");
}

/// `simulate --mode harvest --motion v` with the parameter file edited by
/// `edit`: exit code and standard error.
fn simulate_edited(name: &str, edit: impl Fn(&str) -> String) -> (Option<i32>, String) {
    let dir = temp_dir(name);
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    std::fs::write(dir.join("p.toml"), edit(&text)).unwrap();
    let out = armbond(
        &[
            "simulate",
            "--params",
            "p.toml",
            "--mode",
            "harvest",
            "--motion",
            "v",
            "--out-dir",
            "out",
        ],
        &dir,
    );
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn gravity_1e6_or_a_1e9_kg_citrus_warns_that_the_joint_cannot_follow() {
    // Both ran to exit 0 with the arm never moving, and no warning.
    for (name, key, after, value) in [
        ("gravity", "gravity", "", "1e6"),
        ("citrus", "mass", "[citrus]", "1e9"),
    ] {
        let (code, stderr) = simulate_edited(name, |t| set_value(t, key, after, value));
        assert_eq!(code, Some(0), "{stderr}");
        let w = stderr
            .lines()
            .find(|l| l.contains("cannot follow the motion"))
            .unwrap_or_else(|| panic!("{name}: no warning in {stderr}"));
        assert!(
            w.starts_with("warning: scenario `harvest`, motion `v`: joint `joint5` needs")
                && w.contains("at 24 V")
                && w.contains("too weak for the load"),
            "{w}"
        );
        // Printed once, not once per case or engine.
        assert_eq!(stderr.matches(w).count(), 1, "{stderr}");
    }
    // The shipped parameters draw no such warning.
    let (code, stderr) = simulate_edited("plausible", str::to_owned);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!stderr.contains("cannot follow"), "{stderr}");
}

#[test]
fn gear_ratio_1e12_runs_with_a_warning_that_the_drive_cannot_follow() {
    // The arm cannot move: the motor's no-load speed at the joint is
    // 6e-11 rad/s. That is the right answer, not an unstable step (the
    // fastest mode stays the winding-rotor oscillation at 6254.6 1/s, see
    // tests/stability.rs; a refusal here was the round-off of an N^2-scaled
    // row). The run says why the arm does not follow.
    let (code, stderr) =
        simulate_edited("gear", |t| set_value(t, "gear_ratio", "[joint5]", "1e12"));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(!stderr.contains("unstable"), "{stderr}");
    assert!(
        stderr.contains("joint `joint5`")
            && stderr.contains("cannot follow the motion (too weak for the load)"),
        "{stderr}"
    );
}

#[test]
fn a_stroke_faster_than_the_no_load_speed_warns_too_slow() {
    // Gear ratio 200: no-load speed 24 V / (0.39 V s/rad x 200) = 0.31
    // rad/s at the joint, below joint VI's 0.55 rad/s stroke.
    let (code, stderr) =
        simulate_edited("slow", |t| set_value(t, "gear_ratio", "[joint6]", "200.0"));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("joint `joint6` needs") && stderr.contains("too slow for the stroke"),
        "{stderr}"
    );
}

#[test]
fn budget_scale_moves_every_work_budget_both_ways() {
    // The budgets had no override. One flag scales them all; shown here by
    // tightening, since raising one means a run of hours.
    let dir = temp_dir("budget-scale");
    let out = armbond(
        &[
            "simulate",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--budget-scale",
            "1e-3",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("1.200e5 steps, above the budget of 1e5 steps per run")
            && stderr.contains("pass --budget-scale to raise it"),
        "{stderr}"
    );
    let verify = |scale: &str| {
        armbond(
            &[
                "verify",
                "--mode",
                "idle",
                "--motion",
                "v",
                "--drive",
                "closed",
                "--log-hz",
                "1000",
                "--no-plots",
                "--rrd-dir",
                "viz",
                "--budget-scale",
                scale,
            ],
            &dir,
        )
    };
    // 12 s x 1000 Hz x 3 x 15 signals = 5.4e5 values: above 1e5, below 1e6.
    let out = verify("0.01");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("5.40e5 values") && stderr.contains("above the budget of 1e5"),
        "{stderr}"
    );
    let out = verify("0.1");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = armbond(&["simulate", "--budget-scale", "0"], &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("must be a positive number"));
}

#[test]
fn every_input_file_is_read_with_a_size_limit() {
    // Only the model file and the URDF had a limit: a parameter or
    // tolerance file of /dev/zero was read until memory ran out.
    let dir = temp_dir("dev-zero-inputs");
    for (args, expect) in [
        (&["simulate", "--params", "/dev/zero"][..], "byte limit"),
        (&["verify", "--tolerances", "/dev/zero"][..], "byte limit"),
        (
            &["simulate", "--mjcf", "/dev/zero", "--mode", "harvest"][..],
            "not a regular file",
        ),
    ] {
        let out = armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("/dev/zero") && stderr.contains(expect),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn mjcf_with_a_step_above_its_stability_limit_is_refused_before_running() {
    // `--mjcf` took the file's timestep unchecked: at 3 ms MuJoCo's RK4 is
    // unstable on the arm's electromechanical mode (limit near 2.5 ms).
    let dir = temp_dir("mjcf-unstable");
    let xml =
        armbond::arm::mjcf_for_mode(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle)
            .unwrap();
    assert!(xml.contains(r#"integrator="RK4""#), "{xml}");
    let (code, stderr) = simulate_mjcf(
        &dir,
        &xml.replace(r#"timestep="0.0001""#, r#"timestep="0.003""#),
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("model.xml")
            && stderr.contains("RK4 at a step of 3e-3 s is unstable")
            && stderr.contains("use a step of at most 1e-3 s"),
        "{stderr}"
    );
    assert!(!dir.join("out").exists());
    // At its own step it runs.
    let (code, stderr) = simulate_mjcf(&dir, &xml);
    assert_eq!(code, 0, "{stderr}");
}

/// A fuzzing find kept in `fuzz/crashes/urdf/`.
fn fuzz_find(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/crashes/urdf")
        .join(name)
}

#[test]
fn a_non_finite_energy_account_is_an_error_not_an_index_panic() {
    // Found by fuzzing: a link with Ixx = 1.1e-17 kg m^2 drove the bond
    // graph's ledger to infinity, and naming the bad entry indexed the model
    // states with an augmented-state index ("len is 4 but the index is 6").
    use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
    use armbond::harness::engine::Engine;
    use armbond::robot::Integrator;
    let path = fuzz_find("ledger-index-panic-tiny-ixx.urdf");
    let robot = Robot::from_urdf_file(&path, None).unwrap();
    let g = armbond::robot::bondgraph::RobotGraph::build(robot, 9.81).unwrap();
    // Stepped as the fuzz target did (1 ms, commands 0.5) until it fails.
    let mut e = BondGraphEngine::new(&g, Scheme::Fixed(Integrator::Rk4), 1e-3).unwrap();
    e.reset(&[0.0, 0.0]).unwrap();
    let err = (0..100_000)
        .find_map(|_| e.step(&[0.5, 0.5]).err())
        .expect("the run fails")
        .to_string();
    assert!(err.contains("became") && err.contains("unstable"), "{err}");
}

#[test]
fn a_nilpotent_rate_jacobian_does_not_hang_the_step_check() {
    // Found by fuzzing: a prismatic joint with its axis tag mangled (so the
    // default x axis) gave a 4 x 4 nilpotent rate Jacobian on which
    // nalgebra's Schur decomposition looped forever; the step check now uses
    // no eigen-decomposition. The robot is valid and verifies.
    let dir = temp_dir("nilpotent");
    let path = fuzz_find("schur-hang-nilpotent-jacobian.urdf");
    let out = armbond(
        &[
            "verify",
            "--urdf",
            path.to_str().unwrap(),
            "--no-rrd",
            "--no-plots",
        ],
        &dir,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("6 of 6 cases pass"), "{stdout}");
}

#[test]
fn quiet_silences_warnings_and_notes_verbose_names_the_files_and_version_names_mujoco() {
    // Every command printed the rod-inertia warnings, with no way to
    // silence them; --version gave no MuJoCo version.
    let dir = temp_dir("verbosity");
    let args = [
        "simulate",
        "--mode",
        "idle",
        "--motion",
        "v",
        "--out-dir",
        "out",
    ];
    let normal = armbond(&args, &dir);
    let stderr = String::from_utf8_lossy(&normal.stderr);
    assert!(normal.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: ") && stderr.contains("note: "),
        "{stderr}"
    );
    let quiet = armbond(&[&args[..], &["--quiet"]].concat(), &dir);
    assert!(quiet.status.success());
    assert_eq!(String::from_utf8_lossy(&quiet.stderr), "");
    let verbose = armbond(&[&args[..], &["--verbose"]].concat(), &dir);
    let stderr = String::from_utf8_lossy(&verbose.stderr);
    assert!(
        stderr.contains("scenario `idle`: 2 joints") && stderr.contains("step 0.0001 s, RK4"),
        "{stderr}"
    );
    let version = armbond(&["--version"], &dir);
    let stdout = String::from_utf8_lossy(&version.stdout);
    assert!(
        stdout.contains("MuJoCo 2.2.2, the default: loads"),
        "{stdout}"
    );
}

#[test]
fn a_1e_12_s_step_or_a_1e9_s_motion_is_refused_by_the_step_budget_not_an_allocation_abort() {
    // Both aborted: "memory allocation of 153600000000256 bytes failed".
    for (name, key, after, value, steps) in [
        (
            "tiny-dt",
            "timestep",
            "[simulation]",
            "1e-12",
            "1.200e13 steps",
        ),
        (
            "long-motion",
            "duration",
            "[motion]",
            "1e9",
            "1.000e13 steps",
        ),
    ] {
        let (code, stderr) = simulate_edited(name, |t| set_value(t, key, after, value));
        assert_eq!(code, Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(steps) && stderr.contains("above the budget of 1e8 steps per run"),
            "{name}: {stderr}"
        );
    }
}

#[test]
fn xml_nested_20000_deep_is_refused_by_every_command_not_a_stack_overflow() {
    // 20,000 nested elements inside one link (about 140 KB): the recursive
    // parser overflowed its stack and aborted mjcf, graph and verify, and
    // verify left an empty run directory. A process of its own, as an
    // abort would take the test binary with it.
    let dir = temp_dir("xml-nest");
    let urdf = format!(
        r#"<robot name="r"><link name="base"><visual>{}{}</visual></link></robot>"#,
        "<a>".repeat(20_000),
        "</a>".repeat(20_000)
    );
    std::fs::write(dir.join("nest.urdf"), &urdf).unwrap();
    for args in [
        &["mjcf", "--urdf", "nest.urdf", "--out-dir", "out"][..],
        &["graph", "--urdf", "nest.urdf", "--dot", "out/g.dot"],
        &[
            "verify",
            "--urdf",
            "nest.urdf",
            "--out",
            "run",
            "--no-rrd",
            "--no-plots",
        ],
    ] {
        let out = armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("nest.urdf")
                && stderr.contains("line 1: elements nested deeper than 64"),
            "{args:?}: {stderr}"
        );
        assert!(
            !dir.join("out").exists() && !dir.join("run").exists(),
            "{args:?}"
        );
    }
    // At the limit the outline lets it through to the parser.
    let at = format!(
        r#"<robot name="r"><link name="base"><visual>{}{}</visual></link></robot>"#,
        "<a>".repeat(armbond::robot::xml_outline::MAX_XML_DEPTH - 3),
        "</a>".repeat(armbond::robot::xml_outline::MAX_XML_DEPTH - 3)
    );
    let err = read(&at).unwrap_err().to_string();
    assert!(!err.contains("nested deeper"), "{err}");
}

#[test]
fn an_empty_robot_and_an_mjcf_file_say_what_they_are() {
    // Both were "the joints form a loop: no root link".
    let (element, message) = element_error(r#"<robot name="empty"/>"#);
    assert_eq!(element, "robot");
    assert!(message.contains("has no <link>"), "{message}");
    let err = read(
        "<?xml version=\"1.0\"?>\n<!-- a model -->\n<mujoco model=\"m\"><worldbody/></mujoco>",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("bad.urdf") && err.contains("MJCF file, not a URDF"),
        "{err}"
    );
}

#[test]
fn a_wrong_image_or_recording_extension_and_repeated_chain_lengths_are_refused_before_any_work() {
    // `bench --png x.txt` failed after 41 s of timing, naming the staging
    // path; `bench --chains 2,2,2` fitted exponents from one length
    // ("MuJoCo -2.00, bond graph 0.00") and exited 0.
    let dir = temp_dir("output-formats");
    // A mass pushed through a damper.
    let model = [("F", "Se", 1.0), ("m", "I", 2.0), ("b", "R", 0.5)]
        .iter()
        .map(|(n, k, v)| format!("[[element]]\nname = \"{n}\"\nkind = \"{k}\"\nvalue = {v}\n"))
        .collect::<String>()
        + "[[element]]\nname = \"v\"\nkind = \"1\"\n"
        + &["F", "m", "b"]
            .iter()
            .map(|e| format!("[[bond]]\nname = \"b{e}\"\nfrom = \"v\"\nto = \"{e}\"\n"))
            .collect::<String>();
    std::fs::write(dir.join("m.toml"), model).unwrap();
    for (args, said) in [
        (
            &["bench", "--quick", "--png", "x.txt"][..],
            "--png x.txt: the file name must end in .png",
        ),
        (
            &["bench", "--quick", "--chains", "2,2,2"][..],
            "--chains: each length once",
        ),
        (
            &["bench", "--quick", "--chains", "4"][..],
            "at least two lengths",
        ),
        (
            &["paper", "--figure", "f.jpg", "--out", "run"][..],
            "--figure f.jpg: the file name must end in .png",
        ),
        (
            &["graph", "m.toml", "--simulate", "0.1", "--rrd", "x.csv"][..],
            "--rrd x.csv: the file name must end in .rrd",
        ),
    ] {
        let out = armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(said), "{args:?}: {stderr}");
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .filter(|n| n != "m.toml")
            .collect();
        assert!(left.is_empty(), "{args:?} left {left:?}");
    }
    // Upper case is the same format.
    let out = armbond(
        &[
            "graph",
            "m.toml",
            "--simulate",
            "0.01",
            "--rrd",
            "X.RRD",
            "--dot",
            "m.dot",
        ],
        &dir,
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("X.RRD").is_file());
}

/// A serial chain of `n` moving links, each 1 kg.
fn serial_chain(n: usize) -> String {
    links(n, |i| i - 1)
}

/// `n` moving links of 1 kg, link `i` hung from link `parent(i)` (0: the base).
fn links(n: usize, parent: impl Fn(usize) -> usize) -> String {
    let mut s = String::from(r#"<robot name="chain"><link name="l0"/>"#);
    for i in 1..=n {
        s += &format!(
            r#"<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
<joint name="j{i}" type="revolute"><parent link="l{}"/><child link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="100" velocity="5"/></joint>"#,
            parent(i)
        );
    }
    s + "</robot>"
}

#[test]
fn a_chain_deeper_than_mujoco_reads_is_refused_by_name_at_the_limit_and_mjcf_computes_no_dynamics()
{
    use armbond::robot::mjcf::MAX_MJCF_BODY_DEPTH;
    let dir = temp_dir("deep-chain");
    // At the limit: written, and MuJoCo loads it.
    std::fs::write(dir.join("at.urdf"), serial_chain(MAX_MJCF_BODY_DEPTH)).unwrap();
    let out = armbond(&["mjcf", "--urdf", "at.urdf", "--out-dir", "m"], &dir);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let xml = std::fs::read_to_string(dir.join("m/at.xml")).unwrap();
    Model::from_xml_str(&xml, "at.xml").unwrap();
    // One beyond: MuJoCo's own reader refuses it, so armbond says why first,
    // naming the deepest link, in mjcf and verify alike.
    let over = serial_chain(MAX_MJCF_BODY_DEPTH + 1);
    let robot = Robot::from_urdf_str(&over, Path::new("over.urdf"), None).unwrap();
    let xml = armbond::robot::mjcf::write(
        &robot,
        &armbond::arm::sim_options(&ArmParams::builtin(), armbond::arm::params::LoadMode::Idle),
    );
    assert!(Model::from_xml_str(&xml, "over.xml").is_err());
    std::fs::write(dir.join("over.urdf"), &over).unwrap();
    for args in [
        &["mjcf", "--urdf", "over.urdf", "--out-dir", "n"][..],
        &[
            "verify",
            "--urdf",
            "over.urdf",
            "--no-rrd",
            "--no-plots",
            "--out",
            "v",
        ][..],
    ] {
        let out = armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(&format!(
                "link `l{}` is 97 bodies deep",
                MAX_MJCF_BODY_DEPTH + 1
            )) && stderr.contains("at most 96 deep"),
            "{args:?}: {stderr}"
        );
    }
    assert!(!dir.join("n").exists() && !dir.join("v").exists());
    // A 1,000-link chain (the tree-depth limit) is refused before any
    // dynamics: mjcf computed its whole mass matrix first (11.7 s, O(n^3)).
    // A guard on the work done, not a speed claim.
    std::fs::write(dir.join("big.urdf"), serial_chain(1000)).unwrap();
    let start = std::time::Instant::now();
    let out = armbond(&["mjcf", "--urdf", "big.urdf", "--out-dir", "b"], &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("link `l1000` is 1000 bodies deep"));
    assert!(
        start.elapsed() < std::time::Duration::from_secs(5),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn a_recording_that_cannot_be_written_names_the_file_and_the_operating_systems_reason() {
    // A full disk while recording gave "File-writer thread shut down
    // prematurely", from rerun's writer thread, with no reason. Recordings
    // are now encoded in memory and written by armbond. A file-size limit
    // (`ulimit -f`, with SIGXFSZ ignored so the write fails with EFBIG)
    // stands in for the full disk without privileges; with a 64 KiB tmpfs
    // the same run says "No space left on device (os error 28)".
    let dir = temp_dir("no-space");
    let out = Command::new("sh")
        .arg("-c")
        .arg(r#"trap "" XFSZ; ulimit -f 64; exec "$0" "$@""#)
        .arg(env!("CARGO_BIN_EXE_armbond"))
        .args([
            "verify", "--mode", "idle", "--motion", "v", "--drive", "closed",
        ])
        .args(["--rrd-dir", "viz", "--no-plots", "--out", "run"])
        .current_dir(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("cannot write recording")
            && stderr.contains("viz/idle-v-closed-matched.rrd: File too large")
            && !stderr.contains(".armbond-staging"),
        "{stderr}"
    );
    // Nothing half-written, nothing staged, no run directory.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_reader_that_closes_standard_output_early_costs_the_run_none_of_its_files() {
    // `verify ... | true`: SIGPIPE killed verify at its first print, before
    // publishing; staged recordings stayed behind and no report was written.
    let dir = temp_dir("closed-stdout");
    let mut child = Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args([
            "verify", "--mode", "idle", "--motion", "v", "--drive", "closed",
        ])
        .args(["--rrd-dir", "viz", "--no-plots", "--out", "run"])
        .current_dir(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    for f in [
        "run/report.json",
        "run/run.json",
        "viz/idle-v-closed-matched.rrd",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing: {stderr}");
    }
    let staged: Vec<_> = ["run", "viz"]
        .iter()
        .flat_map(|d| std::fs::read_dir(dir.join(d)).unwrap())
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(staged.is_empty(), "{staged:?}");
}

/// The model-file docs' input example: a mass pushed through a damper by
/// an effort source set by the input `u`.
fn input_example() -> String {
    let docs =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/model-file.md"))
            .unwrap();
    let at = docs.find("## Example: an input").unwrap();
    let start = at + docs[at..].find("```toml\n").unwrap() + 8;
    docs[start..start + docs[start..].find("```").unwrap()].to_owned()
}

#[test]
fn a_declared_input_not_given_is_named_not_held_at_zero_in_silence() {
    let dir = temp_dir("input-not-given");
    std::fs::write(dir.join("m.toml"), input_example()).unwrap();
    let out = armbond(
        &["graph", "m.toml", "--simulate", "0.1", "--dot", "m.dot"],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains(
            "warning: input `u` is not given: held at 0 for the whole run (pass --input u=VALUE)"
        ),
        "{stderr}"
    );
    let out = armbond(
        &[
            "graph",
            "m.toml",
            "--simulate",
            "0.1",
            "--input",
            "u=1",
            "--dot",
            "m.dot",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("not given"), "{stderr}");
}

#[test]
fn a_budget_scaled_past_the_machine_is_an_error_not_an_allocation_abort() {
    // `--budget-scale 1e300` lets 1e14 samples past the value budget; the
    // times alone are 800 TB, and the infallible allocation aborted.
    let dir = temp_dir("huge-samples");
    std::fs::write(dir.join("m.toml"), input_example()).unwrap();
    let out = armbond(
        &[
            "--budget-scale",
            "1e300",
            "graph",
            "m.toml",
            "--simulate",
            "0.1",
            "--samples",
            "100000000000000",
            "--input",
            "u=1",
            "--dot",
            "m.dot",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("100000000000000 samples do not fit in memory (8.00e14 bytes"),
        "{stderr}"
    );
    assert!(!dir.join("m.dot").exists());
}

#[test]
fn robots_at_the_depth_limits_are_handled_within_half_a_gigabyte() {
    // Memory bounds at the limits' values (virtual memory, which counts
    // the libraries mapped: armbond starts in about 150 MB). `mjcf` on a
    // 1,000-link chain or star ran past 120 s at 3 to 8.6 GB.
    let dir = temp_dir("depth-memory");
    std::fs::write(dir.join("chain.urdf"), serial_chain(1000)).unwrap();
    std::fs::write(dir.join("star.urdf"), links(1000, |_| 0)).unwrap();
    let out = armbond_within(
        500_000,
        &["mjcf", "--urdf", "chain.urdf", "--out-dir", "c"],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("is 1000 bodies deep"), "{stderr}");
    // A star is one body deep: written, every link a child of the world's.
    let out = armbond_within(
        500_000,
        &["mjcf", "--urdf", "star.urdf", "--out-dir", "s"],
        &dir,
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let xml = std::fs::read_to_string(dir.join("s/star.xml")).unwrap();
    assert_eq!(xml.matches("<joint ").count(), 1000);
}
