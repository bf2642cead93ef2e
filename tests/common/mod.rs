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
