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

/// Every path under `dir`, relative, sorted (directories too).
fn tree(dir: &Path) -> Vec<String> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            out.push(p.strip_prefix(root).unwrap().display().to_string());
            if p.is_dir() && !p.is_symlink() {
                walk(root, &p, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[test]
fn a_failed_run_removes_only_the_directories_it_made() {
    // --log-hz 1e9 fails after the run directory is made.
    let failing: Vec<&str> = QUICK.iter().copied().chain(["--log-hz", "1e9"]).collect();
    // `--out a/b/c`, none of which existed: all three go (`a` stayed).
    let dir = temp_dir("run-fail-nested");
    let args: Vec<&str> = failing.iter().copied().chain(["--out", "a/b/c"]).collect();
    assert_eq!(armbond(&args, &dir).status.code(), Some(2));
    assert_eq!(tree(&dir), Vec::<String>::new());
    // Under a directory of the user's: only what the run made goes.
    std::fs::create_dir_all(dir.join("mine/empty")).unwrap();
    let args: Vec<&str> = failing
        .iter()
        .copied()
        .chain(["--out", "mine/x/y"])
        .collect();
    assert_eq!(armbond(&args, &dir).status.code(), Some(2));
    assert_eq!(tree(&dir), ["mine", "mine/empty"]);
    // `--out mine --force`, the user's directory with the user's empty
    // subdirectory: both stay (the subdirectory was removed, and `mine`
    // itself once it was empty).
    let args: Vec<&str> = failing
        .iter()
        .copied()
        .chain(["--out", "mine", "--force"])
        .collect();
    assert_eq!(armbond(&args, &dir).status.code(), Some(2));
    assert_eq!(tree(&dir), ["mine", "mine/empty"]);
    // A user-made empty --out directory stays too.
    std::fs::create_dir(dir.join("bare")).unwrap();
    let args: Vec<&str> = failing.iter().copied().chain(["--out", "bare"]).collect();
    assert_eq!(armbond(&args, &dir).status.code(), Some(2));
    assert_eq!(tree(&dir), ["bare", "mine", "mine/empty"]);
}

#[test]
fn results_latest_is_changed_only_when_it_is_armbonds_link() {
    let quiet: Vec<&str> = QUICK
        .iter()
        .copied()
        .filter(|a| *a != "--quiet")
        .chain(["--no-rrd", "--no-plots"])
        .collect();
    for (what, make) in [
        (
            "file",
            &(|p: &Path| std::fs::write(p, "my notes").unwrap()) as &dyn Fn(&Path),
        ),
        ("directory", &|p: &Path| std::fs::create_dir(p).unwrap()),
        ("symlink to elsewhere", &|p: &Path| {
            std::os::unix::fs::symlink("/tmp", p).unwrap()
        }),
    ] {
        let dir = temp_dir("latest-users");
        std::fs::create_dir(dir.join("results")).unwrap();
        let latest = dir.join("results/latest");
        make(&latest);
        let before = tree(&dir);
        let out = armbond(&quiet, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(
            stderr.contains("results/latest is not a link armbond made")
                && stderr.contains(&format!("(a {what})")),
            "{what}: {stderr}"
        );
        // Untouched: the same file, directory or target.
        match what {
            "file" => assert_eq!(std::fs::read_to_string(&latest).unwrap(), "my notes"),
            "directory" => assert!(latest.is_dir() && !latest.is_symlink()),
            _ => assert_eq!(std::fs::read_link(&latest).unwrap(), Path::new("/tmp")),
        }
        assert!(tree(&dir).len() > before.len());
    }
    // Armbond's own link is moved on, silently.
    let dir = temp_dir("latest-ours");
    assert!(armbond(&quiet, &dir).status.success());
    let first = std::fs::read_link(dir.join("results/latest")).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1100));
    let out = armbond(&quiet, &dir);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("latest"));
    let second = std::fs::read_link(dir.join("results/latest")).unwrap();
    assert_ne!(first, second);
}

#[test]
fn a_killed_run_leaves_nothing_the_next_run_trips_on() {
    // SIGKILL mid-run: no handler runs, so the staging directories, the
    // run directory (without run.json) and its owner marker stay. The next
    // run removes them, says so, and an --out directory the killed run made
    // is usable again without --force.
    let dir = temp_dir("run-killed");
    let args: Vec<&str> = [
        "verify",
        "--mode",
        "idle",
        "--no-plots",
        "--rrd-dir",
        "viz",
        "--out",
        "mine",
    ]
    .to_vec();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(&args)
        .current_dir(&dir)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Until a recording is staged (the first case has finished).
    let staged = || {
        std::fs::read_dir(dir.join("viz")).ok().is_some_and(|d| {
            d.flatten().any(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with(".armbond-staging.")
                    && std::fs::read_dir(e.path()).is_ok_and(|mut s| s.next().is_some())
            })
        })
    };
    let start = std::time::Instant::now();
    while !staged() && start.elapsed() < std::time::Duration::from_secs(120) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let left = tree(&dir);
    assert!(
        left.iter().any(|p| p.starts_with("viz/.armbond-staging.")),
        "{left:?}"
    );
    assert!(left.contains(&"mine/.armbond-run".to_owned()), "{left:?}");
    assert!(!left.contains(&"mine/run.json".to_owned()));
    // Without --force: the dead run's directory is not "already holds files".
    let again: Vec<&str> = [
        "verify",
        "--mode",
        "idle",
        "--motion",
        "v",
        "--drive",
        "closed",
        "--no-plots",
        "--rrd-dir",
        "viz",
        "--out",
        "mine",
    ]
    .to_vec();
    let out = armbond(&again, &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("removed mine: the unfinished run directory of process")
            && stderr.contains("the staging directory of process")
            && stderr.contains("which no longer runs"),
        "{stderr}"
    );
    let now = tree(&dir);
    assert!(!now.iter().any(|p| p.contains(".armbond")), "{now:?}");
    assert!(now.contains(&"mine/run.json".to_owned()));
}

#[test]
fn a_run_directory_in_use_by_a_live_run_is_refused() {
    // This test process stands in for the live run: its marker names us.
    let dir = temp_dir("run-live");
    std::fs::create_dir(dir.join("busy")).unwrap();
    let me = armbond::process::Owner::this();
    std::fs::write(
        dir.join("busy/.armbond-run"),
        format!("{} made\n", me.token()),
    )
    .unwrap();
    let args: Vec<&str> = QUICK
        .iter()
        .copied()
        .chain(["--no-rrd", "--no-plots", "--out", "busy", "--force"])
        .collect();
    let out = armbond(&args, &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "run directory busy is in use by armbond process {}",
            me.pid
        )),
        "{stderr}"
    );
    assert_eq!(tree(&dir), ["busy", "busy/.armbond-run"]);
}

#[test]
fn a_fifo_input_is_read_once_and_a_non_utf8_argument_is_kept_lossless() {
    use std::os::unix::ffi::OsStrExt as _;
    // `verify --urdf FIFO` blocked for ever (the file was opened again for
    // its SHA-256); a Latin-1 `--out` panicked after the whole run
    // (`std::env::args()` unwrapped), exit 101.
    let dir = temp_dir("fifo-latin1");
    let urdf = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("models/two_link_arm.urdf"),
    )
    .unwrap();
    let fifo = dir.join("arm.urdf");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let writer = {
        let (fifo, urdf) = (fifo.clone(), urdf.clone());
        std::thread::spawn(move || std::fs::write(fifo, urdf).unwrap())
    };
    let out_name = std::ffi::OsStr::from_bytes(b"caf\xe9");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args([
            "verify",
            "--urdf",
            "arm.urdf",
            "--no-rrd",
            "--no-plots",
            "--quiet",
            "--out",
        ])
        .arg(out_name)
        .current_dir(&dir)
        .output()
        .unwrap();
    writer.join().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let run = dir.join(out_name);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("run.json")).unwrap()).unwrap();
    // The hash is of the bytes the FIFO gave, read once.
    let inputs = manifest["provenance"]["inputs"].to_string();
    assert!(
        inputs.contains(&armbond::input::sha256_hex(urdf.as_bytes())),
        "{inputs}"
    );
    // The argument as the OS gave it: readable, and its bytes exact.
    let line = strings(&manifest["command_line"]);
    assert_eq!(line.last(), Some(&"caf\u{fffd}"));
    let k = (line.len() - 1).to_string();
    assert_eq!(manifest["command_line_bytes"][&k], "636166e9");
    assert_eq!(manifest["command_line_bytes"].as_object().unwrap().len(), 1);
}

#[test]
fn an_out_path_that_is_a_dangling_symlink_or_a_file_is_named_as_such() {
    // It was "File exists (os error 17)" and "Not a directory".
    let dir = temp_dir("out-odd");
    std::os::unix::fs::symlink(dir.join("nowhere/x"), dir.join("dang")).unwrap();
    std::fs::write(dir.join("file"), "mine").unwrap();
    for (name, said) in [
        ("dang", "run directory dang is a symlink to "),
        ("file", "run directory file is a file, not a directory"),
    ] {
        let args: Vec<&str> = QUICK
            .iter()
            .copied()
            .chain(["--no-rrd", "--no-plots", "--out", name])
            .collect();
        let out = armbond(&args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(said), "{stderr}");
    }
    assert_eq!(std::fs::read_to_string(dir.join("file")).unwrap(), "mine");
    assert!(!dir.join("nowhere").exists());
}

#[test]
fn a_dead_runs_directory_keeps_any_file_someone_put_there() {
    // Leftovers of a dead run (its marker, a staging directory with a
    // staged file, an output subdirectory) beside a file someone added
    // after it died. The process id is above Linux's largest (2^22), so no
    // such process runs.
    let dir = temp_dir("dead-with-notes");
    let d = dir.join("mine");
    std::fs::create_dir_all(d.join("rrd/.armbond-staging.4194305-1-0")).unwrap();
    std::fs::write(d.join("rrd/.armbond-staging.4194305-1-0/a.rrd"), "staged").unwrap();
    std::fs::create_dir_all(d.join(".armbond-staging.4194305-1-0")).unwrap();
    std::fs::write(d.join(".armbond-run"), "4194305-1 made\n").unwrap();
    std::fs::write(d.join("notes.txt"), "mine").unwrap();
    let args: Vec<&str> = QUICK
        .iter()
        .copied()
        .chain(["--no-rrd", "--no-plots", "--out", "mine", "--force"])
        .collect();
    let out = armbond(&args, &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let now = tree(&dir);
    assert!(!now.iter().any(|p| p.contains(".armbond")), "{now:?}");
    assert!(!now.contains(&"mine/rrd".to_owned()), "{now:?}");
    assert_eq!(
        std::fs::read_to_string(d.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(now.contains(&"mine/run.json".to_owned()));
}
