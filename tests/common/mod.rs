//! Helpers shared by the integration tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh, empty directory `armbond-<name>-<pid>` under the system's
/// temporary directory (the process id keeps test binaries apart).
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("armbond-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the armbond binary with `args` in `dir`.
pub fn armbond(args: &[&str], dir: &Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the armbond binary runs")
}

/// `armbond bench --quick --chains 2,3` and `extra` in `dir`, its JSON and
/// plot written there: the report, once the run is asserted to succeed.
pub fn quick_bench(dir: &Path, extra: &[&str]) -> serde_json::Value {
    let json = dir.join("bench.json");
    let png = dir.join("scaling.png");
    let mut args = vec!["bench", "--quick", "--chains", "2,3"];
    args.extend_from_slice(extra);
    args.extend([
        "--json",
        json.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
    ]);
    let out = armbond(&args, dir);
    assert!(out.status.success(), "{out:?}");
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// The bit patterns of `v`: what "the same bits" compares.
pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// A deterministic xorshift64* generator: repeatable poses, no dependency.
pub struct Rng(pub u64);

impl Rng {
    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-a, a).
    pub fn range(&mut self, a: f64) -> f64 {
        (self.next() * 2.0 - 1.0) * a
    }

    /// A pose of `robot`: inside the limits where a joint has them,
    /// within +-3 rad (m) elsewhere.
    pub fn pose(&mut self, robot: &armbond::robot::Robot) -> Vec<f64> {
        robot
            .joints
            .iter()
            .map(|j| match j.limits {
                Some((lo, hi)) => lo + (hi - lo) * self.next(),
                None => self.range(3.0),
            })
            .collect()
    }

    /// A random pose of `g`'s robot as its graph's state, every state
    /// nudged (the angles kept at the pose), and random inputs.
    pub fn point(&mut self, g: &armbond::robot::bondgraph::RobotGraph) -> (Vec<f64>, Vec<f64>) {
        let q = self.pose(&g.robot);
        let mut x = g.rest_state(&q);
        for v in x.iter_mut() {
            *v += self.range(0.5);
        }
        for (k, j) in g.joints.iter().enumerate() {
            x[j.angle_state] = q[k];
        }
        let u = (0..g.model.n_inputs()).map(|_| self.range(3.0)).collect();
        (x, u)
    }
}

/// Replaces the value of the first line starting with `key = { value = `
/// after the text `after` (a section header such as `[joint5]`).
pub fn set_value(text: &str, key: &str, after: &str, value: &str) -> String {
    let start = text.find(after).expect("section") + after.len();
    let at = start
        + text[start..]
            .find(&format!("\n{key} = {{ value = "))
            .expect("key")
        + 1;
    let v0 = at + key.len() + " = { value = ".len();
    let v1 = v0 + text[v0..].find(',').unwrap();
    format!("{}{value}{}", &text[..v0], &text[v1..])
}

/// A sink that keeps every message (with its level) and every compilation
/// a run reports, for tests that run a command in this process.
#[derive(Default)]
pub struct Capture {
    /// The messages, in order.
    pub messages: std::sync::Mutex<Vec<(armbond::run::Level, String)>>,
    /// What was compiled, in order.
    pub compiled: std::sync::Mutex<Vec<String>>,
}

impl armbond::run::Sink for Capture {
    fn message(&self, level: armbond::run::Level, text: &str) {
        self.messages.lock().unwrap().push((level, text.to_owned()));
    }
    fn compiled(&self, what: &str) {
        self.compiled.lock().unwrap().push(what.to_owned());
    }
}

impl Capture {
    /// Every message of these levels, one per line.
    pub fn text(&self, levels: &[armbond::run::Level]) -> String {
        self.messages
            .lock()
            .unwrap()
            .iter()
            .filter(|(l, _)| levels.contains(l))
            .map(|(_, t)| format!("{t}\n"))
            .collect()
    }

    /// What standard output would carry.
    pub fn stdout(&self) -> String {
        self.text(&[armbond::run::Level::Out])
    }

    /// What standard error would carry (without the `warning: ` and
    /// `note: ` prefixes the terminal adds).
    pub fn stderr(&self) -> String {
        use armbond::run::Level;
        self.text(&[Level::Info, Level::Warning, Level::Note, Level::Verbose])
    }
}

/// Runs `armbond ARGS` in this process (paths should be absolute: the
/// working directory is the test's), reporting to a new [`Capture`]: the
/// exit code and what was reported.
pub fn armbond_in_process(args: &[&str]) -> (u8, std::sync::Arc<Capture>) {
    let capture = std::sync::Arc::new(Capture::default());
    let argv = std::iter::once("armbond")
        .chain(args.iter().copied())
        .map(std::ffi::OsString::from)
        .collect();
    let code = armbond::cli::run(argv, capture.clone());
    (code, capture)
}

/// [`armbond_in_process`] with every argument that starts with `@` taken
/// as a path relative to `dir` (made absolute), as if run in `dir`.
pub fn in_dir(dir: &Path, args: &[&str]) -> (u8, std::sync::Arc<Capture>) {
    let owned: Vec<String> = args
        .iter()
        .map(|a| match a.strip_prefix('@') {
            Some(rel) => dir.join(rel).display().to_string(),
            None => (*a).to_owned(),
        })
        .collect();
    let refs: Vec<&str> = owned.iter().map(String::as_str).collect();
    armbond_in_process(&refs)
}

/// Where example-robot-data's robots are: `ARMBOND_ROBOTS_DIR`, or the
/// package's directory under this Python's site-packages (where
/// `scripts/setup.sh` installs it).
pub fn robots_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("ARMBOND_ROBOTS_DIR") {
        return d.into();
    }
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_paths()['purelib'])",
        ])
        .output()
        .expect("python3 runs");
    let purelib = String::from_utf8(out.stdout).unwrap();
    PathBuf::from(purelib.trim()).join("cmeel.prefix/share/example-robot-data/robots")
}

/// A published robot's file, `rel` under [`robots_dir`]; missing is a
/// failure that says how to install it.
pub fn published(rel: &str) -> PathBuf {
    let p = robots_dir().join(rel);
    assert!(
        p.is_file(),
        "{} is missing: run scripts/setup.sh (pip install --no-deps example-robot-data==6.0.0)",
        p.display()
    );
    p
}

/// Runs armbond with `args` in `dir` under a virtual-memory limit of `kb`
/// KiB (`ulimit -v`): a bound on what a command may take, asserted.
pub fn armbond_within(kb: u64, args: &[&str], dir: &std::path::Path) -> std::process::Output {
    std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kb}; exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_armbond"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}
