//! Two MuJoCo versions side by side: 2.2.2 (Debian) and 4.1.0 (PyPI
//! `mujoco-core`), both opened in this process. Their bindings match the
//! installed headers; their URDF importers and armbond's MJCF give the same
//! mass matrix on a rotated inertial frame (the MuJoCo 3.12.0 bug a
//! cross-version check exists to see); `verify --mujoco all` compares the
//! bond graph with each and the versions with each other, and fails a model
//! that departs; a missing or wrong library is a clear error.

mod common;

use std::path::{Path, PathBuf};

use armbond::harness::scenario::{Scenario, UrdfSettings};
use armbond::harness::versions;
use armbond::mujoco::{Data, Model, Version};
use common::{armbond, published, quick_bench, temp_dir};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The `Headers: SHA-256` a bindings file records.
fn recorded_digest(bindings: &str) -> String {
    let text = std::fs::read_to_string(repo(bindings)).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix("//! Headers: SHA-256 "))
        .unwrap_or_else(|| panic!("{bindings} records no header digest"))
        .trim()
        .to_owned()
}

/// `scripts/header-digest.sh INCLUDE_DIR`.
fn digest_of(include: &Path) -> String {
    let out = std::process::Command::new(repo("scripts/header-digest.sh"))
        .arg(include)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

/// The include directory of the installed `mujoco-core` wheel.
fn wheel_include() -> PathBuf {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import importlib.util as u; print(u.find_spec('mujoco').submodule_search_locations[0])",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "no mujoco wheel: run scripts/setup.sh (pip install --no-deps mujoco-core==4.1.0)"
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim()).join("include")
}

#[test]
fn each_versions_bindings_were_generated_from_the_installed_headers() {
    for (bindings, include) in [
        ("src/mujoco/ffi.rs", PathBuf::from("/usr/include")),
        ("src/mujoco/ffi41.rs", wheel_include()),
    ] {
        assert_eq!(
            recorded_digest(bindings),
            digest_of(&include),
            "{bindings} is stale against {}: run scripts/gen-bindings.sh",
            include.display()
        );
    }
}

#[test]
fn both_versions_open_in_one_process_and_step_the_arm_alike() {
    // The same model stepped 2000 times in each library: each runs its own
    // code (RTLD_DEEPBIND), and the two agree to round-off.
    let path = repo("mjcf/picking_arm_harvest.xml");
    let mut finals = Vec::new();
    for v in Version::ALL {
        v.available().unwrap();
        let m = Model::from_file_with(&path, v).unwrap();
        assert_eq!(m.version(), v);
        let mut d = Data::new(&m);
        d.ctrl_mut().fill(6.0);
        for _ in 0..2000 {
            d.step().unwrap();
        }
        assert!(
            d.qpos().iter().all(|q| q.abs() > 1e-3),
            "{v}: {:?}",
            d.qpos()
        );
        finals.push((d.qpos().to_vec(), d.act().to_vec()));
    }
    let ((qa, ia), (qb, ib)) = (&finals[0], &finals[1]);
    for (a, b) in qa.iter().zip(qb).chain(ia.iter().zip(ib)) {
        assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0), "{a} against {b}");
    }
}

/// The rotated-inertia URDF, and a copy without the rotation (what an
/// importer that drops it reads).
fn rotated_and_flat(dir: &Path) -> (PathBuf, PathBuf) {
    let rotated = repo("tests/robots/rotated_inertia.urdf");
    let text = std::fs::read_to_string(&rotated).unwrap();
    let flat_text = text.replace(
        r#"rpy="1.5707963267948966 0 0"/><mass"#,
        r#"rpy="0 0 0"/><mass"#,
    );
    assert_ne!(text, flat_text);
    let flat = dir.join("flat_inertia.urdf");
    std::fs::write(&flat, flat_text).unwrap();
    (rotated, flat)
}

fn mass_at_zero(model: &Model) -> f64 {
    let mut d = Data::new(model);
    d.forward().unwrap();
    d.full_mass_matrix()[0]
}

#[test]
fn mujocos_own_urdf_importer_keeps_a_rotated_inertial_frame_in_both_versions() {
    let dir = temp_dir("versions-importer");
    let (rotated, flat) = rotated_and_flat(&dir);
    for v in Version::ALL {
        let m = Model::from_file_with(&rotated, v).unwrap();
        assert!(
            (mass_at_zero(&m) - 2.0).abs() < 1e-12,
            "{v}: {}",
            mass_at_zero(&m)
        );
        let m = Model::from_file_with(&flat, v).unwrap();
        assert!(
            (mass_at_zero(&m) - 1.0).abs() < 1e-12,
            "{v}: {}",
            mass_at_zero(&m)
        );
    }
}

#[test]
fn the_version_comparison_passes_round_off_and_fails_a_dropped_rotation() {
    let dir = temp_dir("versions-compare");
    let (rotated, flat) = rotated_and_flat(&dir);
    let ctx = armbond::run::RunContext::default();
    let settings = UrdfSettings::default();
    let a = Scenario::from_urdf(&rotated, None, &settings, &ctx).unwrap();
    let b = a.with_mujoco(Version::V4_1, true, &ctx).unwrap();
    assert_eq!(b.name(), "rotated_inertia-mujoco-4.1.0");
    let bound = armbond::harness::compare::Tolerances::builtin()
        .versions
        .relative
        .max;
    let same = versions::compare("rotated_inertia", &a, &b, 5, bound).unwrap();
    assert!(same.pass, "{:?}", same.lines());
    assert_eq!(
        (same.reference.as_str(), same.other.as_str()),
        ("2.2.2", "4.1.0")
    );
    for d in [
        &same.mass_matrix,
        &same.bias,
        &same.positions,
        &same.orientations,
    ] {
        assert!(d.relative < 1e-14, "{:?}", same.lines());
    }
    // What a version with issue 3559 would give: the same robot with M = 1.0.
    let dropped = Scenario::from_urdf(&flat, None, &settings, &ctx)
        .unwrap()
        .with_mujoco(Version::V4_1, true, &ctx)
        .unwrap();
    let off = versions::compare("rotated_inertia", &a, &dropped, 5, bound).unwrap();
    assert!(!off.pass);
    assert!(
        (off.mass_matrix.relative - 0.5).abs() < 1e-12,
        "{:?}",
        off.lines()
    );
    assert!(
        off.mass_matrix.at.contains("M[0][0]"),
        "{}",
        off.mass_matrix.at
    );
}

/// `verify --mujoco all` in `dir`: exit code, stdout and the report.
fn verify_all(dir: &Path, args: &[&str]) -> (i32, String, serde_json::Value) {
    let out = armbond(
        &[
            &[
                "verify",
                "--mujoco",
                "all",
                "--no-rrd",
                "--no-plots",
                "--out",
                "run",
            ],
            args,
        ]
        .concat(),
        dir,
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let report = std::fs::read_to_string(dir.join("run/report.json"))
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(serde_json::Value::Null);
    (
        out.status.code().unwrap_or(-1),
        format!("{stdout}{}", String::from_utf8_lossy(&out.stderr)),
        report,
    )
}

/// Every case of each version passed, and the versions agree.
fn assert_both_versions_pass(code: i32, text: &str, report: &serde_json::Value) {
    assert_eq!(code, 0, "{text}");
    assert_eq!(report["provenance"]["mujoco"], "2.2.2, 4.1.0", "{report}");
    let cases = report["cases"].as_array().unwrap();
    for v in ["2.2.2", "4.1.0"] {
        let tag = format!("-mujoco-{v}-");
        let n = cases
            .iter()
            .filter(|c| c["name"].as_str().unwrap().contains(&tag))
            .count();
        assert!(n > 0 && 2 * n == cases.len(), "{v}: {n} of {}", cases.len());
    }
    let diffs = report["mujoco_versions"].as_array().unwrap();
    assert!(!diffs.is_empty());
    for d in diffs {
        assert_eq!(d["pass"], true, "{d}");
        assert!(
            d["mass_matrix"]["relative"].as_f64().unwrap() < 1e-12,
            "{d}"
        );
    }
    assert!(text.contains("MuJoCo 4.1.0 against 2.2.2 on"), "{text}");
}

#[test]
fn verify_mujoco_all_on_the_rotated_inertia_robot_reports_the_versions_difference() {
    let dir = temp_dir("versions-verify-rotated");
    let urdf = repo("tests/robots/rotated_inertia.urdf");
    let (code, text, report) = verify_all(&dir, &["--urdf", urdf.to_str().unwrap()]);
    assert_both_versions_pass(code, &text, &report);
    assert_eq!(report["mujoco_versions"][0]["scenario"], "rotated_inertia");
}

#[test]
fn verify_mujoco_all_passes_on_the_arm_the_six_dof_arm_and_the_ur5() {
    let dir = temp_dir("versions-verify-arms");
    let ur5 = published("ur_description/urdf/ur5_robot.urdf");
    for args in [
        &["--mode", "harvest"][..],
        &["--six-dof", "default", "--mode", "harvest"][..],
        &["--urdf", ur5.to_str().unwrap(), "--motion", "all_joints"][..],
    ] {
        let _ = std::fs::remove_dir_all(dir.join("run"));
        let (code, text, report) = verify_all(&dir, args);
        assert_both_versions_pass(code, &text, &report);
    }
}

#[test]
fn a_missing_or_wrong_library_is_a_clear_error_and_all_leaves_it_out() {
    let dir = temp_dir("versions-missing");
    let run = |env: &str, args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args(args)
            .env("ARMBOND_MUJOCO_4_1", env)
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let verify = [
        "verify",
        "--mode",
        "idle",
        "--motion",
        "v",
        "--no-rrd",
        "--no-plots",
    ];
    // Named and missing: an error (exit 2), the version and the path named, nothing written.
    let out = run(
        "/nonexistent/libmujoco.so.4.1.0",
        &[&verify[..], &["--mujoco", "4.1"]].concat(),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("MuJoCo 4.1.0 could not be opened")
            && stderr.contains("/nonexistent/libmujoco.so.4.1.0")
            && stderr.contains("mujoco-core==4.1.0"),
        "{stderr}"
    );
    assert!(
        !dir.join("results").exists()
            || std::fs::read_dir(dir.join("results"))
                .unwrap()
                .next()
                .is_none()
    );
    // The wrong library (2.2.2 where 4.1.0 should be): refused, not run.
    let v22 = std::fs::canonicalize("/usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2")
        .or_else(|_| std::fs::canonicalize("/usr/lib/aarch64-linux-gnu/libmujoco.so.2.2.2"))
        .unwrap();
    let out = run(
        v22.to_str().unwrap(),
        &[&verify[..], &["--mujoco", "4.1"]].concat(),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("MuJoCo 4.1.0"), "{stderr}");
    // `all`: the missing one left out with a warning, the rest verified.
    let out = run(
        "/nonexistent/libmujoco.so.4.1.0",
        &[&verify[..], &["--mujoco", "all"]].concat(),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("--mujoco all: left out: MuJoCo 4.1.0"),
        "{stderr}"
    );
    // --version says which loads.
    let out = run("/nonexistent/libmujoco.so.4.1.0", &["--version"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("MuJoCo 2.2.2, the default: loads (mj_version() = 222)")
            && stdout.contains("MuJoCo 4.1.0: not available"),
        "{stdout}"
    );
    // A version armbond has no bindings for: a usage error.
    let out = run("", &[&verify[..], &["--mujoco", "3.12"]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("2.2, 4.1 or all"), "{stderr}");
}

#[test]
fn version_names_both_libraries() {
    let out = armbond(&["--version"], &temp_dir("versions-version"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("MuJoCo 2.2.2, the default: loads (mj_version() = 222)")
            && stdout.contains("MuJoCo 4.1.0: loads (mj_version() = 4001000)"),
        "{stdout}"
    );
}

/// The numbers of a CSV, row by row (the header skipped).
fn csv_numbers(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

#[test]
fn the_commands_that_run_one_mujoco_take_either_version_and_agree() {
    let dir = temp_dir("versions-commands");
    // simulate: the same CSV from both versions, to round-off.
    let mut tables = Vec::new();
    for v in ["2.2", "4.1"] {
        let out_dir = dir.join(format!("sim-{v}"));
        let out = armbond(
            &[
                "simulate",
                "--mode",
                "harvest",
                "--motion",
                "v",
                "--log-every",
                "100",
                "--mujoco",
                v,
                "--out",
                out_dir.to_str().unwrap(),
            ],
            &dir,
        );
        assert!(out.status.success(), "{out:?}");
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("run.json")).unwrap())
                .unwrap();
        let release = if v == "2.2" { "2.2.2" } else { "4.1.0" };
        assert_eq!(run["provenance"]["mujoco"], release, "{run}");
        tables.push(csv_numbers(&out_dir.join("sim_mujoco_harvest_v.csv")));
    }
    assert_eq!(tables[0].len(), tables[1].len());
    assert!(tables[0].len() > 100);
    for (a, b) in tables[0].iter().flatten().zip(tables[1].iter().flatten()) {
        assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{a} against {b}");
    }
    // inverse: the bond graph against 4.1's mj_inverse passes.
    let csv = dir.join("inverse.csv");
    let out = armbond(
        &["inverse", "--mujoco", "4.1", "--out", csv.to_str().unwrap()],
        &dir,
    );
    assert!(out.status.success(), "{out:?}");
    assert!(csv_numbers(&csv).len() > 100);
    // mjcf: written once 4.1 has loaded it.
    let out = armbond(
        &[
            "mjcf",
            "--mujoco",
            "4.1",
            "--urdf-dir",
            repo("urdf").to_str().unwrap(),
        ],
        &dir,
    );
    assert!(out.status.success(), "{out:?}");
    assert!(dir.join("mjcf/picking_arm_harvest.xml").is_file());
    // `all` is verify's alone.
    let out = armbond(&["inverse", "--mujoco", "all"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("only verify runs every version"),
        "{stderr}"
    );
}

/// One row of `converge`: (dt, |dq|, order of q, |di|, order of i).
type Level = (f64, f64, Option<f64>, f64, Option<f64>);

/// `converge`'s rows.
fn converge_rows(stdout: &str) -> Vec<Level> {
    stdout
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let dt: f64 = f.first()?.parse().ok()?;
            (f.len() == 5).then(|| {
                (
                    dt,
                    f[1].parse().unwrap(),
                    f[2].parse().ok(),
                    f[3].parse().unwrap(),
                    f[4].parse().ok(),
                )
            })
        })
        .collect()
}

#[test]
fn mujocos_own_dcmotor_is_first_order_under_rk4_where_the_user_dynamics_motor_is_fourth() {
    let dir = temp_dir("versions-dcmotor");
    // The user-dynamics motor in 4.1: RK4's order 4.
    let out = armbond(&["converge", "--mujoco", "4.1"], &dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let rows = converge_rows(&stdout);
    assert_eq!(rows.len(), 4, "{stdout}");
    for r in &rows[1..] {
        let (q, i) = (r.2.unwrap(), r.4.unwrap());
        assert!((q - 4.0).abs() < 0.5 && (i - 4.0).abs() < 0.5, "{stdout}");
    }
    // MuJoCo's dcmotor, same integrator: order 1 at every halving.
    let out = armbond(&["converge", "--mujoco", "4.1", "--motor", "dcmotor"], &dir);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("RK4 with its dcmotor actuators"),
        "{stdout}"
    );
    let rows = converge_rows(&stdout);
    assert_eq!(rows.len(), 4, "{stdout}");
    assert_eq!(rows[0].0, 1e-4);
    for r in &rows[1..] {
        let (q, i) = (r.2.unwrap(), r.4.unwrap());
        assert!((q - 1.0).abs() < 0.05 && (i - 1.0).abs() < 0.05, "{stdout}");
    }
    // At the arm's step its error is seven orders above the matched one.
    assert!(rows[0].1 > 1e-7 && rows[0].3 > 1e-6, "{stdout}");
    // verify says so, signal by signal: the closed loop fails its matched
    // tolerance by the first-order error.
    let out = armbond(
        &[
            "verify",
            "--mujoco",
            "4.1",
            "--motor",
            "dcmotor",
            "--mode",
            "harvest",
            "--motion",
            "v",
            "--drive",
            "closed",
            "--no-rrd",
            "--no-plots",
            "--out",
            "run",
        ],
        &dir,
    );
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap())
            .unwrap();
    let case = &report["cases"][0];
    assert_eq!(case["pass"], false, "{case}");
    let q = case["signals"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["signal"] == "q.joint5")
        .unwrap();
    let dq = q["max_abs"].as_f64().unwrap();
    assert!(dq > 1e-8 && dq < 1e-4, "{q}");
    // Without 4.1 there is no dcmotor.
    for cmd in ["converge", "verify"] {
        let out = armbond(&[cmd, "--motor", "dcmotor"], &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains("give --mujoco 4.1 too"), "{stderr}");
    }
}

#[test]
fn bench_times_the_mujoco_it_is_given_and_says_which() {
    let dir = temp_dir("versions-bench");
    let report = quick_bench(&dir, &["--mujoco", "4.1"]);
    assert_eq!(report["mujoco"], "4.1.0", "{report}");
    assert!(
        report["steps"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["mujoco_us"].as_f64().unwrap() > 0.0)
    );
}

#[test]
fn a_step_after_the_harness_evaluation_is_mj_step_bit_for_bit_in_both_versions() {
    // The MuJoCo engine's step after its own evaluation (a forward pass at
    // the same state and controls) skips `mj_step`'s forward pass: the
    // checks, then `mj_Euler` or `mj_RungeKutta`; under armbond's linearly
    // implicit Euler, that scheme's own forward pass. Against an engine
    // that never evaluates (`mj_step`, or the scheme's whole step), 400
    // steps under changing commands must leave the same bits, under each
    // integrator, in both versions, on
    // robots whose forward pass solves constraints from a warm start
    // (joint limits, mimic equalities), with friction, and on the arm's DC
    // motors (activations).
    use armbond::harness::engine::{Engine, Sample};
    use armbond::robot::Integrator;
    let ctx = armbond::run::RunContext::default();
    let p = armbond::arm::params::ArmParams::builtin();
    let arm = armbond::arm::scenario(
        &p,
        &p,
        armbond::arm::params::LoadMode::Harvest,
        &Default::default(),
    )
    .unwrap();
    let mut scenarios = vec![arm];
    for name in ["limits", "mimic", "friction"] {
        for integrator in [Integrator::Rk4, Integrator::Euler] {
            let settings = UrdfSettings {
                integrator,
                ..UrdfSettings::default()
            };
            let path = repo(&format!("tests/robots/{name}.urdf"));
            // Matched mode refuses MuJoCo's Euler on a damped joint (it
            // takes damping implicitly): those robots run RK4 only.
            match Scenario::from_urdf(&path, None, &settings, &ctx) {
                Ok(s) => scenarios.push(s),
                Err(e) if integrator == Integrator::Euler => {
                    assert!(e.to_string().contains("damping"), "{name}: {e}")
                }
                Err(e) => panic!("{name}: {e}"),
            }
        }
    }
    let euler = scenarios
        .iter()
        .filter(|s| s.options().integrator == Integrator::Euler)
        .count();
    assert!(euler >= 1, "no robot under Euler");
    let mut checked = 0;
    for (s, implicit) in scenarios.iter().flat_map(|s| [(s, false), (s, true)]) {
        for v in [
            s.with_mujoco(Version::V2_2, false, &ctx).unwrap(),
            s.with_mujoco(Version::V4_1, false, &ctx).unwrap(),
        ] {
            let q0 = v.motions()[0].1.start();
            // Every joint's own dissipation taken implicitly, or MuJoCo's
            // own step.
            let engine = || {
                let e = v.mujoco_engine().unwrap();
                if implicit {
                    e.stepping_implicit(&(0..q0.len()).collect::<Vec<_>>())
                        .unwrap()
                } else {
                    e
                }
            };
            let (mut a, mut b) = (engine(), engine());
            a.reset(&q0).unwrap();
            b.reset(&q0).unwrap();
            let n = q0.len();
            let mut sample = Sample::default();
            for k in 0..400 {
                let u: Vec<f64> = (0..n)
                    .map(|j| 0.5 * (k as f64 * 0.05 + j as f64).sin())
                    .collect();
                a.evaluate_into(&u, &mut sample).unwrap();
                a.step(&u).unwrap();
                b.step(&u).unwrap();
            }
            assert_eq!(
                a.state(),
                b.state(),
                "{} ({:?}, implicit {implicit})",
                v.name(),
                v.options().integrator
            );
            // And MuJoCo's own step took the shortcut, not `mj_step` in its
            // place.
            if !implicit {
                let d = a.data();
                d.forward().unwrap();
                assert!(d.step_after_forward().unwrap(), "{}", v.name());
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 4 * scenarios.len());
}
