//! Is a fixed time step stable for this model? Answered before a run, from
//! the scheme itself rather than from a textbook region: the Jacobian of one
//! step of the integrator, `Phi_h`, is formed by central differences about a
//! state, and its spectral radius (how much one step amplifies a small
//! departure) is compared with the most the exact flow can amplify one in
//! time `h`, the spectral radius of `exp(h A)` (at least 1), `A` the Jacobian of the
//! rates. This covers RK4 and the semi-implicit Euler alike (whose regions
//! differ: an electromechanical current-speed mode is updated explicitly, a
//! position-velocity oscillator symplectically) and any graph, and for a
//! linear model it is exact; for a nonlinear one it holds at that state.
//!
//! When a step is unstable, the largest stable step is found by bisection,
//! so the error can name the limit and suggest a step.

use nalgebra::DMatrix;

use super::integrate::{IntegrateError, Integrator, OdeSystem};
use super::simulate::System;

/// Relative excess of the step's amplification over the exact flow's that
/// counts as unstable.
///
/// It cannot be round-off small: away from an equilibrium (a robot at rest
/// under gravity with zero commands starts to fall) the one-step map
/// differs from the linearised flow at the state by `O(h^2)` terms of the
/// motion within the step; on the UR5 at 1 ms that excess is 3.5e-5 with
/// no instability anywhere near. Past a stability limit the amplification
/// rises from 1 with slope `s` in `h / limit`, so the limit found lies
/// above the true one by about `tol / s`: 2.4e-4 of it for RK4 on a real
/// mode (`s` = 1.5 x 2.785), 1.4e-4 on an oscillator, 5e-4 for explicit
/// Euler on a real mode (`s` = 2), and less than 1e-6 for the symplectic
/// Euler on an oscillator, where the eigenvalues split. A step that close to
/// its limit grows at most 1e-3 per step, and the run's own divergence
/// check still stops it.
pub const GROWTH_TOLERANCE: f64 = 1e-3;

/// What one fixed step does to small departures from a state.
#[derive(Debug, Clone, PartialEq)]
pub struct StepStability {
    /// The step, s.
    pub h: f64,
    /// Spectral radius of the one-step map's Jacobian (infinite if the step
    /// gave a non-finite state).
    pub amplification: f64,
    /// The most the exact flow amplifies a departure in time `h`.
    pub allowed: f64,
    /// Magnitude of the fastest mode of the rates' Jacobian, 1/s.
    pub fastest_rate: f64,
    /// The largest stable step found when `h` is unstable, s.
    pub limit: Option<f64>,
}

impl StepStability {
    /// Whether the step is stable here.
    pub fn is_stable(&self) -> bool {
        self.amplification <= self.allowed * (1.0 + GROWTH_TOLERANCE)
    }

    /// A sentence for an error: the amplification, the fastest mode, the
    /// limit and a step to use (half the limit, rounded down to 1, 2 or 5
    /// in its decade).
    pub fn explain(&self, scheme: &str) -> String {
        let mut s = format!(
            "{scheme} at a step of {:e} s is unstable for this model: one step amplifies a small departure by {:.3e}, where the model itself grows by at most {:.6} (fastest mode {:.3e} 1/s, time constant {:.3e} s)",
            self.h,
            self.amplification,
            self.allowed,
            self.fastest_rate,
            1.0 / self.fastest_rate
        );
        if let Some(limit) = self.limit {
            s.push_str(&format!(
                "; the stability limit here is about {limit:.3e} s: use a step of at most {:e} s",
                suggested_step(limit)
            ));
        }
        s
    }
}

/// Half of `limit`, rounded down to 1, 2 or 5 times a power of ten.
pub fn suggested_step(limit: f64) -> f64 {
    let half = 0.5 * limit;
    let exponent = half.log10().floor();
    let decade = 10f64.powf(exponent);
    let m = half / decade;
    let m = if m >= 5.0 {
        5
    } else if m >= 2.0 {
        2
    } else {
        1
    };
    // The decimal itself (`5e-17`, where `5.0 * 10^-17` gives
    // 5.0000000000000005e-17), as a user would type it for --dt.
    format!("{m}e{exponent}")
        .parse()
        .unwrap_or(f64::from(m) * decade)
}

/// Inputs as a function of the state: a controller's law, `feedback(x, u)`
/// filling every input `u` from the state `x`. A step check with feedback
/// evaluates it at the start of each step and holds it over the step
/// (zero-order hold), as a sampled controller does.
pub type Feedback<'a> = dyn Fn(&[f64], &mut [f64]) + 'a;

/// Checks the step `h` of the fixed-step scheme that `make` builds, for
/// `system` at time `t0` and model state `x0` (inputs as set on the
/// system). When `h` is unstable, bisects for the largest stable step.
pub fn check_step(
    system: &mut System<'_>,
    make: &dyn Fn(f64) -> Result<Box<dyn Integrator>, IntegrateError>,
    t0: f64,
    x0: &[f64],
    h: f64,
) -> Result<StepStability, IntegrateError> {
    check_step_with(system, make, t0, x0, h, None)
}

/// [`check_step`] with the loop closed by `feedback` when given: the rates'
/// Jacobian is the closed loop's (`f_x + f_u du/dx`), and each perturbed
/// step runs under the inputs `feedback` gives at its start, so the
/// amplification is the sampled closed loop's. A controller's gains can
/// make a fast mode the open model does not have (a derivative gain on a
/// joint whose effective inertia, with the joints beyond it free, is far
/// below the inertia it was tuned for). The inputs are left as `feedback`
/// gave them at `x0`.
pub fn check_step_with(
    system: &mut System<'_>,
    make: &dyn Fn(f64) -> Result<Box<dyn Integrator>, IntegrateError>,
    t0: f64,
    x0: &[f64],
    h: f64,
    feedback: Option<&Feedback<'_>>,
) -> Result<StepStability, IntegrateError> {
    let base = system.initial_state(x0);
    let delta: Vec<f64> = x0.iter().map(|v| 1e-6 * v.abs().max(1e-3)).collect();
    let mut inputs = system.inputs().to_vec();
    let mut close = |system: &mut System<'_>, x: &[f64]| {
        if let Some(f) = feedback {
            f(x, &mut inputs);
            system.set_inputs(&inputs);
        }
    };
    let a = rate_jacobian(system, t0, &base, &delta, &mut close)?;
    if a.iter().any(|v| !v.is_finite()) {
        return Err(IntegrateError::NonFiniteRates(t0));
    }
    let fastest_rate = spectral_radius(&a);
    // The exact flow over h is exp(h A); its spectral radius is
    // exp(h max Re lambda). A decaying model allows 1: a step may damp a
    // mode less than the flow does (RK4's |R(-1)| = 0.375 > exp(-1)) and
    // still be stable.
    let allowed_at = |h: f64| spectral_radius(&(&a * h).exp()).max(1.0);
    let mut amplification_at = |h: f64| -> Result<f64, IntegrateError> {
        let mut integ = make(h)?;
        let amp = step_amplification(system, integ.as_mut(), t0, &base, &delta, h, &mut close);
        close(system, &base);
        amp
    };
    let amplification = amplification_at(h)?;
    let mut out = StepStability {
        h,
        amplification,
        allowed: allowed_at(h),
        fastest_rate,
        limit: None,
    };
    if out.is_stable() {
        return Ok(out);
    }
    // Bisection in log h between a step small enough to be stable and h.
    let stable = |amp: f64, h: f64| amp <= allowed_at(h) * (1.0 + GROWTH_TOLERANCE);
    let mut lo = if fastest_rate > 0.0 {
        (0.01 / fastest_rate).min(h)
    } else {
        h * 1e-6
    };
    while !stable(amplification_at(lo)?, lo) {
        lo *= 0.1;
        if lo < h * 1e-12 {
            // No stable step down to a 1e12-th of h: leave the limit unnamed.
            return Ok(out);
        }
    }
    let mut hi = h;
    for _ in 0..40 {
        let mid = (lo * hi).sqrt();
        if stable(amplification_at(mid)?, mid) {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo < 1.0 + 1e-4 {
            break;
        }
    }
    out.limit = Some(lo);
    Ok(out)
}

/// The rates' Jacobian over the model states, by central differences,
/// each evaluation under the inputs `close` sets for its state.
fn rate_jacobian(
    system: &mut System<'_>,
    t0: f64,
    base: &[f64],
    delta: &[f64],
    close: &mut dyn FnMut(&mut System<'_>, &[f64]),
) -> Result<DMatrix<f64>, IntegrateError> {
    let n = delta.len();
    let dim = base.len();
    let mut a = DMatrix::zeros(n, n);
    let (mut x, mut fp, mut fm) = (base.to_vec(), vec![0.0; dim], vec![0.0; dim]);
    for j in 0..n {
        x[j] = base[j] + delta[j];
        close(system, &x);
        system.evaluate(t0, &x, &mut fp)?;
        x[j] = base[j] - delta[j];
        close(system, &x);
        system.evaluate(t0, &x, &mut fm)?;
        x[j] = base[j];
        for i in 0..n {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * delta[j]);
        }
    }
    Ok(a)
}

/// Spectral radius of one step's Jacobian over the model states (infinite
/// when a perturbed step is not finite, which is instability too).
fn step_amplification(
    system: &mut System<'_>,
    integ: &mut dyn Integrator,
    t0: f64,
    base: &[f64],
    delta: &[f64],
    h: f64,
    close: &mut dyn FnMut(&mut System<'_>, &[f64]),
) -> Result<f64, IntegrateError> {
    let n = delta.len();
    if n == 0 {
        return Ok(0.0);
    }
    let mut phi = DMatrix::zeros(n, n);
    let mut step = |x: &mut Vec<f64>| -> Result<(), IntegrateError> {
        close(system, x);
        // Each perturbed step is a run's first: what a scheme carries
        // between steps (the linearly implicit Euler's inverse inertias)
        // is computed at its own start.
        integ.restart();
        let mut t = t0;
        integ.advance(system as &mut dyn OdeSystem, &mut t, x, t0 + h)
    };
    for j in 0..n {
        let mut xp = base.to_vec();
        xp[j] += delta[j];
        let mut xm = base.to_vec();
        xm[j] -= delta[j];
        step(&mut xp)?;
        step(&mut xm)?;
        for i in 0..n {
            phi[(i, j)] = (xp[i] - xm[i]) / (2.0 * delta[j]);
        }
    }
    if phi.iter().any(|v| !v.is_finite()) {
        return Ok(f64::INFINITY);
    }
    Ok(spectral_radius(&phi))
}

/// Squarings in [`spectral_radius`]: the estimate from `||M^k||^(1/k)` at
/// k = 2^40 is off by `ln(C) / k` for a transient growth `C` (a Jordan block
/// of size s gives `C ~ k^(s-1)`: 3e-11 relative at s = 2), far inside
/// [`GROWTH_TOLERANCE`].
const SQUARINGS: u32 = 40;

/// The spectral radius of a square matrix by repeated squaring with
/// renormalisation, `lim ||M^k||^(1/k)` (Gelfand's formula): no
/// eigen-decomposition, which does not always converge (nalgebra's Schur
/// looped forever on a nilpotent 4 x 4 rate Jacobian found in fuzzing), so
/// the answer comes in a fixed 40 products. Infinite for a non-finite
/// matrix, 0 for a nilpotent one.
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    let norm = m.norm();
    if norm == 0.0 {
        return 0.0;
    }
    if !norm.is_finite() {
        return f64::INFINITY;
    }
    // M^k = exp(log) x with ||x|| = 1.
    let mut x = m / norm;
    let mut log = norm.ln();
    let mut k = 1.0f64;
    for _ in 0..SQUARINGS {
        x = &x * &x;
        let n = x.norm();
        if n == 0.0 {
            return 0.0;
        }
        log = 2.0 * log + n.ln();
        x /= n;
        k *= 2.0;
    }
    (log / k).exp()
}
