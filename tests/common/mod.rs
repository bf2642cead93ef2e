//! Helpers shared by the integration tests.

#![allow(dead_code)]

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
