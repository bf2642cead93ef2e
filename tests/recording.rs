//! A verification recording read back with rerun's own reader (rerun-sdk
//! 0.36.3, installed by scripts/setup.sh): it opens on a blueprint with,
//! per signal, both engines overlaid and the log10 magnitude of their
//! difference under the tolerance's, a 3D view of both robots told apart
//! over a floor grid, and the verdict as text.

use std::path::Path;
use std::process::Command;

fn check(file: &Path) -> std::process::Output {
    Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check_recording.py"))
        .arg(file)
        .output()
        .expect("python3 runs (scripts/setup.sh installs rerun-sdk)")
}

/// `armbond verify` on one closed-loop case, recordings at 10 Hz into `dir`.
fn verify(dir: &Path, mode: &str, motion: &str, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args([
            "verify", "--mode", mode, "--motion", motion, "--drive", "closed",
        ])
        .args(["--log-hz", "10", "--no-plots"])
        .args(extra)
        .arg("--rrd-dir")
        .arg(dir)
        .arg("--json")
        .arg(dir.join("report.json"))
        .output()
        .unwrap()
}

#[test]
fn a_recording_opens_on_a_blueprint_with_both_engines_overlaid_and_the_difference_under_its_tolerance()
 {
    let dir = std::env::temp_dir().join(format!("armbond-rrd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = verify(&dir, "idle", "v", &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rrd = dir.join("idle-v-closed-matched.rrd");
    let out = check(&rrd);
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The check can fail: without the verdict it says so.
    let stripped = dir.join("stripped.rrd");
    let out = Command::new("python3")
        .args(["-m", "rerun", "rrd", "filter", "--drop-entity", "/verdict"])
        .arg(&rrd)
        .arg("-o")
        .arg(&stripped)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = check(&stripped);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("/verdict has no verdict"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_case_recording_marks_the_first_breach_of_each_failing_signal() {
    // Rod 6's Iyy 1 % off in the bond graph only: the case fails.
    let dir = std::env::temp_dir().join(format!("armbond-rrd-fail-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    let wrong = text.replacen("iyy = { value = 0.1194,", "iyy = { value = 0.120594,", 1);
    assert_ne!(wrong, text, "the parameter file still has rod 6's Iyy");
    std::fs::write(dir.join("wrong.toml"), wrong).unwrap();
    let wrong = dir.join("wrong.toml");
    let out = verify(
        &dir,
        "harvest",
        "both",
        &["--bondgraph-params", wrong.to_str().unwrap()],
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = check(&dir.join("harvest-both-closed-matched.rrd"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("FAIL, breaches marked: /breach/"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn compare(a: &Path, b: &Path) -> (bool, String) {
    let out = Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/compare_recordings.py"))
        .args([a, b])
        .output()
        .expect("python3 runs (scripts/setup.sh installs rerun-sdk)");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn recordings_hold_the_same_content_across_runs_and_thread_counts() {
    // The JSON was bit-identical; the recordings were not checked. Rerun
    // stamps row ids and the start time from the clock, so the files differ
    // byte for byte; what they hold (every series value, the blueprint's
    // views) must not.
    let root = std::env::temp_dir().join(format!("armbond-rrd-repeat-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = |sub: &str, threads: &str, extra: &[&str]| {
        let dir = root.join(sub);
        std::fs::create_dir_all(&dir).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_armbond"))
            .env("RAYON_NUM_THREADS", threads)
            .args(["verify", "--mode", "harvest", "--motion", "both"])
            .args(["--log-hz", "10", "--no-plots", "--rrd-dir"])
            .arg(&dir)
            .args(extra)
            .output()
            .unwrap();
        (dir, out.status.code())
    };
    let (one, code) = run("one", "1", &[]);
    assert_eq!(code, Some(0));
    let (two, code) = run("two", "2", &[]);
    assert_eq!(code, Some(0));
    for case in [
        "harvest-both-closed-matched.rrd",
        "harvest-both-open-matched.rrd",
    ] {
        let (same, said) = compare(&one.join(case), &two.join(case));
        assert!(same && said.contains("same content"), "{case}: {said}");
    }
    // The comparison can fail: rod 6's Iyy 1 % off in the bond graph.
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    let wrong = root.join("wrong.toml");
    std::fs::write(
        &wrong,
        text.replacen("iyy = { value = 0.1194,", "iyy = { value = 0.120594,", 1),
    )
    .unwrap();
    let (off, code) = run("off", "2", &["--bondgraph-params", wrong.to_str().unwrap()]);
    assert_eq!(code, Some(1));
    let case = "harvest-both-closed-matched.rrd";
    let (same, said) = compare(&one.join(case), &off.join(case));
    assert!(!same && said.contains("differ"), "{said}");
    let _ = std::fs::remove_dir_all(&root);
}
