//! Every TOML example in docs/model-file.md parses, compiles and does
//! what the page says it does.

use std::path::Path;

use armbond::bondgraph::file::{self, ModelFile};
use armbond::bondgraph::integrate::Dopri5;
use armbond::bondgraph::simulate::{System, sample};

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

/// The state after `t` s from the file's initial state with inputs `u`.
fn run(mf: &ModelFile, u: &[f64], t: f64) -> Vec<f64> {
    let mut sys = System::new(&mf.model);
    sys.set_inputs(u);
    let mut d = Dopri5::new(1e-10, 1e-13).unwrap();
    let out = sample(&mut sys, &mut d, 0.0, &mf.initial, &[0.0, t]).unwrap();
    out[1][..mf.model.n_states()].to_vec()
}

#[test]
fn the_page_has_three_examples_and_each_compiles() {
    let ex = examples();
    assert_eq!(ex.len(), 3, "examples on the page");
    for e in &ex {
        parse(e);
    }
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
