//! Feedback on long work: on a terminal, a progress bar on standard error
//! counts the engine runs, the simulated seconds and the rate; when
//! standard error is not a terminal (a pipe, a log, CI) nothing of it is
//! printed.

mod common;

use common::{armbond, temp_dir};

#[test]
fn a_sweep_shows_runs_and_simulated_time_on_a_terminal_and_nothing_in_a_pipe() {
    let dir = temp_dir("progress");
    let args = [
        "sweep", "--points", "2", "--csv", "s.csv", "--png", "s.png", "--quiet",
    ];
    // Piped: the summary table only.
    let out = armbond(&args, &dir);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("simulated"),
        "progress in a pipe: {stderr}"
    );
    // On a terminal (util-linux `script` gives the command a pseudo-terminal).
    let command = std::iter::once(env!("CARGO_BIN_EXE_armbond").to_owned())
        .chain(args.iter().map(|a| a.to_string()))
        .collect::<Vec<_>>()
        .join(" ");
    let out = std::process::Command::new("script")
        .args(["-qec", &command, "/dev/null"])
        .current_dir(&dir)
        .output()
        .expect("script (util-linux) runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let screen = String::from_utf8_lossy(&out.stdout);
    // 4 axes x 2 points, each a 12 s run of the bond graph.
    assert!(
        screen.contains("sweep: points [")
            && screen.contains(" runs, ")
            && screen.contains(" s simulated, ")
            && screen.contains("x real time"),
        "{screen}"
    );
}

/// Counts what the harness reports.
#[derive(Default)]
struct Tally(std::sync::Mutex<(u64, f64)>);

impl armbond::run::progress::Sink for Tally {
    fn advance(&self, simulated: f64) {
        self.0.lock().unwrap().1 += simulated;
    }
    fn run_done(&self) {
        self.0.lock().unwrap().0 += 1;
    }
}

#[test]
fn every_run_reports_its_simulated_time_once_and_its_end() {
    use armbond::arm::motions::Motion;
    use armbond::arm::params::{ArmParams, LoadMode};
    use armbond::harness::engine;
    use armbond::harness::mujoco_engine::MujocoEngine;
    use std::sync::Arc;
    let p = ArmParams::builtin();
    let sc = armbond::arm::scenario(&p, &p, LoadMode::Idle, &Default::default()).unwrap();
    let model = sc.mujoco_model();
    let traj = Motion::V.trajectory(&p);
    let tally = Arc::new(Tally::default());
    let ctx = armbond::run::RunContext::new(tally.clone());
    // 12 s at 1e-4 s: 120 000 steps, reported in 1000-step pieces.
    let mut mj = MujocoEngine::new(model, sc.trusted()).unwrap();
    engine::run(&mut mj, &traj, sc.controller(), 100, &ctx).unwrap();
    let (runs, simulated) = *tally.0.lock().unwrap();
    assert_eq!(runs, 1);
    assert!((simulated - 12.0).abs() < 1e-9, "{simulated} s");
}

#[test]
fn paper_writes_its_report_to_files_and_prints_a_summary_and_the_paths() {
    // It printed the whole Markdown report to standard output.
    let dir = temp_dir("paper-summary");
    let out = armbond(&["paper", "--sensitivity", "0", "--quiet"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let md = std::fs::read_to_string(dir.join("results/latest/paper.md")).unwrap();
    assert!(md.contains("## Table 5 recomputed"));
    assert!(!stdout.contains("## Table"), "{stdout}");
    assert!(stdout.lines().count() <= 8, "{stdout}");
    assert!(
        stdout.contains("Table 5: ")
            && stdout.contains("agree to")
            && stdout.contains("wrote results/paper-")
            && stdout.contains("/paper.md, results/paper-")
            && stdout.contains("/paper.json; run directory results/paper-"),
        "{stdout}"
    );
}

#[test]
fn a_dash_is_standard_output_for_text_reports_and_refused_for_other_files() {
    let dir = temp_dir("dash");
    // The sweep's CSV alone on standard output, its table on standard error.
    let out = armbond(&["sweep", "--points", "2", "--csv", "-", "--quiet"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with("parameter,"), "{stdout}");
    assert_eq!(stdout.lines().count(), 1 + 4 * 2);
    // The paper's JSON alone on standard output.
    let out = armbond(
        &["paper", "--sensitivity", "0", "--json", "-", "--quiet"],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON alone");
    assert!(json["table6"].is_array());
    assert!(String::from_utf8_lossy(&out.stderr).contains("run directory"));
    // A PNG or a directory cannot go to standard output.
    for args in [
        &["sweep", "--points", "2", "--png", "-"][..],
        &[
            "verify",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--plots-dir",
            "-",
        ][..],
    ] {
        let out = armbond(args, &dir);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr)
                .contains("`-` (standard output) is taken only for text reports"),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert!(!dir.join("-").exists(), "a file named -");
}

#[test]
fn a_run_logged_to_a_pipe_says_each_case_as_it_finishes() {
    // With standard error a pipe (CI, nohup, a scheduler's log), no bar
    // shows; a long run printed nothing for minutes. Each case now gets a
    // line: its name, its verdict and its time.
    let dir = common::temp_dir("case-lines");
    let out = common::armbond(
        &[
            "verify",
            "--mode",
            "idle",
            "--no-rrd",
            "--no-plots",
            "--out",
            "run",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("case ")).collect();
    // Idle mode: joint V, joint VI and both, closed and open loop.
    assert_eq!(lines.len(), 6, "{stderr}");
    for l in &lines {
        let (_, rest) = l.split_once(": ").unwrap();
        assert!(
            (rest.starts_with("pass in ") || rest.starts_with("pass~ in ")) && rest.ends_with(" s"),
            "{l}"
        );
    }
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("case idle-v-closed-matched: pass in ")),
        "{stderr}"
    );
    // --quiet keeps them out.
    let out = common::armbond(
        &[
            "verify",
            "--mode",
            "idle",
            "--motion",
            "v",
            "--no-rrd",
            "--no-plots",
            "--quiet",
            "--out",
            "q",
        ],
        &dir,
    );
    assert!(!String::from_utf8_lossy(&out.stderr).contains("case "));
}
