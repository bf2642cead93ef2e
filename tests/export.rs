//! The generated graph written as a model file (`graph --export`): the
//! place a modeller starts from. Its expressions perform the generator's
//! operations in the generator's order, so the file verifies against
//! MuJoCo unchanged and runs bit for bit as the generated graph does (every
//! case's every largest difference equal, not merely close), on the UR5,
//! the Kinova Jaco, the paper's arm with its drives and the hand-written
//! test robots; `fit` on it recovers a link mass, names a parameter the
//! torques do not depend on, and rejects steps outside the model's domain.

mod common;

use std::path::{Path, PathBuf};

use common::{armbond_in_process, published, temp_dir};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `graph --urdf URDF [--drives D] --export`: the written file.
fn export(dir: &Path, urdf: &Path, drives: Option<&Path>) -> PathBuf {
    let out = dir.join("exported.toml");
    let dot = dir.join("graph.dot");
    let mut args = vec![
        "graph",
        "--urdf",
        s(urdf),
        "--export",
        s(&out),
        "--dot",
        s(&dot),
    ];
    if let Some(d) = drives {
        args.extend_from_slice(&["--drives", s(d)]);
    }
    let (code, c) = armbond_in_process(&args);
    assert_eq!(code, 0, "{}", c.stderr());
    assert!(
        c.stdout().contains(&format!("wrote {}", out.display())),
        "{}",
        c.stdout()
    );
    out
}

/// `verify --urdf URDF [--drives D] [--model M]`: exit code and report.
fn verify(
    dir: &Path,
    tag: &str,
    urdf: &Path,
    drives: Option<&Path>,
    model: Option<&Path>,
) -> (u8, serde_json::Value) {
    let out = dir.join(format!("verify-{tag}"));
    let json = dir.join(format!("{tag}.json"));
    let mut args = vec![
        "verify",
        "--urdf",
        s(urdf),
        "--no-rrd",
        "--no-plots",
        "--out",
        s(&out),
        "--json",
        s(&json),
    ];
    if let Some(d) = drives {
        args.extend_from_slice(&["--drives", s(d)]);
    }
    if let Some(m) = model {
        args.extend_from_slice(&["--model", s(m)]);
    }
    let (code, c) = armbond_in_process(&args);
    let report = std::fs::read_to_string(&json).unwrap_or_else(|e| panic!("{e}: {}", c.stderr()));
    (code, serde_json::from_str(&report).unwrap())
}

/// Every case's every signal: (case, signal, largest difference).
fn departures(report: &serde_json::Value) -> Vec<(String, String, f64)> {
    let mut out = Vec::new();
    for c in report["cases"].as_array().unwrap() {
        for sig in c["signals"].as_array().unwrap() {
            out.push((
                c["name"].as_str().unwrap().to_owned(),
                sig["signal"].as_str().unwrap().to_owned(),
                sig["max_abs"].as_f64().unwrap(),
            ));
        }
    }
    out
}

/// Exports `urdf`'s graph, verifies the file and the generated graph, and
/// checks they agree bit for bit; returns the worst closed-loop |dq|.
fn round_trip(name: &str, urdf: &Path, drives: Option<&Path>) -> f64 {
    let dir = temp_dir(&format!("export-{name}"));
    let model = export(&dir, urdf, drives);
    let text = std::fs::read_to_string(&model).unwrap();
    assert!(
        text.contains("[robot]") && text.contains("gravity = \"g\""),
        "{name}"
    );
    let (code_gen, generated) = verify(&dir, "generated", urdf, drives, None);
    let (code_file, file) = verify(&dir, "file", urdf, drives, Some(&model));
    assert_eq!(code_gen, 0, "{name}: the generated graph verifies");
    assert_eq!(code_file, 0, "{name}: the exported file verifies unchanged");
    let (a, b) = (departures(&generated), departures(&file));
    assert_eq!(a.len(), b.len(), "{name}");
    assert!(!a.is_empty());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.0.as_str(), x.1.as_str()), (y.0.as_str(), y.1.as_str()));
        assert_eq!(
            x.2.to_bits(),
            y.2.to_bits(),
            "{name} {} {}: generated {:e}, file {:e}",
            x.0,
            x.1,
            x.2,
            y.2
        );
    }
    a.iter()
        .filter(|x| x.0.contains("-closed-") && x.1.starts_with("q."))
        .map(|x| x.2)
        .fold(0.0, f64::max)
}

#[test]
fn the_exported_ur5_runs_bit_for_bit_as_the_generated_graph() {
    let dq = round_trip(
        "ur5",
        &published("ur_description/urdf/ur5_robot.urdf"),
        None,
    );
    eprintln!("UR5 exported: worst closed-loop |dq| {dq:.2e} rad");
    assert!(dq < 1e-13, "{dq:e}");
}

#[test]
fn the_exported_kinova_runs_bit_for_bit_as_the_generated_graph() {
    let dq = round_trip(
        "kinova",
        &published("kinova_description/robots/kinova.urdf"),
        None,
    );
    eprintln!("Kinova exported: worst closed-loop |dq| {dq:.2e} rad");
    assert!(dq < 1e-11, "{dq:e}");
}

#[test]
fn the_exported_paper_arm_with_its_drives_runs_bit_for_bit_as_the_generated_graph() {
    let r = root();
    let dq = round_trip(
        "paper-arm",
        &r.join("urdf/picking_arm_harvest.urdf"),
        Some(&r.join("urdf/picking_arm_drives.toml")),
    );
    assert!(dq < 1e-14, "{dq:e}");
}

#[test]
fn the_exported_test_robots_run_bit_for_bit_as_their_generated_graphs() {
    // A prismatic joint, damping, a tree, welded links, a skew axis, full
    // inertia tensors, an rpy origin with a drive.
    let dir = root().join("tests/robots");
    for name in [
        "prismatic",
        "damping",
        "tree",
        "fixed_links",
        "skew_axis",
        "full_inertia",
    ] {
        round_trip(name, &dir.join(format!("{name}.urdf")), None);
    }
    round_trip(
        "rpy_origin",
        &dir.join("rpy_origin.urdf"),
        Some(&dir.join("drives.toml")),
    );
}

#[test]
fn the_file_names_its_parameters_and_reads_as_the_generated_graph_reads() {
    let r = root();
    let dir = temp_dir("export-names");
    let model = export(
        &dir,
        &r.join("urdf/picking_arm_harvest.urdf"),
        Some(&r.join("urdf/picking_arm_drives.toml")),
    );
    let text = std::fs::read_to_string(&model).unwrap();
    let mf = armbond::bondgraph::file::parse(&text, &model).unwrap();
    let p = |n: &str| {
        mf.parameters
            .iter()
            .find(|x| x.0 == n)
            .unwrap_or_else(|| panic!("no parameter {n}"))
            .1
    };
    // Table 3 of the paper, through the drive file, and g.
    assert_eq!(p("L_joint5"), 5.4e-3);
    assert_eq!(p("R_joint5"), 2.3);
    assert_eq!(p("Kt_joint6"), 0.39);
    assert_eq!(p("g"), 9.80665);
    let map = mf.robot.as_ref().unwrap();
    let joints: Vec<&str> = map.joints.iter().map(|j| j.joint.name.as_str()).collect();
    assert_eq!(joints, ["joint5", "joint6"]);
    assert!(map.joints.iter().all(|j| j.current.is_some()), "drives");
    // The header says how to verify it.
    assert!(text.starts_with("# The bond graph armbond"));
    assert!(text.contains("armbond verify --urdf"), "{text}");
}

#[test]
fn fit_on_the_exported_ur5_recovers_a_link_mass_and_stays_in_the_models_domain() {
    let urdf = published("ur_description/urdf/ur5_robot.urdf");
    let dir = temp_dir("export-fit");
    // A drive on the shoulder, so the file has a rotor inertia.
    let drives = dir.join("ur5_drives.toml");
    std::fs::write(
        &drives,
        std::fs::read_to_string(root().join("tests/robots/drives.toml"))
            .unwrap()
            .replace("[joint.j1]", "[joint.shoulder_pan_joint]"),
    )
    .unwrap();
    let model = export(&dir, &urdf, Some(&drives));
    let text = std::fs::read_to_string(&model).unwrap();
    let mf = armbond::bondgraph::file::parse(&text, &model).unwrap();
    let value = |n: &str| mf.parameters.iter().find(|x| x.0 == n).unwrap().1;
    let line = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("{name} = ")))
            .unwrap_or_else(|| panic!("no line {name}"))
            .to_owned()
    };
    assert!(line("m_forearm_link").starts_with("m_forearm_link = 2.275 "));
    let with = |name: &str, v: f64, tag: &str| {
        let p = dir.join(format!("{tag}.toml"));
        std::fs::write(
            &p,
            text.replacen(&line(name), &format!("{name} = {v:e}"), 1),
        )
        .unwrap();
        p
    };
    let fit = |model: &Path, free: &str, tag: &str| {
        let out = dir.join(format!("fit-{tag}"));
        let fitted = dir.join(format!("fitted-{tag}.toml"));
        let (code, c) = armbond_in_process(&[
            "fit",
            "--urdf",
            s(&urdf),
            "--drives",
            s(&drives),
            "--model",
            s(model),
            "--free",
            free,
            "--out",
            s(&out),
            "--fitted",
            s(&fitted),
        ]);
        assert_eq!(code, 0, "{}", c.stderr());
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
        (r, c.stdout())
    };
    let after = |r: &serde_json::Value, k: usize| r["parameters"][k]["after"].as_f64().unwrap();

    // A link mass 10 % high is recovered.
    let (r, _) = fit(
        &with("m_forearm_link", 2.5025, "mass"),
        "m_forearm_link",
        "mass",
    );
    eprintln!(
        "UR5 exported: m_forearm_link 2.5025 -> {} kg (URDF 2.275), residual {} -> {}",
        after(&r, 0),
        r["rms_before"],
        r["rms_after"]
    );
    assert!((after(&r, 0) - 2.275).abs() < 1e-6 * 2.275, "{r}");
    assert!(r["rms_after"].as_f64().unwrap() < 1e-9 * r["rms_before"].as_f64().unwrap());

    // With the rotor's inertia freed too: the link torques exclude the
    // rotor (MuJoCo's armature is removed, the bond graph's torque is read
    // on the link side of the gearbox), so the data cannot determine it,
    // and the fit says so rather than quote a standard error.
    let jm = value("Jm_shoulder_pan_joint");
    let (r, stdout) = fit(
        &with("m_forearm_link", 2.5025, "rotor"),
        "m_forearm_link,Jm_shoulder_pan_joint",
        "rotor",
    );
    assert!((after(&r, 0) - 2.275).abs() < 1e-6 * 2.275, "{r}");
    assert!(
        stdout.contains("the torques do not depend on `Jm_shoulder_pan_joint`"),
        "{stdout}"
    );
    assert_eq!(r["without_effect"][0], "Jm_shoulder_pan_joint");
    assert!(r["parameters"][1]["standard_error"].is_null(), "{r}");
    assert!((after(&r, 1) - jm).abs() < 1e-6 * jm, "moved: {r}");

    // A mass error the shoulder's moment cannot explain drives it towards
    // negative values, where the model does not compile: those steps are
    // rejected, the fit ends inside the domain, and says so.
    let (r, stdout) = fit(
        &with("m_forearm_link", 2.5025, "outside"),
        "I3_shoulder_link",
        "outside",
    );
    eprintln!("UR5 exported, outside: {r}");
    assert!(r["rejected_steps"].as_u64().unwrap() > 0, "{r}");
    assert!(
        stdout.contains("left the model's domain and were rejected"),
        "{stdout}"
    );
    assert!(after(&r, 0) >= 0.0, "{r}");
}
