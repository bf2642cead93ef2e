//! The fixed-step integrators step by their step exactly, as MuJoCo does,
//! however the caller's times round: a run advanced one step at a time
//! from `t = k dt` to `t + dt` takes steps of `dt` itself, not of the
//! rounded difference `(t + dt) - t`.

use armbond::bondgraph::integrate::{
    IntegrateError, Integrator, OdeSystem, Rk4, SemiImplicitEuler,
};

/// An oscillator, `x' = v`, `v' = -x`: position-like `x`, momentum-like `v`.
struct Oscillator;

impl OdeSystem for Oscillator {
    fn dim(&self) -> usize {
        2
    }
    fn is_position(&self, k: usize) -> bool {
        k == 0
    }
    fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        dx[0] = x[1];
        dx[1] = -x[0];
        Ok(())
    }
}

#[test]
fn one_step_at_a_time_from_rounded_times_takes_steps_of_exactly_dt() {
    let dt = 1e-4;
    let steps = 30_000;
    let mut rk4 = Rk4::new(dt).unwrap();
    let mut euler = SemiImplicitEuler::new(dt).unwrap();
    // The reference: one step of exactly dt at a time, as MuJoCo steps.
    let mut exact_rk4 = [1.0, 0.0];
    let mut exact_euler = [1.0, 0.0];
    let mut x_rk4 = [1.0, 0.0];
    let mut x_euler = [1.0, 0.0];
    for k in 0..steps {
        // The run loop's times: from the step count, as both engines keep them.
        let t = k as f64 * dt;
        let t_end = t + dt;
        rk4.step(&mut Oscillator, t, &mut exact_rk4, dt).unwrap();
        euler
            .step(&mut Oscillator, t, &mut exact_euler, dt)
            .unwrap();
        let mut tt = t;
        rk4.advance(&mut Oscillator, &mut tt, &mut x_rk4, t_end)
            .unwrap();
        assert_eq!(tt, t_end);
        let mut tt = t;
        euler
            .advance(&mut Oscillator, &mut tt, &mut x_euler, t_end)
            .unwrap();
    }
    // Before the fix each step was (t + dt) - t, which at t = 2 to 3 s
    // misses dt by up to 4.4e-12 of it.
    assert_eq!(x_rk4, exact_rk4, "RK4");
    assert_eq!(x_euler, exact_euler, "semi-implicit Euler");
}

#[test]
fn a_span_that_is_not_whole_steps_is_covered_by_equal_shorter_steps() {
    let mut integ = Rk4::new(0.3).unwrap();
    let (mut t, mut x) = (0.0, [1.0, 0.0]);
    integ.advance(&mut Oscillator, &mut t, &mut x, 1.0).unwrap();
    // Four steps of 0.25 land on 1.0, on the circle to RK4's accuracy.
    assert_eq!(t, 1.0);
    assert!(
        (x[0] - 1f64.cos()).abs() < 1e-4 && (x[1] + 1f64.sin()).abs() < 1e-4,
        "{x:?}"
    );
}
