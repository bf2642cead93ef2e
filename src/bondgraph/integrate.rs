//! Integrators behind one trait: fixed-step classic RK4 and semi-implicit
//! (symplectic) Euler, the two schemes MuJoCo uses, the same Euler made
//! linearly implicit in the dissipators a system names (for stiff damping
//! and friction on light joints), and an adaptive Dormand-Prince 5(4) for
//! reference solutions. Each advances a system to a
//! requested time exactly, so results can be sampled wherever wanted.

/// An error while integrating.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    /// The right-hand side failed: the model's implicit system is singular.
    #[error(transparent)]
    Rhs(#[from] super::compile::SingularSystem),
    /// The rates are not finite near a state, so no step can be judged.
    #[error("the rates are not finite near the state at t = {0} s, so no step is stable there")]
    NonFiniteRates(f64),
    /// The adaptive step fell below its floor.
    #[error(
        "step size underflow at t = {t} s (h = {h:e} s): the problem is too stiff or singular here"
    )]
    StepUnderflow {
        /// Time, s.
        t: f64,
        /// The step that was rejected, s.
        h: f64,
    },
    /// The adaptive solver used up its step budget.
    #[error(
        "step budget of {budget} steps used up at t = {t} s (last step {h:e} s): the model is stiff here or the span is long for this tolerance; raise the step budget or shorten the run"
    )]
    StepBudget {
        /// Time reached, s.
        t: f64,
        /// The last step tried, s.
        h: f64,
        /// The budget, steps (accepted and rejected).
        budget: u64,
    },
    /// A step that is not a positive number.
    #[error("the time step must be positive, got {0}")]
    Step(f64),
    /// Adaptive tolerances that are not positive.
    #[error("tolerances must be positive, got rtol {rtol} and atol {atol}")]
    Tolerances {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
    /// Sample times that go backwards.
    #[error("sample time {sample} is before {t}")]
    SampleOrder {
        /// The sample time asked for, s.
        sample: f64,
        /// The time already reached, s.
        t: f64,
    },
}

/// A fixed-step scheme: the two MuJoCo has, named as MuJoCo names them,
/// and semi-implicit Euler made linearly implicit in a system's stiff
/// dissipators ([`LinearlyImplicitEuler`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FixedScheme {
    /// Semi-implicit (symplectic) Euler with MuJoCo's order of updates.
    Euler,
    /// Classic fourth-order Runge-Kutta.
    Rk4,
    /// Semi-implicit Euler whose momentum update is linearly implicit in the
    /// dissipators the system names ([`OdeSystem::implicit_rates`]).
    LinearlyImplicitEuler,
}

impl FixedScheme {
    /// The name: as MuJoCo's MJCF spells it (`Euler`, `RK4`), and
    /// `linearly implicit Euler` for the scheme MuJoCo does not have.
    pub fn name(self) -> &'static str {
        match self {
            FixedScheme::Euler => "Euler",
            FixedScheme::Rk4 => "RK4",
            FixedScheme::LinearlyImplicitEuler => "linearly implicit Euler",
        }
    }

    /// The integrator an MJCF names for this scheme: its own name, and
    /// `Euler` for the linearly implicit Euler, which armbond steps itself
    /// over MuJoCo's forward dynamics (MuJoCo's own Euler treats only the
    /// joints' damping implicitly, and all of it).
    pub fn mjcf_name(self) -> &'static str {
        match self {
            FixedScheme::LinearlyImplicitEuler => "Euler",
            other => other.name(),
        }
    }

    /// The order of accuracy: 4 for RK4, 1 for either Euler.
    pub fn order(self) -> f64 {
        match self {
            FixedScheme::Rk4 => 4.0,
            FixedScheme::Euler | FixedScheme::LinearlyImplicitEuler => 1.0,
        }
    }

    /// The integrator of this scheme at step `h`: what an engine steps with
    /// and what the step check ([`super::stability`]) linearises.
    pub fn integrator(self, h: f64) -> Result<Box<dyn Integrator>, IntegrateError> {
        Ok(match self {
            FixedScheme::Rk4 => Box::new(Rk4::new(h)?),
            FixedScheme::Euler => Box::new(SemiImplicitEuler::new(h)?),
            FixedScheme::LinearlyImplicitEuler => Box::new(LinearlyImplicitEuler::new(h)?),
        })
    }
}

impl std::fmt::Display for FixedScheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A first-order system `x' = f(t, x)`.
pub trait OdeSystem {
    /// Dimension of `x`.
    fn dim(&self) -> usize;
    /// Whether state `k` is position-like (advanced with the new rates by
    /// semi-implicit Euler, after the momentum-like ones).
    fn is_position(&self, k: usize) -> bool;
    /// Writes `f(t, x)` into `dx`.
    fn rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError>;
    /// Writes at least the position-like entries of `f(t, x)` into `dx`
    /// (the others may be left stale): what semi-implicit Euler's second
    /// stage reads. By default the whole right-hand side.
    fn position_rhs(&mut self, t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        self.rhs(t, x, dx)
    }
    /// The rates a step of `h` from `x` advances the momentum-like states
    /// with when the system's stiff dissipators are taken implicitly
    /// ([`LinearlyImplicitEuler`]): `f(t, x)` plus the response to the
    /// correction efforts that make each named dissipator act at the end of
    /// the step to first order. The responses (the inverse inertias the
    /// dissipators move) are computed at `x` when `refresh` (and on the
    /// first call), otherwise those of the last refresh are used. `first`,
    /// when given, is `f(t, x)` from the system's last evaluation (the
    /// caller evaluated it and nothing has been evaluated since), which the
    /// system then need not evaluate again. A system that names none (the
    /// default) gives `f(t, x)` itself.
    fn implicit_rates(
        &mut self,
        t: f64,
        x: &[f64],
        h: f64,
        refresh: bool,
        first: Option<&[f64]>,
        dx: &mut [f64],
    ) -> Result<(), IntegrateError> {
        let _ = (h, refresh);
        match first {
            Some(f) => {
                dx.copy_from_slice(f);
                Ok(())
            }
            None => self.rhs(t, x, dx),
        }
    }
}

/// Advances a system in time.
pub trait Integrator {
    /// Short name.
    fn name(&self) -> &'static str;
    /// Advances `x` from `*t` to `t_end` (exactly), updating `*t`.
    fn advance(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
    ) -> Result<(), IntegrateError>;

    /// As [`Integrator::advance`], given `first = f(*t, x)` already evaluated
    /// by the caller, so a scheme whose first stage is that evaluation need
    /// not pay for it again. The result is the same, bit for bit.
    fn advance_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
        first: &[f64],
    ) -> Result<(), IntegrateError> {
        let _ = first;
        self.advance(sys, t, x, t_end)
    }

    /// Forgets what the scheme carries from step to step (the linearly
    /// implicit Euler's count towards its next refresh), as at a new run.
    fn restart(&mut self) {}
}

fn check_h(h: f64) -> Result<(), IntegrateError> {
    if h.is_finite() && h > 0.0 {
        Ok(())
    } else {
        Err(IntegrateError::Step(h))
    }
}

/// Number of fixed steps from `t` to `t_end` and the step that lands on
/// `t_end`.
///
/// When the span is `n` steps of `h` up to the rounding of the two times
/// (a caller's `t_end = t + n h` is rounded to the ulp of its magnitude),
/// the step is `h` itself, not `span / n`: at t = 2 s an ulp is 4.4e-16 s,
/// so `(t + 1e-4) - t` misses 1e-4 by up to 4.4e-12 of the step, with a
/// sign that holds over long stretches of time. A step that short or long
/// by 2e-12 made the bond graph's angles drift from MuJoCo's (which steps
/// by its timestep exactly) by 5e-13 rad/s at 0.27 rad/s: invisible in
/// closed loop, 1e-8 rad after an open-loop replay of 12 s.
fn fixed_steps(t: f64, t_end: f64, h: f64) -> (usize, f64) {
    let span = t_end - t;
    if span <= 0.0 {
        return (0, h);
    }
    let n = (span / h - 1e-9).ceil().max(1.0);
    let rounding = 4.0 * f64::EPSILON * t.abs().max(t_end.abs());
    if (span - n * h).abs() <= rounding {
        (n as usize, h)
    } else {
        (n as usize, span / n)
    }
}

/// A fixed-step scheme: its step, and one step of it that may start from
/// the rates at the old state.
trait FixedStep {
    /// The step, s.
    fn h(&self) -> f64;
    /// One step of `h` from `t`; `first` is `f(t, x)` when the caller has it.
    fn step_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
        first: Option<&[f64]>,
    ) -> Result<(), IntegrateError>;
}

/// Covers `*t .. t_end` with equal steps of `scheme` no longer than its
/// step; `first`, the rates at the starting state when the caller has
/// them, is passed to the first step only: [`Integrator::advance`] and
/// [`Integrator::advance_from`] of every fixed-step scheme.
fn advance_fixed(
    scheme: &mut impl FixedStep,
    sys: &mut dyn OdeSystem,
    t: &mut f64,
    x: &mut [f64],
    t_end: f64,
    first: Option<&[f64]>,
) -> Result<(), IntegrateError> {
    let (n, h) = fixed_steps(*t, t_end, scheme.h());
    let t0 = *t;
    for k in 0..n {
        scheme.step_from(
            sys,
            t0 + k as f64 * h,
            x,
            h,
            if k == 0 { first } else { None },
        )?;
    }
    if n > 0 {
        *t = t_end;
    }
    Ok(())
}

/// Classic fourth-order Runge-Kutta with a fixed step.
#[derive(Debug, Clone)]
pub struct Rk4 {
    h: f64,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

impl Rk4 {
    /// RK4 with step `h` (s); a span that is not a whole number of steps is
    /// covered by equal steps no longer than `h`.
    pub fn new(h: f64) -> Result<Rk4, IntegrateError> {
        check_h(h)?;
        Ok(Rk4 {
            h,
            k: Default::default(),
            tmp: Vec::new(),
        })
    }

    /// One RK4 step of size `h` from `t`.
    pub fn step(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
    ) -> Result<(), IntegrateError> {
        self.step_from(sys, t, x, h, None)
    }
}

impl FixedStep for Rk4 {
    fn h(&self) -> f64 {
        self.h
    }

    /// One RK4 step, with the first stage `f(t, x)` given when known.
    fn step_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
        first: Option<&[f64]>,
    ) -> Result<(), IntegrateError> {
        let n = x.len();
        for k in &mut self.k {
            k.resize(n, 0.0);
        }
        self.tmp.resize(n, 0.0);
        let [k1, k2, k3, k4] = &mut self.k;
        match first {
            Some(f) => k1.copy_from_slice(f),
            None => sys.rhs(t, x, k1)?,
        }
        rk4_point(x, 0.5 * h, k1, &mut self.tmp);
        sys.rhs(t + 0.5 * h, &self.tmp, k2)?;
        rk4_point(x, 0.5 * h, k2, &mut self.tmp);
        sys.rhs(t + 0.5 * h, &self.tmp, k3)?;
        rk4_point(x, h, k3, &mut self.tmp);
        sys.rhs(t + h, &self.tmp, k4)?;
        rk4_combine(x, h, [k1, k2, k3, k4]);
        Ok(())
    }
}

/// An RK4 stage's point: `out = x + c k`.
#[inline(always)]
fn rk4_point(x: &[f64], c: f64, k: &[f64], out: &mut [f64]) {
    for ((o, &x), &k) in out.iter_mut().zip(x).zip(k) {
        *o = x + c * k;
    }
}

/// RK4's step from its stages: `x += h / 6 (k1 + 2 k2 + 2 k3 + k4)`.
#[inline(always)]
fn rk4_combine(x: &mut [f64], h: f64, [k1, k2, k3, k4]: [&[f64]; 4]) {
    for i in 0..x.len() {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/// Systems of one dimension evaluated side by side, at one time: lanes of
/// [`Rk4Lanes`].
pub trait LaneSystem {
    /// Each lane's `f(t, xs[l])` into `dxs[l]`; an error names the first
    /// lane that failed.
    fn rhs_lanes(
        &mut self,
        t: f64,
        xs: &[Vec<f64>],
        dxs: &mut [Vec<f64>],
    ) -> Result<(), (usize, IntegrateError)>;
}

/// [`Rk4`] on the lanes of a [`LaneSystem`]: each lane's step the
/// operations of [`Rk4`]'s, in its order, so each lane's state gets the
/// bits a run of its own gives.
#[derive(Debug, Clone)]
pub struct Rk4Lanes {
    h: f64,
    k: [Vec<Vec<f64>>; 4],
    tmp: Vec<Vec<f64>>,
}

impl Rk4Lanes {
    /// RK4 lanes with step `h` (s), as [`Rk4::new`].
    pub fn new(h: f64) -> Result<Rk4Lanes, IntegrateError> {
        check_h(h)?;
        Ok(Rk4Lanes {
            h,
            k: Default::default(),
            tmp: Vec::new(),
        })
    }

    /// [`Integrator::advance_from`] of [`Rk4`] in every lane: covers
    /// `*t .. t_end` from the states `xs`, whose rates are `first`.
    pub fn advance_from(
        &mut self,
        sys: &mut dyn LaneSystem,
        t: &mut f64,
        xs: &mut [Vec<f64>],
        t_end: f64,
        first: &[Vec<f64>],
    ) -> Result<(), (usize, IntegrateError)> {
        let (steps, h) = fixed_steps(*t, t_end, self.h);
        let shape = |v: &mut Vec<Vec<f64>>| {
            v.resize(xs.len(), Vec::new());
            for (v, x) in v.iter_mut().zip(xs.iter()) {
                v.resize(x.len(), 0.0);
            }
        };
        self.k.iter_mut().for_each(shape);
        shape(&mut self.tmp);
        let t0 = *t;
        for step in 0..steps {
            let t = t0 + step as f64 * h;
            let [k1, k2, k3, k4] = &mut self.k;
            if step == 0 {
                k1.iter_mut()
                    .zip(first)
                    .for_each(|(k, f)| k.copy_from_slice(f));
            } else {
                sys.rhs_lanes(t, xs, k1)?;
            }
            let tmp = &mut self.tmp;
            let points = |tmp: &mut [Vec<f64>], xs: &[Vec<f64>], c: f64, k: &[Vec<f64>]| {
                for ((o, x), k) in tmp.iter_mut().zip(xs).zip(k) {
                    rk4_point(x, c, k, o);
                }
            };
            points(tmp, xs, 0.5 * h, k1);
            sys.rhs_lanes(t + 0.5 * h, tmp, k2)?;
            points(tmp, xs, 0.5 * h, k2);
            sys.rhs_lanes(t + 0.5 * h, tmp, k3)?;
            points(tmp, xs, h, k3);
            sys.rhs_lanes(t + h, tmp, k4)?;
            for (l, x) in xs.iter_mut().enumerate() {
                rk4_combine(x, h, [&k1[l], &k2[l], &k3[l], &k4[l]]);
            }
        }
        if steps > 0 {
            *t = t_end;
        }
        Ok(())
    }
}

impl Integrator for Rk4 {
    fn name(&self) -> &'static str {
        "RK4"
    }
    fn advance(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, None)
    }
    fn advance_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
        first: &[f64],
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, Some(first))
    }
}

/// Semi-implicit (symplectic) Euler as MuJoCo's Euler integrator does it:
/// momentum-like states advance with the rates at the old state, then
/// position-like states with the rates at (old positions, new momenta).
#[derive(Debug, Clone)]
pub struct SemiImplicitEuler {
    h: f64,
    dx: Vec<f64>,
    tmp: Vec<f64>,
}

impl SemiImplicitEuler {
    /// Semi-implicit Euler with step `h` (s).
    pub fn new(h: f64) -> Result<SemiImplicitEuler, IntegrateError> {
        check_h(h)?;
        Ok(SemiImplicitEuler {
            h,
            dx: Vec::new(),
            tmp: Vec::new(),
        })
    }

    /// One step of size `h` from `t`.
    pub fn step(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
    ) -> Result<(), IntegrateError> {
        self.step_from(sys, t, x, h, None)
    }
}

impl FixedStep for SemiImplicitEuler {
    fn h(&self) -> f64 {
        self.h
    }

    /// One step, with the rates at the old state given when known.
    fn step_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
        first: Option<&[f64]>,
    ) -> Result<(), IntegrateError> {
        let n = x.len();
        self.dx.resize(n, 0.0);
        self.tmp.resize(n, 0.0);
        match first {
            Some(f) => self.dx.copy_from_slice(f),
            None => sys.rhs(t, x, &mut self.dx)?,
        }
        symplectic_update(sys, t, x, h, &self.dx, &mut self.tmp)
    }
}

/// The semi-implicit update given the momentum-like states' rates `dx`:
/// those states advance by `h dx`, then the position-like ones by `h`
/// times their rates at (old positions, new momenta), read into `tmp`.
fn symplectic_update(
    sys: &mut dyn OdeSystem,
    t: f64,
    x: &mut [f64],
    h: f64,
    dx: &[f64],
    tmp: &mut [f64],
) -> Result<(), IntegrateError> {
    for (i, xi) in x.iter_mut().enumerate() {
        if !sys.is_position(i) {
            *xi += h * dx[i];
        }
    }
    sys.position_rhs(t, x, tmp)?;
    for (i, xi) in x.iter_mut().enumerate() {
        if sys.is_position(i) {
            *xi += h * tmp[i];
        }
    }
    Ok(())
}

impl Integrator for SemiImplicitEuler {
    fn name(&self) -> &'static str {
        "Euler"
    }
    fn advance(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, None)
    }
    fn advance_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
        first: &[f64],
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, Some(first))
    }
}

/// Semi-implicit Euler made linearly implicit in a system's stiff
/// dissipators: the momentum-like states advance with the rates
/// [`OdeSystem::implicit_rates`] gives for the step, then the
/// position-like states with the rates at (old positions, new momenta), as
/// in [`SemiImplicitEuler`]. For a dissipator of slope `D` on a flow whose
/// rate responds to an effort on its junction by `G` (the inverse inertia
/// it moves), the update of its flow is `(1 + h G D)^-1` times the explicit
/// one: stable for any `D >= 0`, where the explicit update needs
/// `h G D < 2`. The rest of the system is treated as semi-implicit Euler
/// treats it. First order; exact for a system that names no dissipator.
///
/// The inverse inertias `G` depend on the configuration only, and cost one
/// evaluation per dissipator: they are computed at the first step of a run
/// and every [`IMPLICIT_REFRESH_STEPS`] steps after, and the steps between
/// use them (a W-method: still first order; stable while the true `G` stays
/// within a factor 2 of the one used, where the speed update's
/// amplification `1 - G / G_used` of a stiff mode stays inside (-1, 1)).
#[derive(Debug, Clone)]
pub struct LinearlyImplicitEuler {
    h: f64,
    every: u64,
    steps: u64,
    dx: Vec<f64>,
    tmp: Vec<f64>,
}

/// Steps between two computations of the linearly implicit Euler's inverse
/// inertias: ten, so a robot with `k` joints taken implicitly pays `k / 10`
/// input responses a step for them (each a substitution with the step's
/// own factors, not an evaluation; tiago_dual takes 70) while the inverse
/// inertias change by far less than the factor 2 the scheme tolerates over
/// 10 ms at the default step (a default sweep moves a joint by at most
/// 4.4e-3 rad in that time): with every joint moved by 1e-2 rad the
/// eigenvalues of `G_used^-1 G_true` stay below 1.2 on the published
/// robots that take the most joints (`tests/stability.rs`). Not longer:
/// at 2.5e-2 rad (57 ms of the fastest sweep) icub_reduced's 9 implicit
/// joints reach 2.1 at some of 20 random poses (tiago_dual's 70: 1.13,
/// talos_full_v2's 11: 1.12).
pub const IMPLICIT_REFRESH_STEPS: u64 = 10;

impl LinearlyImplicitEuler {
    /// The scheme with step `h` (s), refreshing its inverse inertias every
    /// [`IMPLICIT_REFRESH_STEPS`] steps.
    pub fn new(h: f64) -> Result<LinearlyImplicitEuler, IntegrateError> {
        Self::refreshing(h, IMPLICIT_REFRESH_STEPS)
    }

    /// The scheme with step `h` (s), refreshing its inverse inertias every
    /// `every` steps (1: at each step, the linearly implicit Euler proper).
    pub fn refreshing(h: f64, every: u64) -> Result<LinearlyImplicitEuler, IntegrateError> {
        check_h(h)?;
        Ok(LinearlyImplicitEuler {
            h,
            every: every.max(1),
            steps: 0,
            dx: Vec::new(),
            tmp: Vec::new(),
        })
    }
}

impl FixedStep for LinearlyImplicitEuler {
    fn h(&self) -> f64 {
        self.h
    }

    /// One step, with the rates at the old state given when known.
    fn step_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: f64,
        x: &mut [f64],
        h: f64,
        first: Option<&[f64]>,
    ) -> Result<(), IntegrateError> {
        let n = x.len();
        self.dx.resize(n, 0.0);
        self.tmp.resize(n, 0.0);
        let refresh = self.steps.is_multiple_of(self.every);
        self.steps += 1;
        sys.implicit_rates(t, x, h, refresh, first, &mut self.dx)?;
        symplectic_update(sys, t, x, h, &self.dx, &mut self.tmp)
    }
}

impl Integrator for LinearlyImplicitEuler {
    fn name(&self) -> &'static str {
        "linearly implicit Euler"
    }
    fn advance(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, None)
    }
    /// As [`Integrator::advance`]; `first` must be `f(*t, x)` from the
    /// system's last evaluation (the stage [`OdeSystem::implicit_rates`]
    /// would otherwise run again, and whose workspace it reads).
    fn advance_from(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
        first: &[f64],
    ) -> Result<(), IntegrateError> {
        advance_fixed(self, sys, t, x, t_end, Some(first))
    }
    fn restart(&mut self) {
        self.steps = 0;
    }
}

/// The adaptive solver's default step budget: ten million steps, about a
/// minute for a small model on this machine.
pub const DEFAULT_MAX_STEPS: u64 = 10_000_000;

/// Adaptive Dormand-Prince 5(4) with a mixed error test
/// `|err_i| <= atol + rtol |x_i|` and standard step-size control.
#[derive(Debug, Clone)]
pub struct Dopri5 {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Largest step, s.
    pub h_max: f64,
    /// Most steps (accepted and rejected) over the solver's life before it
    /// stops with [`IntegrateError::StepBudget`]: a stiff model or a huge
    /// span otherwise runs for hours.
    pub max_steps: u64,
    h: f64,
    k: [Vec<f64>; 7],
    y: Vec<f64>,
    /// Accepted steps so far.
    pub accepted: usize,
    /// Rejected steps so far.
    pub rejected: usize,
}

const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// Fifth-order weights minus the embedded fourth-order ones.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

impl Dopri5 {
    /// A solver with the given tolerances.
    pub fn new(rtol: f64, atol: f64) -> Result<Dopri5, IntegrateError> {
        if !(rtol > 0.0 && atol > 0.0) {
            return Err(IntegrateError::Tolerances { rtol, atol });
        }
        Ok(Dopri5 {
            rtol,
            atol,
            h_max: f64::INFINITY,
            max_steps: DEFAULT_MAX_STEPS,
            h: 0.0,
            k: Default::default(),
            y: Vec::new(),
            accepted: 0,
            rejected: 0,
        })
    }
}

impl Integrator for Dopri5 {
    fn name(&self) -> &'static str {
        "DOPRI5"
    }
    fn advance(
        &mut self,
        sys: &mut dyn OdeSystem,
        t: &mut f64,
        x: &mut [f64],
        t_end: f64,
    ) -> Result<(), IntegrateError> {
        let n = x.len();
        for k in &mut self.k {
            k.resize(n, 0.0);
        }
        self.y.resize(n, 0.0);
        if self.h <= 0.0 {
            self.h = ((t_end - *t).abs() * 1e-3).clamp(1e-9, 1e-3);
        }
        while *t < t_end {
            let mut h = self.h.min(self.h_max).min(t_end - *t);
            if self.accepted + self.rejected >= self.max_steps as usize {
                return Err(IntegrateError::StepBudget {
                    t: *t,
                    h,
                    budget: self.max_steps,
                });
            }
            let last = h >= t_end - *t;
            sys.rhs(*t, x, &mut self.k[0])?;
            for s in 1..7 {
                for i in 0..n {
                    let mut acc = 0.0;
                    for (j, a) in A[s][..s].iter().enumerate() {
                        acc += a * self.k[j][i];
                    }
                    self.y[i] = x[i] + h * acc;
                }
                sys.rhs(*t + C[s] * h, &self.y, &mut self.k[s])?;
            }
            // y (stage 7 input) is the fifth-order solution (FSAL).
            let mut err = 0.0f64;
            for i in 0..n {
                let mut e = 0.0;
                for (j, ej) in E.iter().enumerate() {
                    e += ej * self.k[j][i];
                }
                let sc = self.atol + self.rtol * x[i].abs().max(self.y[i].abs());
                err = err.max((h * e / sc).abs());
            }
            if !err.is_finite() {
                err = 1e10;
            }
            if err <= 1.0 {
                x.copy_from_slice(&self.y);
                *t = if last { t_end } else { *t + h };
                self.accepted += 1;
                let fac = if err == 0.0 {
                    5.0
                } else {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
                };
                if !last {
                    self.h = h * fac;
                } else {
                    self.h = self.h.max(h * fac.min(1.0));
                }
            } else {
                self.rejected += 1;
                h *= (0.9 * err.powf(-0.2)).clamp(0.1, 0.9);
                if h < 1e-14 * t.abs().max(1.0) {
                    return Err(IntegrateError::StepUnderflow { t: *t, h });
                }
                self.h = h;
            }
        }
        Ok(())
    }
}
