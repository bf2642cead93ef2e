//! Work budgets, in one place: how many steps one run may take, how many
//! values one recording may hold, how many points a sweep and how many
//! halvings a convergence study may have. A request above a budget is
//! refused before any work, with the numbers; `--budget-scale F` (the one
//! override, for every command) multiplies every budget by `F`.
//!
//! The budgets are sized to this machine (2 cores): each is about ten
//! minutes of work or about 100 MB of output.

use std::sync::atomic::{AtomicU64, Ordering};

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

/// The scale, as the bits of an f64 (1.0 until set).
static SCALE: AtomicU64 = AtomicU64::new(0x3FF0_0000_0000_0000);

/// Sets the scale of every budget for this process (the CLI's
/// `--budget-scale`): positive and finite, or an error.
pub fn set_scale(scale: f64) -> Result<(), String> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(format!(
            "--budget-scale must be a positive number, got {scale}"
        ));
    }
    SCALE.store(scale.to_bits(), Ordering::Relaxed);
    Ok(())
}

/// The scale of every budget.
pub fn scale() -> f64 {
    f64::from_bits(SCALE.load(Ordering::Relaxed))
}

/// Steps one run may take.
pub fn steps_per_run() -> f64 {
    STEPS_PER_RUN * scale()
}

/// Values one recording may hold.
pub fn recorded_values() -> f64 {
    RECORDED_VALUES * scale()
}

/// Points per axis of a sweep.
pub fn sweep_points() -> usize {
    (SWEEP_POINTS * scale()).floor().min(usize::MAX as f64) as usize
}

/// Halvings of a convergence study.
pub fn convergence_levels() -> usize {
    let extra = scale().log2().floor();
    (CONVERGENCE_LEVELS as f64 + extra).clamp(0.0, 62.0) as usize
}

/// What to say after a refusal: how to raise the budget.
pub fn how_to_raise() -> String {
    format!("budget scale {}; pass --budget-scale to raise it", scale())
}
