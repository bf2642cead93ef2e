//! Expressions and definitions in model files: parameters in dependency
//! order, definitions shared by the moduli that read them, the traced
//! program against the dual-number closures, and every misuse an error
//! with the file, line and column.

use std::path::Path;

use armbond::bondgraph::Model;
use armbond::bondgraph::expr::Symbol;
use armbond::bondgraph::file::{self, ModelFile};

/// A rod on a hinge in the world frame (as docs/model-file.md's pendulum
/// written with expressions), its centre's Jacobian written through
/// `[definitions]` when `defs` is true, inline otherwise.
fn pendulum(defs: bool) -> String {
    let (x, z, definitions) = if defs {
        (
            "h * c",
            "h * s",
            "[definitions]\ns = \"sin(theta)\"\nh = \"l / 2\"\nc = \"cos(theta)\"\n",
        )
    } else {
        ("l / 2 * cos(theta)", "l / 2 * sin(theta)", "")
    };
    format!(
        r#"
[parameters]
I = "m * l^2 / 12"
m = 0.5
l = 0.4
g = 9.80665

{definitions}
[[element]]
name = "w"
kind = "1"

[[element]]
name = "rod"
kind = "I"
value = "I"

[[element]]
name = "to_x"
kind = "MTF"
modulus = "{x}"

[[element]]
name = "mx"
kind = "I"
value = "m"

[[element]]
name = "to_z"
kind = "MTF"
modulus = "{z}"

[[element]]
name = "vz"
kind = "1"

[[element]]
name = "mz"
kind = "I"
value = "m"

[[element]]
name = "weight"
kind = "Se"
value = "-m * g"

[[bond]]
name = "b_rod"
from = "w"
to = "rod"

[[bond]]
name = "b_x_in"
from = "w"
to = "to_x"

[[bond]]
name = "b_x"
from = "to_x"
to = "mx"

[[bond]]
name = "b_z_in"
from = "w"
to = "to_z"

[[bond]]
name = "b_z"
from = "to_z"
to = "vz"

[[bond]]
name = "b_mz"
from = "vz"
to = "mz"

[[bond]]
name = "b_weight"
from = "weight"
to = "vz"

[[displacement]]
name = "theta"
bond = "b_rod"
"#
    )
}

fn parse(text: &str) -> ModelFile {
    file::parse(text, Path::new("m.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn error_of(text: &str) -> String {
    match file::parse(text, Path::new("m.toml")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected an error"),
    }
}

/// The state rates at a few states.
fn rates(model: &Model) -> Vec<f64> {
    let mut ws = model.workspace();
    let mut out = Vec::new();
    for (p, theta) in [(0.0, 0.3), (0.02, -1.1), (-0.05, 2.9)] {
        let mut dx = vec![0.0; model.n_states()];
        model
            .evaluate(&mut ws, 0.0, &[p, theta], &[], &mut dx)
            .unwrap();
        out.extend(dx);
    }
    out
}

/// The line (from 1) of the first line of `text` containing `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).unwrap() + 1
}

#[test]
fn definitions_compute_what_the_inline_expressions_compute_and_are_traced_into_the_program() {
    let with = parse(&pendulum(true));
    let without = parse(&pendulum(false));
    assert_eq!(with.definitions.len(), 3);
    // `h` reads only parameters, `c` and `s` the angle: every order works.
    let names: Vec<&str> = with.definitions.iter().map(|d| d.0.as_str()).collect();
    assert_eq!(names, ["s", "h", "c"], "file order");
    assert_eq!(with.model.graph().groups().len(), 1, "one shared group");
    let group = &with.model.graph().groups()[0];
    assert_eq!(group.outputs, 2);
    assert!(group.traced.is_some(), "sin, cos, * and / are traceable");
    let (a, b) = (rates(&with.model), rates(&without.model));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-15 * y.abs().max(1.0), "{a:?} vs {b:?}");
    }
    // The traced program against the dual-number closures, both files.
    for mf in [&with, &without] {
        let opaque = Model::compile_opaque(mf.model.graph().clone()).unwrap();
        let (t, o) = (rates(&mf.model), rates(&opaque));
        for (x, y) in t.iter().zip(&o) {
            assert!((x - y).abs() <= 1e-15 * y.abs().max(1.0), "{t:?} vs {o:?}");
        }
    }
    // The physics: released at rest at theta, the rod's momentum (about
    // its centre, I_c w) changes at I_c alpha with the pendulum's
    // alpha = -m g (l/2) sin(theta) / (m l^2 / 3).
    let (m, l, g) = (0.5f64, 0.4f64, 9.80665f64);
    let (i_c, i_hinge) = (m * l * l / 12.0, m * l * l / 3.0);
    for theta in [0.3f64, -1.1, 2.9] {
        let mut ws = with.model.workspace();
        let mut dx = [0.0; 2];
        with.model
            .evaluate(&mut ws, 0.0, &[0.0, theta], &[], &mut dx)
            .unwrap();
        let alpha = -m * g * l / 2.0 * theta.sin() / i_hinge;
        assert!(
            (dx[0] - i_c * alpha).abs() < 1e-14,
            "theta = {theta}: dp/dt = {}, expected {}",
            dx[0],
            i_c * alpha
        );
    }
}

#[test]
fn a_non_traceable_definition_is_called_over_dual_numbers_with_the_same_values() {
    let text = pendulum(true).replace(
        "c = \"cos(theta)\"",
        "c = \"sqrt(1 - s * s) * (abs(theta) < 1.5707963267948966 + 0)\"",
    );
    // `<` is not in the language: an error at its column.
    let e = error_of(&text);
    assert!(e.contains("unexpected character `<`"), "{e}");
    // sqrt and abs are not traced: the group is a closure, same values.
    let text = pendulum(true).replace("c = \"cos(theta)\"", "c = \"sqrt(1 - s * s)\"");
    let mf = parse(&text);
    assert!(mf.model.graph().groups()[0].traced.is_none());
    let reference = parse(&pendulum(true));
    // Moving, so the masses' rates (through the moduli's rates) count.
    let x = [0.02, 0.3];
    let (mut dx, mut dy) = ([0.0; 2], [0.0; 2]);
    let mut ws = mf.model.workspace();
    mf.model.evaluate(&mut ws, 0.0, &x, &[], &mut dx).unwrap();
    let mut ws = reference.model.workspace();
    reference
        .model
        .evaluate(&mut ws, 0.0, &x, &[], &mut dy)
        .unwrap();
    for k in 0..2 {
        assert!(
            (dx[k] - dy[k]).abs() < 1e-14 * dy[k].abs().max(1.0),
            "{dx:?} vs {dy:?}"
        );
    }
    assert_ne!(dx[0], 0.0);
}

#[test]
fn a_definition_cycle_a_name_clash_and_a_misplaced_read_are_errors_at_their_place() {
    let base = pendulum(true);
    let cyc = base
        .replace("h = \"l / 2\"", "h = \"c * 2\"")
        .replace("c = \"cos(theta)\"", "c = \"h + cos(theta)\"");
    let e = error_of(&cyc);
    assert!(e.contains("depends on itself"), "{e}");
    assert!(e.starts_with("m.toml:"), "{e}");

    let clash = base.replace("h = \"l / 2\"", "l = \"2\"");
    let e = error_of(&clash);
    let line = line_of(&clash, "l = \"2\"");
    assert!(
        e.starts_with(&format!("m.toml:{line}:")) && e.contains("a parameter"),
        "{e} (line {line})"
    );
    let e = error_of(&base.replace("h = \"l / 2\"", "sin = \"2\""));
    assert!(e.contains("a function"), "{e}");
    let e = error_of(&base.replace("h = \"l / 2\"", "theta = \"2\""));
    assert!(e.contains("a displacement"), "{e}");

    // A definition reads no bond signal; a value reads no definition; a
    // modulus reads a definition or a bond signal, not both.
    let e = error_of(&base.replace("h = \"l / 2\"", "h = \"flow(b_rod)\""));
    assert!(e.contains("a definition may read"), "{e}");
    let e = error_of(&base.replace("value = \"m\"\n", "value = \"h\"\n"));
    assert!(e.contains("`h` is a definition"), "{e}");
    let both = base.replace("modulus = \"h * c\"", "modulus = \"h * flow(b_rod)\"");
    let e = error_of(&both);
    let line = line_of(&both, "h * flow(b_rod)");
    assert!(
        e.starts_with(&format!("m.toml:{line}:")) && e.contains("cannot read a definition"),
        "{e} (line {line})"
    );
    // An unknown name in a definition, at its column.
    let unknown = base.replace("h = \"l / 2\"", "h = \"l / 2 + lenght\"");
    let e = error_of(&unknown);
    let line = line_of(&unknown, "lenght");
    let col = unknown
        .lines()
        .nth(line - 1)
        .unwrap()
        .find("lenght")
        .unwrap()
        + 1;
    assert!(
        e.starts_with(&format!("m.toml:{line}:{col}:")) && e.contains("unknown name `lenght`"),
        "{e} (expected {line}:{col})"
    );
}

#[test]
fn a_domain_error_in_a_definition_is_named_with_the_definition() {
    let mf = parse(&pendulum(true).replace("h = \"l / 2\"", "h = \"l / (2 + log(theta))\""));
    let values = mf.parameter_values.clone();
    let env = |theta: f64| {
        let values = values.clone();
        move |s: Symbol| match s {
            Symbol::Parameter(k) => values[k],
            Symbol::Displacement(0) => theta,
            _ => f64::NAN,
        }
    };
    assert!(mf.domain_error(&env(0.3)).is_none());
    let (what, d) = mf
        .domain_error(&env(-0.3))
        .expect("log of a negative angle");
    assert_eq!(what, "the definition `h`");
    assert!(d.what.contains("log of -0.3"), "{}", d.what);
}

#[test]
fn parameters_are_evaluated_in_the_order_they_need_and_a_cycle_is_named() {
    // `I` is written before `m` and `l`, which it reads.
    let mf = parse(&pendulum(false));
    let i = mf.parameters.iter().find(|p| p.0 == "I").unwrap().1;
    assert_eq!(i, 0.5 * 0.4f64.powi(2) / 12.0);
    let e = error_of(&pendulum(false).replace("m = 0.5", "m = \"I * 2\""));
    assert!(e.contains("depends on itself"), "{e}");
}
