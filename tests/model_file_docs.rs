//! Every TOML example in docs/model-file.md parses, compiles and does
//! what the page says it does.

use std::path::Path;

use armbond::bondgraph::file::{self, ModelFile};
use armbond::bondgraph::integrate::Dopri5;
use armbond::bondgraph::simulate::sample;

fn examples() -> Vec<String> {
    let page =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/model-file.md"))
            .unwrap();
    page.split("```toml\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap().to_owned())
        .collect()
}

fn parse(text: &str) -> ModelFile {
    file::parse(text, Path::new("docs/model-file.md")).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The state after `t` s from the file's initial state with inputs `u`
/// (and the file's waveforms).
fn run(mf: &ModelFile, u: &[f64], t: f64) -> Vec<f64> {
    let mut sys = mf.system();
    if !u.is_empty() {
        sys.set_inputs(u);
    }
    let mut d = Dopri5::new(1e-10, 1e-13).unwrap();
    let out = sample(&mut sys, &mut d, 0.0, &mf.initial, &[0.0, t]).unwrap();
    out[1][..mf.model.n_states()].to_vec()
}

/// The file's run under DOPRI5 at rtol 1e-10, as `graph --simulate` runs it.
fn adaptive(mf: &ModelFile, t_end: f64, samples: usize) -> armbond::bondgraph::run::Output {
    use armbond::bondgraph::run::{Request, Stepping, run_file};
    let req = Request {
        max_values: 1e7,
        t_end,
        samples,
        stepping: Stepping::Adaptive { rtol: 1e-10 },
        max_steps: 1_000_000,
    };
    run_file(mf, &req).unwrap()
}

#[test]
fn the_page_has_seven_examples_and_each_compiles_and_together_they_use_every_kind() {
    let ex = examples();
    assert_eq!(ex.len(), 7, "examples on the page");
    let mut kinds = std::collections::BTreeSet::new();
    for e in &ex {
        let mf = parse(e);
        for el in mf.model.graph().elements() {
            kinds.insert(el.kind.short().to_owned());
        }
    }
    let all: std::collections::BTreeSet<String> = [
        "Se", "Sf", "R", "C", "I", "TF", "GY", "MTF", "MGY", "0", "1",
    ]
    .map(String::from)
    .into();
    assert_eq!(kinds, all);
}

#[test]
fn the_rc_example_follows_its_closed_form_with_units() {
    let mf = parse(&examples()[3]);
    let (a, w, r, c, v0) = (0.01, std::f64::consts::TAU * 50.0, 100.0, 1e-4, 2.0);
    assert_eq!(mf.initial, [c * v0], "the initial effort as a charge");
    for t in [0.003, 0.02, 0.1] {
        let q = run(&mf, &[], t)[0];
        let (tau, wrc) = (r * c, w * r * c);
        let v = v0 * (-t / tau).exp()
            + a * r / (1.0 + wrc * wrc)
                * ((w * t).sin() - wrc * (w * t).cos() + wrc * (-t / tau).exp());
        assert!(
            (q / c - v).abs() < 1e-8,
            "t = {t}: {} V, closed form {v} V",
            q / c
        );
    }
}

#[test]
fn the_machine_example_has_its_states_units_and_a_closed_ledger() {
    let mf = parse(&examples()[4]);
    let names: Vec<&str> = mf.model.states().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["L", "rotor", "theta"]);
    assert_eq!(mf.initial, [0.0, 2e-3, 0.0]);
    let out = adaptive(&mf, 0.2, 100);
    let units: Vec<&str> = out.series.columns[1..4]
        .iter()
        .map(|c| c.unit.as_str())
        .collect();
    assert_eq!(units, ["V s", "N m s", "rad"]);
    let residual = out.ledger.residual();
    assert!(residual.abs() < 1e-9, "ledger residual {residual} J");
}

#[test]
fn the_motor_example_is_the_same_model_as_the_test_file() {
    let short = parse(&examples()[0]);
    let full = file::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/dc_motor_gearbox.toml"),
    )
    .unwrap();
    let names = |m: &ModelFile| -> Vec<String> {
        m.model.states().iter().map(|s| s.name.clone()).collect()
    };
    assert_eq!(names(&short), ["winding", "load", "theta_load"]);
    assert_eq!(names(&short), names(&full));
    assert_eq!(short.model.n_unknowns(), full.model.n_unknowns());
    let (a, b) = (run(&short, &[], 0.5), run(&full, &[], 0.5));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-12 * y.abs().max(1e-9), "{a:?} vs {b:?}");
    }
}

#[test]
fn the_pendulum_example_has_the_states_the_page_names() {
    let mf = parse(&examples()[1]);
    let names: Vec<&str> = mf.model.states().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["J", "theta"]);
    assert_eq!(mf.initial, [0.0, 0.3]);
    assert_eq!(mf.model.n_unknowns(), 1, "the mass in derivative causality");
}

#[test]
fn the_input_example_settles_at_u_i_over_r() {
    let mf = parse(&examples()[2]);
    // p(t) = 4 (1 - exp(-t / 4)) for u = 1.
    let p = run(&mf, &[1.0], 8.0)[0];
    let expected = 4.0 * (1.0 - (-2.0f64).exp());
    assert!((p - expected).abs() < 1e-8, "{p} vs {expected}");
}

#[test]
fn the_spring_example_stores_what_the_page_says_and_its_ledger_closes_with_drag() {
    let mf = parse(&examples()[5]);
    assert_eq!(mf.initial, [0.0, 0.3]);
    let out = adaptive(&mf, 3.0, 300);
    let (k, a, q): (f64, f64, f64) = (2.0, 50.0, 0.3);
    let e0 = k * q * q / 2.0 + a * q.powi(4) / 4.0;
    let stored0: f64 = out.ledger.stored_start.iter().map(|x| x.1).sum();
    assert!((stored0 - e0).abs() < 1e-15, "{stored0} J vs {e0} J");
    assert!((e0 - 0.1912).abs() < 1e-4);
    let dissipated: f64 = out.ledger.dissipated.iter().map(|x| x.1).sum();
    assert!(dissipated > 0.01 * e0, "the drag took {dissipated} J");
    assert!(
        out.ledger.residual().abs() < 1e-9 * e0,
        "residual {} J",
        out.ledger.residual()
    );
}

#[test]
fn the_expression_pendulum_swings_without_loss_at_the_energy_the_page_names() {
    let mf = parse(&examples()[6]);
    let names: Vec<&str> = mf.model.states().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        ["rod", "theta"],
        "the masses in derivative causality"
    );
    assert_eq!(mf.initial, [0.0, 0.5]);
    let (m, l, g): (f64, f64, f64) = (0.5, 0.4, 9.80665);
    let out = adaptive(&mf, 2.0, 2000);
    // Released at rest from theta = 0.5: the lowest point is m g (l/2)
    // (1 - cos 0.5) below, and the swing must reach it as kinetic energy.
    let drop = m * g * l / 2.0 * (1.0 - 0.5f64.cos());
    let k = out.series.column("state.theta").expect("a theta column");
    let theta: Vec<f64> = out.series.rows.iter().map(|r| r[k]).collect();
    let min = theta.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(
        (min + 0.5).abs() < 1e-3,
        "it swings to -0.5 rad and no further: {min}"
    );
    // The rod's inertia about the hinge is m l^2 / 3 (its own about the
    // centre plus the mass at l/2 through the MTFs): the quarter period at
    // amplitude a is sqrt(I / (m g l/2)) K(sin(a/2)), with K by the AGM.
    let k_of = |k: f64| {
        let (mut a, mut b) = (1.0f64, (1.0 - k * k).sqrt());
        for _ in 0..20 {
            (a, b) = ((a + b) / 2.0, (a * b).sqrt());
        }
        std::f64::consts::PI / (2.0 * a)
    };
    let quarter = (l * l / 3.0 / (g * l / 2.0)).sqrt() * k_of(0.25f64.sin());
    let t = out.series.column("t").unwrap();
    let cross = out
        .series
        .rows
        .windows(2)
        .find(|w| w[0][k] > 0.0 && w[1][k] <= 0.0)
        .map(|w| w[0][t] + (w[1][t] - w[0][t]) * w[0][k] / (w[0][k] - w[1][k]))
        .expect("it swings through the bottom");
    assert!(
        (cross - quarter).abs() < 1e-5,
        "first through the bottom at {cross} s, a quarter period is {quarter} s"
    );
    let dissipated: f64 = out.ledger.dissipated.iter().map(|x| x.1).sum();
    assert_eq!(dissipated, 0.0, "nothing dissipates");
    let supplied: f64 = out.ledger.supplied.iter().map(|x| x.1).sum();
    // The weight's work from the start to the end is the potential lost.
    let theta_end = *theta.last().unwrap();
    let lost = m * g * l / 2.0 * (theta_end.cos() - 0.5f64.cos());
    assert!(
        (supplied - lost).abs() < 1e-8 * drop,
        "the weight did {supplied} J, the drop to {theta_end} rad is {lost} J"
    );
    assert!(
        out.ledger.residual().abs() < 1e-9 * drop,
        "residual {} J",
        out.ledger.residual()
    );
}
