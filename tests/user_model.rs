//! The model under test is the user's: a hand-written bond graph attached
//! to the robot's URDF through its `[robot]` section, verified against
//! MuJoCo on the same motions, and refused with the file, line and joint
//! when it does not fit the robot.

mod common;

use std::path::{Path, PathBuf};

use common::{armbond_in_process, temp_dir};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// `verify --urdf two_link_arm.urdf --model MODEL` in process with `extra`
/// arguments: the exit code, the JSON report and standard error.
fn verify_two_link(model: &Path, extra: &[&str]) -> (u8, serde_json::Value, String) {
    let urdf = models().join("two_link_arm.urdf");
    let mut args = vec![
        "verify",
        "--urdf",
        urdf.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--no-rrd",
        "--no-plots",
        "--json",
        "-",
    ];
    let out = temp_dir(&format!(
        "user-model-{}",
        model.file_stem().unwrap().to_string_lossy()
    ))
    .join("run");
    let out = out.to_str().unwrap().to_owned();
    args.extend_from_slice(&["--out", &out]);
    args.extend_from_slice(extra);
    let (code, capture) = armbond_in_process(&args);
    let report = serde_json::from_str(&capture.stdout()).unwrap_or(serde_json::Value::Null);
    (code, report, capture.stderr())
}

/// The largest `max_abs` of the signals of `kind` over every case.
fn worst(report: &serde_json::Value, kind: &str) -> f64 {
    report["cases"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|c| c["signals"].as_array().unwrap().clone())
        .filter(|s| {
            s["signal"]
                .as_str()
                .unwrap()
                .starts_with(&format!("{kind}."))
        })
        .map(|s| s["max_abs"].as_f64().unwrap())
        .fold(0.0, f64::max)
}

/// The two-link model file with `edit` applied, written to a temporary file.
fn edited(name: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let text = std::fs::read_to_string(models().join("two_link_arm.toml")).unwrap();
    let new = edit(&text);
    assert_ne!(new, text, "the edit changes the file");
    let dir = temp_dir(&format!("user-model-edit-{name}"));
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, new).unwrap();
    p
}

#[test]
fn a_textbook_two_link_arm_written_by_hand_agrees_with_mujoco_to_round_off() {
    // Before this there was no way to verify a hand-written model against
    // the robot it describes: only armbond's own generated graphs.
    let (code, report, stderr) = verify_two_link(&models().join("two_link_arm.toml"), &[]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(report["pass"], true);
    assert_eq!(report["cases"].as_array().unwrap().len(), 6);
    // Matched RK4: the model's states are constant maps of MuJoCo's, so the
    // two integrate the same discrete equations.
    assert!(worst(&report, "q") < 1e-12, "{}", worst(&report, "q"));
    assert!(worst(&report, "tau") < 1e-10, "{}", worst(&report, "tau"));
    let bg = &report["models"][0]["bond_graph"];
    assert!(
        bg["model_file"]
            .as_str()
            .unwrap()
            .ends_with("two_link_arm.toml")
    );
    // The elbow's speed is read as a combination of the two links' momenta
    // (link 2's inertia sits on q1' + q2').
    let elbow = bg["joints"][1].as_str().unwrap();
    assert!(
        elbow.contains("p(`link1.I`)") && elbow.contains("p(`link2.I`)"),
        "{elbow}"
    );
    assert_eq!(bg["gravity"]["file_value"], 9.81);
    assert_eq!(bg["gravity"]["bound"], 9.80665);
}

#[test]
fn gravity_is_bound_to_the_scenario_s_and_an_unbound_g_of_9_81_is_a_departure_gravity_can_fix() {
    // The 9.81 against 9.80665: off by 2.9e-3 rad and nothing said why.
    let unbound = edited("unbound", |t| t.replace("gravity = \"g\"\n", ""));
    let (code, report, stderr) = verify_two_link(&unbound, &["--motion", "all_joints"]);
    assert_eq!(code, 1, "{stderr}");
    assert!(worst(&report, "q") > 1e-5, "{}", worst(&report, "q"));
    assert!(
        stderr.contains("names no gravity parameter"),
        "the note says the model keeps its own gravity: {stderr}"
    );
    // The same model at the model's own gravity: round-off again.
    let (code, report, stderr) =
        verify_two_link(&unbound, &["--motion", "all_joints", "--gravity", "9.81"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(worst(&report, "q") < 1e-12, "{}", worst(&report, "q"));
    assert_eq!(report["models"][0]["gravity"], 9.81);
}

#[test]
fn a_one_percent_inertia_error_in_the_model_fails_beyond_round_off() {
    let wrong = edited("inertia", |t| t.replacen("I2 = 0.003 ", "I2 = 0.00303 ", 1));
    let (code, report, stderr) = verify_two_link(&wrong, &["--motion", "all_joints"]);
    assert_eq!(code, 1, "{stderr}");
    assert_eq!(report["pass"], false);
    assert!(worst(&report, "q") > 1e-6, "{}", worst(&report, "q"));
    assert!(
        stderr.contains("FAIL two_link_arm-all_joints-closed-matched")
            && stderr.contains("beyond what round-off can explain"),
        "{stderr}"
    );
}

#[test]
fn a_model_tolerance_section_is_the_modeller_s_tolerance() {
    // The 1 % inertia error passes when the modeller allows 1e-3 rad and
    // the rest; the report keeps the departure.
    let tol = "\n[tolerance]\nq = { abs = 1e-3, why = \"a point-mass sketch\" }\nqd = { abs = 1e-2, why = \"with q\" }\nqdd = { abs = 1.0, why = \"with q\" }\ntau = { abs = 1e-2, why = \"with q\" }\np = { abs = 1e-2, why = \"with q\" }\ne = { abs = 1e-2, why = \"with q\" }\nu = { abs = 1e-2, why = \"with q\" }\n";
    let loose = edited("tolerance", |t| {
        format!("{}{tol}", t.replacen("I2 = 0.003 ", "I2 = 0.00303 ", 1))
    });
    let (code, report, stderr) =
        verify_two_link(&loose, &["--motion", "all_joints", "--drive", "closed"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(worst(&report, "q") > 1e-6, "the departure is reported");
    assert_eq!(report["tolerances"]["matched"]["q"]["abs"], 1e-3);
    let bad = edited("tolerance-bad", |t| {
        format!("{t}\n[tolerance]\nq = {{ abs = -1, why = \"x\" }}\n")
    });
    let (code, _, stderr) = verify_two_link(&bad, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("tolerance-bad.toml")
            && stderr.contains("[tolerance] q: abs must be positive"),
        "{stderr}"
    );
}

#[test]
fn a_map_that_does_not_fit_the_robot_is_refused_naming_the_file_line_and_joint() {
    for (name, edit, expect) in [
        (
            "unmapped",
            Box::new(|t: &str| {
                t.replace(
                    "[robot.joints.elbow]\nangle = \"q2\"\nspeed = \"b_tau2\"\ncommand = \"tau2\"\n",
                    "",
                )
            }) as Box<dyn Fn(&str) -> String>,
            "does not map joint `elbow`",
        ),
        (
            "unknown-joint",
            Box::new(|t: &str| t.replace("[robot.joints.elbow]", "[robot.joints.wrist]")),
            "joint `wrist`: the robot has no moving joint of that name",
        ),
        (
            "not-a-displacement",
            Box::new(|t: &str| t.replacen("angle = \"q2\"", "angle = \"q9\"", 1)),
            "angle `q9` is not a displacement",
        ),
        (
            "wrong-angle",
            Box::new(|t: &str| t.replacen("angle = \"q2\"", "angle = \"q1\"", 1)),
            "angle `q1` integrates the flow of bond `b_tau1`",
        ),
        (
            "domain",
            Box::new(|t: &str| {
                t.replacen(
                    "from = \"elbow_torque\"\nto = \"J2\"\ndomain = \"rotational\"",
                    "from = \"elbow_torque\"\nto = \"J2\"\ndomain = \"translational\"",
                    1,
                )
            }),
            "speed bond `b_tau2` is in the translational domain, but the joint is Continuous",
        ),
        (
            "command",
            Box::new(|t: &str| t.replacen("command = \"tau2\"", "command = \"tau9\"", 1)),
            "command `tau9` is not an input of the model (its inputs: tau1, tau2)",
        ),
        (
            "gravity",
            Box::new(|t: &str| t.replacen("gravity = \"g\"", "gravity = \"gee\"", 1)),
            "[robot] gravity: `gee` is not a parameter",
        ),
        (
            "current",
            Box::new(|t: &str| {
                t.replacen(
                    "command = \"tau2\"",
                    "command = \"tau2\"\ncurrent = \"b_tau2\"",
                    1,
                )
            }),
            "the joint has no drive (a torque command): it takes no `current`",
        ),
        (
            "no-map",
            Box::new(|t: &str| t[..t.find("\n[robot]\n").unwrap()].to_owned()),
            "the model has no [robot] section",
        ),
        (
            "expression",
            Box::new(|t: &str| t.replacen("\"-c2 * sin(q1 + q2)\"", "\"-c2 * sin(q1 + q3)\"", 1)),
            "unknown name `q3`",
        ),
    ] {
        let model = edited(name, edit);
        let (code, _, stderr) = verify_two_link(&model, &[]);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert!(stderr.contains(expect), "{name}: {stderr}");
        assert!(
            stderr.contains(&format!("{name}.toml")),
            "{name}: names the file: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    }
    // Line and column of an unknown name in an expression: the file's.
    let model = edited("expression-place", |t| {
        t.replacen("\"-c2 * sin(q1 + q2)\"", "\"-c2 * sin(q1 + q3)\"", 1)
    });
    let text = std::fs::read_to_string(&model).unwrap();
    let line = text[..text.find("q3").unwrap()].matches('\n').count() + 1;
    let (_, _, stderr) = verify_two_link(&model, &[]);
    assert!(
        stderr.contains(&format!("expression-place.toml:{line}:")),
        "line {line}: {stderr}"
    );
}

#[test]
fn two_joints_read_from_one_state_are_fewer_storage_elements_than_joints() {
    // The elbow mapped onto the shoulder's speed: one momentum for two joints.
    let model = edited("one-state", |t| {
        t.replacen(
            "angle = \"q2\"\nspeed = \"b_tau2\"",
            "angle = \"q1\"\nspeed = \"b_tau1\"",
            1,
        )
    });
    let (code, _, stderr) = verify_two_link(&model, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("joint `elbow`")
            && stderr.contains("fewer independent storage elements than the robot has joints"),
        "{stderr}"
    );
}

#[test]
fn a_log_of_a_negative_number_during_a_run_is_named_with_the_element_and_the_time() {
    // The modulus turns NaN once q1 passes 0.5 rad (at 1.5 s of the
    // shoulder's sweep): an error naming the element, the operation and
    // when, exit 2, not a "diverged" with no cause.
    let model = edited("log", |t| {
        t.replacen(
            "modulus = \"-c1 * sin(q1)\"",
            "modulus = \"-c1 * sin(q1) + 0.001 * log(0.5 - q1)\"",
            1,
        )
    });
    let (code, _, stderr) = verify_two_link(&model, &["--motion", "shoulder", "--drive", "closed"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("the modulus of `link1.x`")
            && stderr.contains("log of -")
            && stderr.contains("at about t = 1.4"),
        "{stderr}"
    );
}

#[test]
fn the_paper_s_joints_v_and_vi_written_by_hand_agree_with_mujoco_to_round_off() {
    // Figure 3 as a model file: two DC motors with gearboxes, rod 5, and
    // rod 6 with the end-effector and citrus as one body (its principal
    // inertias computed by parameter expressions, the Euler ring on its
    // body-frame angular velocity), against the arm's URDF and drives.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = temp_dir("user-model-paper");
    let out = dir.join("run");
    let (code, capture) = armbond_in_process(&[
        "verify",
        "--urdf",
        root.join("urdf/picking_arm_harvest.urdf").to_str().unwrap(),
        "--drives",
        root.join("urdf/picking_arm_drives.toml").to_str().unwrap(),
        "--model",
        models()
            .join("picking_arm_joints_5_6.toml")
            .to_str()
            .unwrap(),
        "--no-rrd",
        "--no-plots",
        "--json",
        "-",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{}", capture.stderr());
    let report: serde_json::Value = serde_json::from_str(&capture.stdout()).unwrap();
    assert!(worst(&report, "q") < 1e-12, "{}", worst(&report, "q"));
    assert!(worst(&report, "i") < 1e-12, "{}", worst(&report, "i"));
    assert!(worst(&report, "tau") < 1e-10, "{}", worst(&report, "tau"));
    // The paper's states: p1 = I5zz q5', p5 = I6zz q6', the windings' L i.
    let joints = &report["models"][0]["bond_graph"]["joints"];
    let j5 = joints[0].as_str().unwrap();
    let j6 = joints[1].as_str().unwrap();
    assert!(j5.contains("p(`rod5.I`)") && j5.contains("`L5`"), "{j5}");
    assert!(j6.contains("p(`body6.I3`)") && j6.contains("`L6`"), "{j6}");
    // The model's own ledger, per element, closes to RK4's discretization
    // of the power integrals at this step (the generated graph's residual on
    // this sweep is the same, -1.5e-8 of the largest flow of energy).
    let energy = &report["cases"][0]["energy"];
    assert!(
        energy["relative_residual"].as_f64().unwrap().abs() < 1e-7,
        "{energy}"
    );
    assert!(energy["dissipated"].as_array().unwrap().len() == 2);
}
