//! One directory per run: results never overwrite an earlier run's, each
//! run says in `run.json` what made it, and a run that fails leaves no
//! directory behind.

mod common;

use std::path::Path;

use armbond::run::run_dir::utc_from_unix;
use common::{armbond, temp_dir};

const QUICK: [&str; 8] = [
    "verify", "--mode", "idle", "--motion", "v", "--drive", "closed", "--quiet",
];

fn run_dirs(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir.join("results")) else {
        return Vec::new();
    };
    let mut v: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("verify-"))
        .collect();
    v.sort();
    v
}

/// A JSON array of strings.
fn strings(v: &serde_json::Value) -> Vec<&str> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect()
}

#[test]
fn two_runs_write_two_directories_each_with_its_run_json_and_latest_names_the_second() {
    let dir = temp_dir("run-dirs");
    let first = armbond(&QUICK, &dir);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let dirs = run_dirs(&dir);
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    let one = dir.join("results").join(&dirs[0]);
    for f in [
        "report.json",
        "run.json",
        "rrd/idle-v-closed-matched.rrd",
        "plots/idle-v-closed-matched.png",
    ] {
        assert!(one.join(f).is_file(), "{f} in {}", one.display());
    }
    let report_before = std::fs::read(one.join("report.json")).unwrap();
    let second = armbond(&QUICK, &dir);
    assert!(second.status.success());
    let dirs = run_dirs(&dir);
    assert_eq!(
        dirs.len(),
        2,
        "the second run wrote over the first: {dirs:?}"
    );
    // The first run's report is as it was.
    assert_eq!(
        std::fs::read(one.join("report.json")).unwrap(),
        report_before
    );
    let latest = std::fs::read_link(dir.join("results/latest")).unwrap();
    assert_eq!(latest, Path::new(&dirs[1]));
    assert!(
        String::from_utf8_lossy(&second.stdout)
            .contains(&format!("run directory results/{}", dirs[1]))
    );

    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("results/latest/run.json")).unwrap())
            .unwrap();
    let args = strings(&manifest["command_line"]);
    assert_eq!(&args[1..], QUICK);
    let rev = manifest["git_revision"].as_str().unwrap();
    assert!(rev == "unknown" || rev.len() >= 40, "{rev}");
    assert_eq!(manifest["provenance"]["mujoco"], "2.2.2");
    let inputs = manifest["provenance"]["inputs"].as_array().unwrap();
    assert!(
        inputs
            .iter()
            .any(|i| i["role"] == "parameters" && i["sha256"].as_str().unwrap().len() == 64)
    );
    assert!(manifest["tolerances"]["matched"]["q"]["abs"].is_number());
    assert!(manifest["machine"]["threads"].as_u64().unwrap() >= 1);
    assert!(!manifest["machine"]["arch"].as_str().unwrap().is_empty());
    assert_eq!(manifest["pass"], true);
    let outputs = strings(&manifest["outputs"]);
    for f in [
        "report.json",
        "run.json",
        "rrd/idle-v-closed-matched.rrd",
        "plots/idle-v-closed-matched.png",
    ] {
        assert!(outputs.contains(&f), "{f} not in {outputs:?}");
    }
    assert!(manifest["started"].as_str().unwrap().ends_with('Z'));
}

#[test]
fn an_out_directory_with_files_is_refused_unless_forced() {
    let dir = temp_dir("run-out");
    let args: Vec<&str> = QUICK
        .iter()
        .copied()
        .chain(["--no-rrd", "--no-plots", "--out", "mine"])
        .collect();
    assert!(armbond(&args, &dir).status.success());
    let report = std::fs::read(dir.join("mine/report.json")).unwrap();
    let again = armbond(&args, &dir);
    assert_eq!(again.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        stderr.contains("run directory mine already holds files") && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(dir.join("mine/report.json")).unwrap(), report);
    let forced: Vec<&str> = args.iter().copied().chain(["--force"]).collect();
    assert!(armbond(&forced, &dir).status.success());
    // An --out directory is not a default run directory: latest stays unset.
    assert!(!dir.join("results/latest").exists());
}

#[test]
fn a_run_that_fails_leaves_no_run_directory() {
    let dir = temp_dir("run-fail");
    let args: Vec<&str> = QUICK.iter().copied().chain(["--log-hz", "1e9"]).collect();
    let out = armbond(&args, &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(run_dirs(&dir).is_empty(), "{:?}", run_dirs(&dir));
    // Nor the results/ directory it made for it.
    assert!(!dir.join("results").exists());
}

#[test]
fn utc_times_follow_the_gregorian_calendar() {
    assert_eq!(utc_from_unix(0), "1970-01-01T00:00:00Z");
    assert_eq!(utc_from_unix(951_827_696), "2000-02-29T12:34:56Z");
    assert_eq!(utc_from_unix(1_797_240_605), "2026-12-14T09:30:05Z");
    assert_eq!(utc_from_unix(4_107_542_400), "2100-03-01T00:00:00Z");
}
