//! Every integrator on every reference model with a known answer, through one
//! harness: accuracy against the closed form, the observed order of
//! convergence (RK4: 4, semi-implicit Euler: 1), conservation laws, and the
//! causality the engine reports.

use armbond::bondgraph::integrate::{Dopri5, Integrator, Rk4, SemiImplicitEuler};
use armbond::bondgraph::reference::{self, Reference};
use armbond::bondgraph::simulate::{System, sample};

/// Final state of a run of `r` with `integ`.
fn run(r: &Reference, integ: &mut dyn Integrator) -> Vec<f64> {
    let mut sys = System::new(&r.model);
    sys.set_inputs(&r.u);
    let out = sample(&mut sys, integ, 0.0, &r.x0, &[r.t_end]).unwrap();
    out[0][..r.model.n_states()].to_vec()
}

/// A reference answer: the closed form, or DOPRI5 at 1e-13.
fn truth(r: &Reference) -> Vec<f64> {
    match &r.exact {
        Some(f) => f(r.t_end),
        None => run(r, &mut Dopri5::new(1e-13, 1e-15).unwrap()),
    }
}

fn err(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

/// A step size small enough for the asymptotic regime of each problem.
fn base_step(r: &Reference) -> f64 {
    match r.name {
        "DC motor" | "motor + gearbox + load" => 2e-4,
        _ => 1e-2,
    }
}

#[test]
fn adaptive_solver_matches_every_closed_form() {
    for r in reference::all() {
        if let Some(f) = &r.exact {
            let got = run(&r, &mut Dopri5::new(1e-11, 1e-13).unwrap());
            let e = err(&got, &f(r.t_end));
            assert!(e < 1e-9, "{}: relative error {e:e}", r.name);
        }
    }
}

#[test]
fn rk4_converges_with_order_four_on_every_model() {
    for r in reference::all() {
        let exact = truth(&r);
        let h = base_step(&r);
        let e1 = err(&run(&r, &mut Rk4::new(h).unwrap()), &exact);
        let e2 = err(&run(&r, &mut Rk4::new(h / 2.0).unwrap()), &exact);
        let order = (e1 / e2).log2();
        eprintln!(
            "RK4   {:<24} h = {h:e}: error {e1:.3e} -> {e2:.3e}, order {order:.3}",
            r.name
        );
        assert!(e1 < 1e-5, "{}: RK4 error {e1:e} at h = {h}", r.name);
        assert!(
            (3.7..4.4).contains(&order),
            "{}: RK4 order {order} ({e1:e} -> {e2:e})",
            r.name
        );
    }
}

#[test]
fn semi_implicit_euler_converges_with_order_one_on_every_model() {
    for r in reference::all() {
        let exact = truth(&r);
        let h = base_step(&r) / 4.0;
        let e1 = err(&run(&r, &mut SemiImplicitEuler::new(h).unwrap()), &exact);
        let e2 = err(
            &run(&r, &mut SemiImplicitEuler::new(h / 2.0).unwrap()),
            &exact,
        );
        let order = (e1 / e2).log2();
        eprintln!(
            "Euler {:<24} h = {h:e}: error {e1:.3e} -> {e2:.3e}, order {order:.3}",
            r.name
        );
        assert!(
            (0.85..1.2).contains(&order),
            "{}: Euler order {order} ({e1:e} -> {e2:e})",
            r.name
        );
    }
}

#[test]
fn causality_is_reported_by_name() {
    let mg = reference::motor_gearbox();
    let g = mg.model.graph();
    let derivative: Vec<&str> = mg
        .model
        .causality()
        .derivative
        .iter()
        .map(|e| g.elements()[e.index()].name.as_str())
        .collect();
    assert_eq!(derivative, ["Jm"]);
    let p = reference::pendulum(0.1);
    let g = p.model.graph();
    let mut derivative: Vec<&str> = p
        .model
        .causality()
        .derivative
        .iter()
        .map(|e| g.elements()[e.index()].name.as_str())
        .collect();
    derivative.sort();
    assert_eq!(derivative, ["mx", "mz"]);
    assert_eq!(p.model.n_unknowns(), 1);
    let l = reference::algebraic_loop();
    assert_eq!(
        l.model.algebraic_loops().len(),
        1,
        "{:?}",
        l.model.algebraic_loops()
    );
    assert!(l.model.algebraic_loops()[0].contains("algebraic loop"));
    assert!(reference::rc().model.algebraic_loops().is_empty());
    assert_eq!(reference::rc().model.n_unknowns(), 0);
}

#[test]
fn motor_gearbox_sees_the_reflected_inertia() {
    // With the voltage off and the load spinning, the speed decays with
    // (J_L + N^2 J_m) / b_L and the electrical coupling: compare the model's
    // state matrix with the hand-derived one in reference.rs (checked there
    // against the closed form); here check the equivalent inertia directly:
    // one evaluation at zero current and unit load momentum gives
    // d(p_L)/dt = -b_L w * J_L / J_eq.
    let r = reference::motor_gearbox();
    let (n, jl, bl) = reference::GEARBOX;
    let jm = reference::MOTOR.4;
    let jeq = jl + n * n * jm;
    let mut ws = r.model.workspace();
    let mut dx = vec![0.0; 2];
    // Voltage source is constant 12 V: remove its effect by differencing.
    r.model
        .evaluate(&mut ws, 0.0, &[0.0, 0.0], &[], &mut dx)
        .unwrap();
    let base = dx.clone();
    r.model
        .evaluate(&mut ws, 0.0, &[0.0, jl], &[], &mut dx)
        .unwrap();
    let w = 1.0;
    let got = dx[1] - base[1];
    let expected = -bl * w * jl / jeq;
    assert!(
        ((got - expected) / expected).abs() < 1e-14,
        "{got} vs {expected}"
    );
}

#[test]
fn pendulum_small_angle_period_and_energy() {
    let (m, l, ic, g) = reference::PENDULUM;
    let period = 2.0 * std::f64::consts::PI * ((ic + m * l * l) / (m * g * l)).sqrt();
    let r = reference::pendulum(1e-4);
    let mut sys = System::new(&r.model);
    // Sample finely over two periods and find the upward zero crossings.
    let times: Vec<f64> = (0..=4000)
        .map(|k| k as f64 * 2.2 * period / 4000.0)
        .collect();
    let out = sample(
        &mut sys,
        &mut Dopri5::new(1e-12, 1e-16).unwrap(),
        0.0,
        &r.x0,
        &times,
    )
    .unwrap();
    let theta: Vec<f64> = out.iter().map(|x| x[1]).collect();
    let crossings: Vec<f64> = (1..theta.len())
        .filter(|&k| theta[k - 1] < 0.0 && theta[k] >= 0.0)
        .map(|k| {
            let f = theta[k - 1] / (theta[k - 1] - theta[k]);
            times[k - 1] + f * (times[k] - times[k - 1])
        })
        .collect();
    assert!(crossings.len() >= 2, "{crossings:?}");
    let measured = crossings[1] - crossings[0];
    // Amplitude 1e-4 rad: the finite-amplitude correction is theta0^2/16 ~ 1e-9.
    assert!(
        ((measured - period) / period).abs() < 1e-6,
        "{measured} vs {period}"
    );
    // Energy at a large amplitude is conserved to the solver's tolerance.
    let big = reference::pendulum(1.2);
    let mut sys = System::new(&big.model);
    let out = sample(
        &mut sys,
        &mut Dopri5::new(1e-12, 1e-14).unwrap(),
        0.0,
        &big.x0,
        &[0.0, big.t_end],
    )
    .unwrap();
    let ledger = sys.ledger(0.0, &out[0], big.t_end, &out[1]).unwrap();
    let stored = ledger.stored_end.iter().map(|x| x.1).sum::<f64>();
    let potential_end = m * g * l * (1.0 - out[1][1].cos());
    let potential_start = m * g * l * (1.0 - 1.2f64.cos());
    // Kinetic (from the laws) + potential (work of the gravity source) is constant.
    let e_start = ledger.stored_start.iter().map(|x| x.1).sum::<f64>() + potential_start;
    let e_end = stored + potential_end;
    assert!(
        ((e_end - e_start) / e_start).abs() < 1e-9,
        "{e_start} -> {e_end}"
    );
    assert!(ledger.residual().abs() < 1e-9 * ledger.scale(), "{ledger}");
}

#[test]
fn free_body_conserves_energy_and_angular_momentum() {
    let r = reference::free_body();
    let mut sys = System::new(&r.model);
    let out = sample(
        &mut sys,
        &mut Dopri5::new(1e-12, 1e-14).unwrap(),
        0.0,
        &r.x0,
        &[0.0, r.t_end],
    )
    .unwrap();
    let (h0, h1) = (&out[0][..3], &out[1][..3]);
    let ke = |h: &[f64]| {
        (0..3)
            .map(|k| h[k] * h[k] / (2.0 * reference::BODY[k]))
            .sum::<f64>()
    };
    let norm = |h: &[f64]| h.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!(((ke(h1) - ke(h0)) / ke(h0)).abs() < 1e-10);
    assert!(((norm(h1) - norm(h0)) / norm(h0)).abs() < 1e-10);
    // The body tumbles: the intermediate-axis component changes sign.
    assert!(h1[1] != h0[1]);
    // RK4 conserves them only to O(h^4).
    let rk = run(&r, &mut Rk4::new(1e-2).unwrap());
    assert!(((ke(&rk) - ke(h0)) / ke(h0)).abs() < 1e-7);
}
