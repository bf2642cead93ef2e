//! The diagnosis names which term of which joint departs: the paper's
//! model agrees in every part; its two simplified variants and a wrong
//! inertia are named by joint and part; MuJoCo's energies close.

mod common;

use std::path::{Path, PathBuf};

use common::{armbond_in_process, temp_dir};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `armbond diagnose` on the paper's arm with `model`: exit code, JSON, stderr.
fn diagnose_arm(model: &str) -> (u8, serde_json::Value, String) {
    let out = temp_dir(&format!("diagnose-{}", model.replace(['/', '.'], "-"))).join("run");
    let (code, c) = armbond_in_process(&[
        "diagnose",
        "--urdf",
        root()
            .join("urdf/picking_arm_harvest.urdf")
            .to_str()
            .unwrap(),
        "--drives",
        root()
            .join("urdf/picking_arm_drives.toml")
            .to_str()
            .unwrap(),
        "--model",
        root().join(model).to_str().unwrap(),
        "--every",
        "20",
        "--json",
        "-",
        "--out",
        out.to_str().unwrap(),
    ]);
    let json = serde_json::from_str(&c.stdout()).unwrap_or(serde_json::Value::Null);
    (code, json, c.stderr())
}

/// The verdict of `part` of joint `j`.
fn verdict(d: &serde_json::Value, j: usize, part: &str) -> String {
    d["joints"][j]["parts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["part"] == part)
        .unwrap()["verdict"]
        .as_str()
        .unwrap()
        .to_owned()
}

#[test]
fn the_paper_s_model_agrees_in_every_part_and_mujoco_s_energy_closes() {
    let (code, d, stderr) = diagnose_arm("models/picking_arm_joints_5_6.toml");
    assert_eq!(code, 0, "{stderr}");
    assert!(d["worst"].is_null(), "{}", d["summary"]);
    for j in 0..2 {
        for part in ["inertial", "velocity-product", "static", "dissipative"] {
            assert_eq!(verdict(&d, j, part), "agrees", "joint {j} {part}");
        }
    }
    // The gravity part is most of joint V's torque: the comparison is of
    // real torques, not of zeros.
    let g = &d["joints"][0]["parts"][2];
    assert!(g["mujoco_max"].as_f64().unwrap() > 1.0, "{g}");
    let e = &d["mujoco_energy"];
    let work = e["actuator_work"].as_f64().unwrap();
    assert!(work > 1.0, "{e}");
    // With drives the motor torque's work is a trapezoid over the steps.
    assert!(e["residual"].as_f64().unwrap().abs() < 1e-4 * work, "{e}");
}

#[test]
fn joint_vi_s_link_as_a_point_mass_is_named_as_the_inertial_part() {
    // Rod 6's rotational inertia dropped: joint V loses rod 6's large
    // transverse inertias (Table 2's Ixx, Iyy), joint VI its own Izz; the
    // gravity parts are untouched.
    let (code, d, stderr) = diagnose_arm("models/picking_arm_point_mass.toml");
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(d["worst"][0], "joint5");
    assert_eq!(d["worst"][1], "inertial");
    assert!(verdict(&d, 0, "inertial").ends_with("% low"), "{d}");
    assert!(verdict(&d, 1, "inertial").ends_with("% low"), "{d}");
    assert_eq!(verdict(&d, 0, "static"), "agrees");
    assert_eq!(verdict(&d, 1, "static"), "agrees");
    assert!(
        d["summary"][0]
            .as_str()
            .unwrap()
            .starts_with("joint joint5: inertial part "),
        "{}",
        d["summary"]
    );
}

#[test]
fn the_coupling_between_the_joints_dropped_is_named_as_joint_vi_s_missing_gravity() {
    // Without joint VI's share of body 6's vertical motion, gravity no
    // longer acts on joint VI: its gravity part is missing, the largest
    // departure; the inertial coupling is low on both joints.
    let (code, d, stderr) = diagnose_arm("models/picking_arm_uncoupled.toml");
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(d["worst"][0], "joint6");
    assert_eq!(d["worst"][1], "static");
    assert_eq!(verdict(&d, 1, "static"), "missing");
    assert!(verdict(&d, 0, "inertial").ends_with("% low"), "{d}");
    assert_eq!(verdict(&d, 0, "static"), "agrees");
}

#[test]
fn a_one_percent_inertia_error_is_named_as_the_elbow_s_inertial_part_and_verify_says_so() {
    let text = std::fs::read_to_string(root().join("models/two_link_arm.toml")).unwrap();
    let dir = temp_dir("diagnose-inertia");
    let model: PathBuf = dir.join("inertia.toml");
    std::fs::write(&model, text.replacen("I2 = 0.003 ", "I2 = 0.00303 ", 1)).unwrap();
    let urdf = root().join("models/two_link_arm.urdf");
    let out = dir.join("run");
    let (code, c) = armbond_in_process(&[
        "verify",
        "--urdf",
        urdf.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--motion",
        "elbow",
        "--no-rrd",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    let stdout = c.stdout();
    // The worst part is named first: the elbow's inertial part, too high.
    let line = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("joint elbow:"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        line.contains("inertial part") && line.contains("% high"),
        "{line}"
    );
    assert!(
        !stdout.contains("gravity part"),
        "gravity is right in this model: {stdout}"
    );
}

#[test]
fn the_generated_graph_of_a_damped_robot_agrees_in_every_part_dissipation_included() {
    // Without --model the generated graph is diagnosed: every part agrees,
    // the dissipative one (URDF damping) not zero.
    let out = temp_dir("diagnose-damping").join("run");
    let (code, c) = armbond_in_process(&[
        "diagnose",
        "--urdf",
        root().join("tests/robots/damping.urdf").to_str().unwrap(),
        "--json",
        "-",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{}", c.stderr());
    let d: serde_json::Value = serde_json::from_str(&c.stdout()).unwrap();
    for j in 0..2 {
        let diss = &d["joints"][j]["parts"][3];
        assert!(diss["mujoco_max"].as_f64().unwrap() > 1e-3, "{diss}");
        assert_eq!(diss["verdict"], "agrees", "{diss}");
    }
    // The held torques' work is exact; the damping's power b qd^2 is
    // integrated by the trapezoid rule at 1 ms: 8e-7 of the work here.
    let e = &d["mujoco_energy"];
    assert!(e["dissipated"].as_f64().unwrap() > 0.1, "{e}");
    let work = e["actuator_work"].as_f64().unwrap();
    assert!(e["residual"].as_f64().unwrap().abs() < 1e-5 * work, "{e}");
}
