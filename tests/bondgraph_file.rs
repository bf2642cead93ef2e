//! The model file: a DC motor with a gearbox loads, simulates from the CLI
//! with its ledger, and bad references are errors with line and column.

use std::path::Path;
use std::process::Command;

use armbond::bondgraph::file;

mod common;
use armbond::bondgraph::graph::{Signal, Variable};
use armbond::bondgraph::linear::state_space;

const MODEL: &str = "tests/models/dc_motor_gearbox.toml";

fn text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(MODEL)).unwrap()
}

fn error_of(text: &str) -> String {
    match file::parse(text, Path::new("m.toml")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn model_file_compiles_with_the_rotor_in_derivative_causality() {
    let mf = file::parse(&text(), Path::new(MODEL)).unwrap();
    let m = &mf.model;
    let names: Vec<&str> = m.states().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["winding", "load", "theta_load"]);
    let g = m.graph();
    assert_eq!(
        g.elements()[m.causality().derivative[0].index()].name,
        "rotor"
    );
    // Its state matrix is the reduced motor model with J_eq = JL + N^2 Jm.
    let ss = state_space(
        m,
        &[Signal {
            bond: g.bond_id("b9").unwrap(),
            var: Variable::Flow,
        }],
    )
    .unwrap();
    let (r, l, k, jm, n, jl, bl) = (2.3, 5.4e-3, 0.39, 7.2e-7, 20.0, 0.01, 0.02);
    let jeq = jl + n * n * jm;
    let expected = [
        [-r / l, -k * n / jl, 0.0],
        [n * k * jl / (l * jeq), -bl / jeq, 0.0],
        [0.0, 1.0 / jl, 0.0],
    ];
    for i in 0..3 {
        for j in 0..3 {
            let (a, e) = (ss.a[(i, j)], expected[i][j]);
            assert!(
                (a - e).abs() <= 1e-12 * e.abs().max(1.0),
                "A[{i}][{j}] = {a}, expected {e}"
            );
        }
    }
    // The output (load speed) reads the load state: C = [0, 1/JL, 0], D empty.
    assert!((ss.c[(0, 1)] - 1.0 / jl).abs() < 1e-12);
    assert_eq!(ss.g[0], 12.0);
}

#[test]
fn unknown_references_name_the_thing_and_the_position() {
    let t = text().replace("to = \"winding\"", "to = \"windin\"");
    let e = error_of(&t);
    assert!(
        e.contains("unknown element `windin`") && e.starts_with("m.toml:"),
        "{e}"
    );
    let line = t.lines().position(|l| l.contains("\"windin\"")).unwrap() + 1;
    assert!(
        e.starts_with(&format!("m.toml:{line}:")),
        "{e} (expected line {line})"
    );

    let e = error_of(&text().replace("value = \"bL\"", "value = \"bl\""));
    assert!(e.contains("unknown parameter `bl`"), "{e}");
    let e = error_of(&text().replace("kind = \"TF\"", "kind = \"XF\""));
    assert!(e.contains("unknown element kind `XF`"), "{e}");
    let e = error_of(&format!("{}\n[initial]\nomega = 1.0\n", text()));
    assert!(
        e.contains("`omega` is not a state") && e.contains("theta_load"),
        "{e}"
    );
    let e = error_of(&text().replace("bond = \"b9\"", "bond = \"b99\""));
    assert!(e.contains("unknown bond `b99`"), "{e}");
}

#[test]
fn causal_conflict_names_the_junction_and_bonds() {
    // Two effort sources on one 0-junction conflict.
    let t = r#"
[[element]]
name = "A"
kind = "Se"
value = 1.0
[[element]]
name = "B"
kind = "Se"
value = 2.0
[[element]]
name = "n"
kind = "0"
[[bond]]
name = "a"
from = "A"
to = "n"
[[bond]]
name = "b"
from = "B"
to = "n"
"#;
    let e = error_of(t);
    assert!(
        e.contains("causal conflict at 0-junction `n`") && e.contains("`a`") && e.contains("`b`"),
        "{e}"
    );
}

#[test]
fn cli_simulates_the_model_file_and_prints_a_balanced_ledger() {
    let dir = std::env::temp_dir().join(format!("armbond-graph-{}", std::process::id()));
    let dot = dir.join("m.dot");
    let out = Command::new(env!("CARGO_BIN_EXE_armbond"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["graph", MODEL, "--simulate", "0.5", "--dot"])
        .arg(&dot)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("derivative causality: rotor"), "{stdout}");
    assert!(
        stdout.contains("supplied    supply") && stdout.contains("dissipated  copper"),
        "{stdout}"
    );
    let residual_line = stdout.lines().find(|l| l.contains("residual")).unwrap();
    let rel: f64 = residual_line
        .split('(')
        .nth(2)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(rel.abs() < 1e-9, "{residual_line}");
    let dot_text = std::fs::read_to_string(&dot).unwrap();
    assert!(dot_text.starts_with("digraph bondgraph {") && dot_text.contains("tee"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// An RC ladder of `n` sections as a model file: a source, then per
/// section a 1-junction with a resistor and a 0-junction with a capacitor.
fn ladder(n: usize) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("[[element]]\nname = \"src\"\nkind = \"Se\"\nvalue = 1.0\n");
    let mut prev = "src".to_owned();
    for k in 0..n {
        let _ = write!(
            s,
            "[[element]]\nname = \"j{k}\"\nkind = \"1\"\n[[element]]\nname = \"r{k}\"\nkind = \"R\"\nvalue = 1.0\n\
             [[element]]\nname = \"n{k}\"\nkind = \"0\"\n[[element]]\nname = \"c{k}\"\nkind = \"C\"\nvalue = 1.0\n\
             [[bond]]\nname = \"a{k}\"\nfrom = \"{prev}\"\nto = \"j{k}\"\n[[bond]]\nname = \"b{k}\"\nfrom = \"j{k}\"\nto = \"r{k}\"\n\
             [[bond]]\nname = \"d{k}\"\nfrom = \"j{k}\"\nto = \"n{k}\"\n[[bond]]\nname = \"e{k}\"\nfrom = \"n{k}\"\nto = \"c{k}\"\n"
        );
        prev = format!("n{k}");
    }
    s
}

/// The largest ladder under the model-file size cap (4 MiB: 10,800
/// sections, 43,201 elements and 43,200 bonds) reads and compiles. Names
/// were checked by a linear scan over every name and a bond's ports by one
/// over every bond: 62 s for this file. With hash maps and per-element
/// bond lists it takes 0.9 s here (one run), so the bound below, half the
/// quadratic's time, guards the complexity, not the speed. One section
/// more is refused by the size cap, naming it.
#[test]
fn the_largest_model_file_under_the_size_cap_compiles_in_linear_time() {
    let text = ladder(10_800);
    assert!(text.len() as u64 <= file::MAX_FILE_BYTES, "{}", text.len());
    let start = std::time::Instant::now();
    let mf = file::parse(&text, Path::new("ladder.toml")).expect("the ladder compiles");
    let took = start.elapsed().as_secs_f64();
    assert_eq!(mf.model.graph().elements().len(), 43_201);
    assert_eq!(mf.model.n_states(), 10_800);
    assert!(took < 30.0, "{took} s");
    let dir = common::temp_dir("ladder-cap");
    let big = dir.join("ladder.toml");
    std::fs::write(&big, ladder(11_300)).unwrap();
    let out = common::armbond(&["graph", big.to_str().unwrap()], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr.contains("ladder.toml") && stderr.contains("larger than the 4194304-byte limit"),
        "{stderr}"
    );
}

/// Names are data the graph keeps in a map: an empty one is refused as
/// empty (it was called a duplicate), a duplicate across kinds (an element
/// and a bond) as a duplicate, and a bond from an element to itself.
#[test]
fn empty_duplicate_and_self_bonds_are_refused_by_name() {
    use armbond::bondgraph::graph::{BondGraph, GraphError, Kind};
    let mut g = BondGraph::new();
    assert_eq!(g.add("", Kind::One).unwrap_err(), GraphError::EmptyName);
    let j = g.add("j", Kind::One).unwrap();
    let k = g.add("k", Kind::Zero).unwrap();
    assert_eq!(
        g.bond("j", j.port(), k.port()).unwrap_err(),
        GraphError::DuplicateName("j".into())
    );
    let b = g.bond("b", j.port(), k.port()).unwrap();
    assert_eq!(g.bond_id("b"), Some(b));
    assert_eq!(g.element_id("b"), None, "a bond's name is not an element's");
    assert!(matches!(
        g.bond("self", j.port(), j.port()),
        Err(GraphError::BadPort { .. })
    ));
    assert_eq!(g.element_id("k"), Some(k));
}

#[test]
fn a_non_finite_modulus_gain_or_phase_is_refused_with_its_position() {
    // It was accepted and failed later as "the model itself diverges".
    let model = r#"
[[element]]
name = "w"
kind = "1"
[[element]]
name = "J"
kind = "I"
value = 0.5
[[element]]
name = "arm"
kind = "MTF"
modulus = { fn = "cos", of = "theta", gain = GAIN, phase = PHASE }
[[element]]
name = "m"
kind = "I"
value = 1.0
[[bond]]
name = "b1"
from = "w"
to = "J"
[[bond]]
name = "b2"
from = "w"
to = "arm"
[[bond]]
name = "b3"
from = "arm"
to = "m"
[[displacement]]
name = "theta"
bond = "b1"
"#;
    let ok = model.replace("GAIN", "0.7").replace("PHASE", "0.0");
    file::parse(&ok, Path::new("m.toml")).unwrap();
    for (gain, phase) in [
        ("nan", "0.0"),
        ("inf", "0.0"),
        ("0.7", "-inf"),
        ("0.7", "nan"),
    ] {
        let e = error_of(&model.replace("GAIN", gain).replace("PHASE", phase));
        assert!(
            e.starts_with("m.toml:12:11:")
                && e.contains("`arm`")
                && e.contains("must be finite numbers"),
            "gain {gain}, phase {phase}: {e}"
        );
    }
}

/// A resistive ladder of `n` sections: a series R at a 1-junction and a
/// shunt R at a 0-junction per section, driven by an effort source and
/// ended by one capacitor. Without storage between them the resistors form
/// algebraic loops, torn about twice per section.
fn resistive_ladder(n: usize) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("[[element]]\nname = \"src\"\nkind = \"Se\"\nvalue = 1.0\n");
    let mut prev = "src".to_owned();
    for k in 0..n {
        let _ = write!(
            s,
            "[[element]]\nname = \"j{k}\"\nkind = \"1\"\n[[element]]\nname = \"r{k}\"\nkind = \"R\"\nvalue = 1.0\n\
             [[element]]\nname = \"n{k}\"\nkind = \"0\"\n[[element]]\nname = \"g{k}\"\nkind = \"R\"\nvalue = 2.0\n\
             [[bond]]\nname = \"a{k}\"\nfrom = \"{prev}\"\nto = \"j{k}\"\n[[bond]]\nname = \"b{k}\"\nfrom = \"j{k}\"\nto = \"r{k}\"\n\
             [[bond]]\nname = \"d{k}\"\nfrom = \"j{k}\"\nto = \"n{k}\"\n[[bond]]\nname = \"e{k}\"\nfrom = \"n{k}\"\nto = \"g{k}\"\n"
        );
        prev = format!("n{k}");
    }
    let _ = write!(
        s,
        "[[element]]\nname = \"cend\"\nkind = \"C\"\nvalue = 1.0\n[[bond]]\nname = \"zend\"\nfrom = \"{prev}\"\nto = \"cend\"\n"
    );
    s
}

#[test]
fn algebraic_loops_past_the_dense_solves_limit_are_refused_at_once() {
    use armbond::bondgraph::compile::MAX_IMPLICIT_UNKNOWNS;
    // Under the limit: compiles, and the loop system's size is what the
    // limit counts.
    let under = file::parse(&resistive_ladder(400), Path::new("under.toml")).unwrap();
    let m = under.model.n_unknowns();
    assert!(m > 400 && m <= MAX_IMPLICIT_UNKNOWNS, "{m}");
    // Over it: refused naming the limit and a bond, before the forms are
    // built. A 2,000-section ladder compiled for 7 s into 236 MB and a
    // 3,997-unknown system; the largest under the 4 MiB file cap would
    // have needed gigabytes.
    for n in [600, 2000, 10_000] {
        let text = resistive_ladder(n);
        assert!(text.len() < 4 << 20);
        let start = std::time::Instant::now();
        let e = error_of(&text);
        assert!(
            e.contains(&format!(
                "more than {MAX_IMPLICIT_UNKNOWNS} implicit unknowns"
            )) && e.contains("algebraic-loop tears")
                && e.contains("the last at bond `"),
            "{n}: {e}"
        );
        // A guard on the work done, not a speed claim: the 10,000-section
        // ladder took minutes before.
        assert!(
            start.elapsed() < std::time::Duration::from_secs(20),
            "{n}: {:?}",
            start.elapsed()
        );
    }
}

#[test]
fn the_largest_resistive_ladder_under_the_file_cap_is_refused_within_half_a_gigabyte() {
    // 10,000 sections, 3.8 MB: it compiled for 402 s into 4.5 GB. Now the
    // ordering stops at the unknowns' limit. Virtual memory is bounded
    // (`ulimit -v`, which counts the libraries mapped, about 150 MB).
    let dir = std::env::temp_dir().join(format!("armbond-ladder-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("ladder.toml"), resistive_ladder(10_000)).unwrap();
    let out = common::armbond_within(500_000, &["graph", "ladder.toml"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("more than 1024 implicit unknowns"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `n` separate 1-junctions, each with two inertias: the second of each
/// pair is forced into derivative causality, so the model has exactly `n`
/// implicit unknowns.
fn inertia_pairs(n: usize) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    for k in 0..n {
        let _ = write!(
            s,
            "[[element]]\nname = \"j{k}\"\nkind = \"1\"\n[[element]]\nname = \"a{k}\"\nkind = \"I\"\nvalue = 1.0\n\
             [[element]]\nname = \"b{k}\"\nkind = \"I\"\nvalue = 2.0\n\
             [[bond]]\nname = \"p{k}\"\nfrom = \"j{k}\"\nto = \"a{k}\"\n[[bond]]\nname = \"q{k}\"\nfrom = \"j{k}\"\nto = \"b{k}\"\n"
        );
    }
    s
}

#[test]
fn the_implicit_unknowns_limit_holds_at_its_value() {
    use armbond::bondgraph::compile::MAX_IMPLICIT_UNKNOWNS;
    let at = file::parse(&inertia_pairs(MAX_IMPLICIT_UNKNOWNS), Path::new("at.toml")).unwrap();
    assert_eq!(at.model.n_unknowns(), MAX_IMPLICIT_UNKNOWNS);
    let e = error_of(&inertia_pairs(MAX_IMPLICIT_UNKNOWNS + 1));
    assert!(
        e.contains("rates of storage elements in derivative causality")
            && e.contains("the last at bond `")
            && e.contains(&format!("{MAX_IMPLICIT_UNKNOWNS}`)")),
        "{e}"
    );
}
