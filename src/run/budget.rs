//! Work budgets, in one place: how many steps one run may take, how many
//! values one recording may hold, how many points a sweep and how many
//! halvings a convergence study may have. A request above a budget is
//! refused before any work with an [`Exceeded`] that gives the numbers; one
//! scale (the command line's `--budget-scale`) multiplies every budget, and
//! it travels in the run context, not in a global.
//!
//! The budgets are sized to this machine (2 cores): each is about ten
//! minutes of work or about 100 MB of output.

/// Steps one run may take at scale 1: 1e8 (10^4 s at 0.1 ms), about ten
/// minutes of the bond graph here; enough memory for its samples only at
/// the logging intervals the commands use.
pub const STEPS_PER_RUN: f64 = 1e8;

/// Values one recording may hold at scale 1 (about 100 MB of .rrd).
pub const RECORDED_VALUES: f64 = 1e7;

/// Points per axis of a sweep at scale 1 (each point is a 12 s run of the
/// arm: 4 axes of 1000 points are about an hour on 2 cores).
pub const SWEEP_POINTS: f64 = 1000.0;

/// Halvings of a convergence study at scale 1: the finest level runs 2^8 =
/// 256 times the steps of the first. A scale `F` allows `log2 F` more.
pub const CONVERGENCE_LEVELS: usize = 8;

/// The budgets of one run: the constants above times one scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    scale: f64,
}

impl Default for Budget {
    fn default() -> Self {
        Budget { scale: 1.0 }
    }
}

/// A scale that is not a positive finite number.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the budget scale must be a positive number, got {0}")]
pub struct BadScale(pub f64);

/// What a budget limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Integration steps of one run.
    Steps,
    /// Values one recording or series holds.
    RecordedValues,
    /// Points per axis of a sweep.
    SweepPoints,
    /// Halvings of a convergence study.
    ConvergenceLevels,
}

/// A request above a budget: what was asked, what is allowed and at which
/// scale, and what the request was (e.g. "a 12 s motion at a 1e-12 s
/// step"). The command line adds how to raise the scale.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct Exceeded {
    /// What is limited.
    pub kind: Kind,
    /// The request, in words.
    pub request: String,
    /// How much it asks for.
    pub requested: f64,
    /// The most allowed at this scale.
    pub allowed: f64,
    /// The scale.
    pub scale: f64,
}

impl std::fmt::Display for Exceeded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (request, n, most, scale) = (&self.request, self.requested, self.allowed, self.scale);
        match self.kind {
            Kind::Steps => write!(
                f,
                "{request} is {n:.3e} steps, above the budget of {most:e} steps per run (budget scale {scale})"
            ),
            Kind::RecordedValues => write!(
                f,
                "{request} would record {n:.2e} values, above the budget of {most:e} (budget scale {scale})"
            ),
            Kind::SweepPoints => write!(
                f,
                "{request} is {n} points per axis, above the budget of {most} (budget scale {scale})"
            ),
            Kind::ConvergenceLevels => {
                write!(f, "{request}: at most {most} (budget scale {scale})")
            }
        }
    }
}

impl Budget {
    /// Every budget times `scale`: positive and finite, or an error.
    pub fn scaled(scale: f64) -> Result<Budget, BadScale> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(BadScale(scale));
        }
        Ok(Budget { scale })
    }

    /// The scale of every budget.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Steps one run may take.
    pub fn steps_per_run(&self) -> f64 {
        STEPS_PER_RUN * self.scale
    }

    /// Values one recording may hold.
    pub fn recorded_values(&self) -> f64 {
        RECORDED_VALUES * self.scale
    }

    /// Points per axis of a sweep.
    pub fn sweep_points(&self) -> usize {
        (SWEEP_POINTS * self.scale).floor().min(usize::MAX as f64) as usize
    }

    /// Halvings of a convergence study.
    pub fn convergence_levels(&self) -> usize {
        let extra = self.scale.log2().floor();
        (CONVERGENCE_LEVELS as f64 + extra).clamp(0.0, 62.0) as usize
    }

    /// The most of `kind` at this scale.
    pub fn allowed(&self, kind: Kind) -> f64 {
        match kind {
            Kind::Steps => self.steps_per_run(),
            Kind::RecordedValues => self.recorded_values(),
            Kind::SweepPoints => self.sweep_points() as f64,
            Kind::ConvergenceLevels => self.convergence_levels() as f64,
        }
    }

    /// `Ok` when `requested` (a number, or NaN or infinity for a request
    /// that cannot be counted) is within the budget of `kind`; else the
    /// [`Exceeded`] describing `request`.
    pub fn check(
        &self,
        kind: Kind,
        requested: f64,
        request: impl FnOnce() -> String,
    ) -> Result<(), Exceeded> {
        let allowed = self.allowed(kind);
        if requested.is_finite() && requested <= allowed {
            return Ok(());
        }
        Err(Exceeded {
            kind,
            request: request(),
            requested,
            allowed,
            scale: self.scale,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scale_moves_every_budget() {
        let b = Budget::scaled(2.0).unwrap();
        assert_eq!(b.steps_per_run(), 2e8);
        assert_eq!(b.recorded_values(), 2e7);
        assert_eq!(b.sweep_points(), 2000);
        assert_eq!(b.convergence_levels(), 9);
        let small = Budget::scaled(0.25).unwrap();
        assert_eq!(small.convergence_levels(), 6);
        assert!(Budget::scaled(0.0).is_err() && Budget::scaled(f64::NAN).is_err());
    }

    #[test]
    fn a_check_at_the_budget_passes_and_one_above_it_is_refused() {
        let b = Budget::default();
        assert!(b.check(Kind::Steps, STEPS_PER_RUN, String::new).is_ok());
        let e = b
            .check(Kind::Steps, STEPS_PER_RUN * 1.01, || "a long motion".into())
            .unwrap_err();
        assert_eq!(e.allowed, STEPS_PER_RUN);
        assert_eq!(
            e.to_string(),
            "a long motion is 1.010e8 steps, above the budget of 1e8 steps per run (budget scale 1)"
        );
        assert!(b.check(Kind::Steps, f64::NAN, String::new).is_err());
    }
}
