//! `armbond verify`: the matched comparison passes on the real model, a
//! deliberately wrong bond graph (one inertia off by 1 %) fails and names the
//! signal and the time of divergence, and bad output paths or tolerance
//! files give clear errors without half-written reports.

use std::path::Path;
use std::process::Command;

use armbond::arm::motions::Motion;
use armbond::arm::params::{ArmParams, BUILTIN_TOML, LoadMode};
use armbond::harness::compare::{BUILTIN_TOLERANCES, Tolerances};
use armbond::harness::verify::{Case, Comparison, DriveKind, run_case};

mod common;
use common::{armbond, temp_dir};

fn case(drive: DriveKind) -> Case {
    Case {
        model: LoadMode::Harvest.name().to_owned(),
        motion: Motion::Both.name().to_owned(),
        drive,
        comparison: Comparison::Matched,
    }
}

fn scenario(trusted: &ArmParams, candidate: &ArmParams) -> armbond::harness::scenario::Scenario {
    armbond::arm::scenario(trusted, candidate, LoadMode::Harvest, &Default::default()).unwrap()
}

#[test]
fn matched_cases_pass_on_the_model() {
    let p = ArmParams::builtin();
    let tol = Tolerances::builtin();
    for drive in [DriveKind::Closed, DriveKind::Open] {
        let (r, _) = run_case(&scenario(&p, &p), &case(drive), &tol, &Default::default()).unwrap();
        assert!(
            r.pass,
            "{}",
            armbond::harness::verify::table(std::slice::from_ref(&r))
        );
        let q = r.signals.iter().find(|s| s.signal == "q.joint6").unwrap();
        assert!(q.max_abs < 1e-11, "{q:?}");
    }
}

#[test]
fn an_inertia_off_by_one_percent_fails_and_names_signal_and_time() {
    let trusted = ArmParams::builtin();
    let mut wrong = trusted.clone();
    wrong.rod6.inertia.iyy *= 1.01;
    let (r, _) = run_case(
        &scenario(&trusted, &wrong),
        &case(DriveKind::Closed),
        &Tolerances::builtin(),
        &Default::default(),
    )
    .unwrap();
    assert!(!r.pass);
    let failures = r.failures();
    let (signal, t) = failures
        .iter()
        .find(|(s, _)| s.starts_with('q'))
        .copied()
        .expect("an angle diverges");
    assert!(t > 0.0 && t < 12.0, "{signal} at {t}");
    // Nothing diverges before the motion starts moving the changed inertia.
    assert!(
        r.signals
            .iter()
            .all(|s| s.first_exceeded.is_none_or(|t| t > 0.0))
    );
}

#[test]
fn cli_exits_one_on_a_wrong_model_and_reports_the_divergence() {
    let dir = temp_dir("wrong");
    let wrong = BUILTIN_TOML.replacen(
        r#"iyy = { value = 0.1194, unit = "kg m^2""#,
        r#"iyy = { value = 0.120594, unit = "kg m^2""#,
        1,
    );
    std::fs::write(dir.join("wrong.toml"), wrong).unwrap();
    let out = armbond(
        &[
            "verify",
            "--bondgraph-params",
            "wrong.toml",
            "--mode",
            "harvest",
            "--motion",
            "both",
            "--drive",
            "closed",
            "--no-rrd",
            "--no-plots",
            "--json",
            "report.json",
        ],
        &dir,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("FAIL harvest-both-closed-matched: q"),
        "{stdout}"
    );
    assert!(
        stdout.contains("first exceeds its tolerance") && stdout.contains("at t = "),
        "{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["pass"], false);
    assert_eq!(report["cases"][0]["name"], "harvest-both-closed-matched");
}

#[test]
fn cli_rejects_an_unwritable_report_path_before_running() {
    let dir = temp_dir("unwritable");
    std::fs::write(dir.join("file"), "x").unwrap();
    let out = armbond(
        &[
            "verify",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--no-rrd",
            "--no-plots",
            "--json",
            "file/report.json",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--json") && stderr.contains("is not a directory"),
        "{stderr}"
    );
    assert!(!dir.join("file/report.json").exists());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers, ["file"], "nothing else written");
}

#[test]
fn tolerance_file_needs_every_signal_with_a_reason() {
    let bad = BUILTIN_TOLERANCES.replacen("q = { abs = 1e-9", "q = { abs = -1e-9", 1);
    let e = Tolerances::from_toml_str(&bad, Path::new("t.toml")).unwrap_err();
    assert!(
        e.to_string().contains("[matched].q") && e.to_string().contains("positive"),
        "{e}"
    );
    let missing: String = BUILTIN_TOLERANCES
        .lines()
        .filter(|l| !l.starts_with("tau ="))
        .collect::<Vec<_>>()
        .join("\n");
    let e = Tolerances::from_toml_str(&missing, Path::new("t.toml")).unwrap_err();
    assert!(e.to_string().contains("`tau`"), "{e}");
}

#[test]
fn the_verify_json_is_the_same_bit_for_bit_across_runs_and_thread_counts() {
    // Repeatability: a report that changed between runs, or with the
    // number of threads, could not be compared against an earlier one.
    let dir = temp_dir("repeat");
    let run = |threads: &str, out: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args([
                "verify",
                "--mode",
                "idle",
                "--motion",
                "both",
                "--no-rrd",
                "--no-plots",
                "--json",
                out,
            ])
            .env("RAYON_NUM_THREADS", threads)
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(dir.join(out)).unwrap()
    };
    let a = run("1", "a.json");
    let b = run("1", "b.json");
    let c = run("2", "c.json");
    assert!(a.len() > 1000);
    assert!(a == b, "two runs on one thread differ");
    assert!(a == c, "one thread and two differ");
}

#[test]
fn the_verify_json_names_its_inputs_with_their_sha256_and_the_versions() {
    // The JSON said nothing of which parameter file, tolerances, armbond
    // or MuJoCo made it: an edited file gave a report indistinguishable
    // from the baseline's.
    let dir = temp_dir("provenance");
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    std::fs::write(dir.join("a.toml"), &text).unwrap();
    std::fs::write(
        dir.join("b.toml"),
        text.replacen("value = 1.05,", "value = 1.5,", 1),
    )
    .unwrap();
    let run = |params: &str| -> serde_json::Value {
        let o = Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args([
                "verify",
                "--mode",
                "idle",
                "--motion",
                "v",
                "--drive",
                "closed",
                "--no-rrd",
                "--no-plots",
                "--json",
                "-",
                "--params",
                params,
            ])
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (a, b) = (run("a.toml"), run("b.toml"));
    let inputs = |r: &serde_json::Value| r["provenance"]["inputs"].as_array().unwrap().clone();
    let ia = inputs(&a);
    assert_eq!(ia[0]["role"], "parameters");
    assert_eq!(ia[0]["path"], "a.toml");
    // sha256sum of the file's bytes.
    let expected = armbond::run::provenance::sha256_hex(text.as_bytes());
    assert_eq!(ia[0]["sha256"], expected.as_str());
    assert_eq!(expected.len(), 64);
    assert_ne!(inputs(&b)[0]["sha256"], ia[0]["sha256"]);
    assert_eq!(ia[1]["role"], "tolerances");
    assert_eq!(ia[1]["path"], "built-in tolerances.toml");
    assert_eq!(a["provenance"]["mujoco"], "2.2.2");
    assert_eq!(a["provenance"]["armbond"], env!("CARGO_PKG_VERSION"));
}

#[test]
fn sha256_of_known_text() {
    // FIPS 180-2's "abc" example.
    assert_eq!(
        armbond::run::provenance::sha256_hex(b"abc"),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
}

#[test]
fn the_schedule_takes_every_case_once_each_motions_first_case_well_before_its_others() {
    use armbond::harness::verify::{SCHEDULE_LAG, matrix, schedule};
    let p = ArmParams::builtin();
    let scenarios: Vec<_> = [LoadMode::Idle, LoadMode::Unload, LoadMode::Harvest]
        .into_iter()
        .map(|m| armbond::arm::scenario(&p, &p, m, &Default::default()).unwrap())
        .collect();
    let cases: Vec<(usize, Case)> = scenarios
        .iter()
        .enumerate()
        .flat_map(|(k, s)| {
            matrix(s, &[Comparison::Matched, Comparison::Reference])
                .into_iter()
                .map(move |c| (k, c))
        })
        .collect();
    let steps = |i: usize| {
        let (k, c) = &cases[i];
        scenarios[*k].steps(scenarios[*k].motion(&c.motion).unwrap())
    };
    for threads in [1, 2, 3] {
        let order = schedule(&scenarios, &cases, threads);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(
            seen,
            (0..cases.len()).collect::<Vec<_>>(),
            "every case once"
        );
        // Each motion's first case in `cases`, in the order taken.
        let motion = |i: usize| (cases[i].0, cases[i].1.motion.clone());
        let firsts: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&i| (0..i).all(|j| motion(j) != motion(i)))
            .collect();
        assert_eq!(firsts.len(), 9, "three motions of three load modes");
        assert!(
            firsts.windows(2).all(|w| steps(w[0]) >= steps(w[1])),
            "longest motions first"
        );
        let at = |i: usize| order.iter().position(|&j| j == i).unwrap();
        for (g, &first) in firsts.iter().enumerate() {
            // Its other cases come after the first case of the motion
            // SCHEDULE_LAG x threads motions later (or the last motion's).
            let after = firsts[(g + SCHEDULE_LAG * threads).min(firsts.len() - 1)];
            for i in (0..cases.len()).filter(|&i| i != first && motion(i) == motion(first)) {
                assert!(
                    at(i) > at(after),
                    "{threads} threads: case {} taken at {} before the first case of motion {} ({})",
                    cases[i].1,
                    at(i),
                    g + SCHEDULE_LAG * threads,
                    at(after)
                );
            }
        }
    }
}
