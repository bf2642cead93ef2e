//! The model file as a modelling tool: time-varying sources (step, ramp,
//! sine, table) against closed-form solutions, initial values given as
//! flows and efforts, `graph --simulate --csv` (every state, effort, flow and
//! ledger account with SI units) and `--rrd`, and a run that diverges
//! stopping with the time, the column and what to do.

mod common;

use std::path::Path;

use armbond::bondgraph::file;
use armbond::bondgraph::run::{self, Request, Stepping};
use armbond::bondgraph::simulate::Series;
use armbond::bondgraph::waveform::Waveform;
use common::{armbond, temp_dir};

/// A source `kind` (Se or Sf) with the waveform `signal` (TOML inline
/// table) driving one storage element and one resistor on a junction:
/// `junction` 1 for a series R-L (Se), 0 for a parallel R-C (Sf).
fn circuit(kind: &str, signal: &str, junction: &str, store: (&str, f64), r: f64) -> String {
    format!(
        r#"
[[element]]
name = "src"
kind = "{kind}"
signal = {signal}

[[element]]
name = "j"
kind = "{junction}"

[[element]]
name = "store"
kind = "{}"
value = {}

[[element]]
name = "res"
kind = "R"
value = {r}

[[bond]]
name = "b1"
from = "src"
to = "j"
domain = "electrical"

[[bond]]
name = "b2"
from = "j"
to = "store"
domain = "electrical"

[[bond]]
name = "b3"
from = "j"
to = "res"
domain = "electrical"
"#,
        store.0, store.1
    )
}

fn run(text: &str, t_end: f64, samples: usize) -> Series {
    let mf = file::parse(text, Path::new("m.toml")).unwrap();
    let req = Request {
        max_values: 1e7,
        t_end,
        samples,
        stepping: Stepping::Adaptive { rtol: 1e-11 },
        max_steps: 10_000_000,
    };
    run::run_file(&mf, &req).unwrap().series
}

fn col(s: &Series, name: &str) -> usize {
    s.column(name)
        .unwrap_or_else(|| panic!("no column {name} in {:?}", s.columns))
}

#[test]
fn a_step_voltage_into_a_series_rl_gives_the_exponential_current() {
    // L di/dt = V - R i from t = 0.01 s: i = V/R (1 - exp(-(t - 0.01) R / L)).
    let (v, r, l, at) = (12.0, 2.0, 0.01, 0.01);
    let s = run(
        &circuit(
            "Se",
            &format!("{{ fn = \"step\", at = {at}, after = {v} }}"),
            "1",
            ("I", l),
            r,
        ),
        0.05,
        200,
    );
    let (ti, fi) = (col(&s, "t"), col(&s, "f.b2"));
    assert_eq!(s.columns[fi].unit, "A");
    assert_eq!(s.columns[col(&s, "state.store")].unit, "V s");
    let mut worst = 0.0f64;
    for row in &s.rows {
        let t = row[ti];
        let exact = if t < at {
            0.0
        } else {
            v / r * (1.0 - (-(t - at) * r / l).exp())
        };
        worst = worst.max((row[fi] - exact).abs());
    }
    // DOPRI5 at rtol 1e-11 on a 6 A current; the step's corner is crossed
    // by the adaptive step, not located, hence 1e-8 rather than 1e-10.
    assert!(worst < 1e-8, "worst current error {worst} A");
    // The series' energy balance closes.
    let last = s.rows.last().unwrap();
    let residual = last[col(&s, "residual")];
    let supplied = last[col(&s, "supplied.src")];
    assert!(supplied > 1.0, "supplied {supplied} J");
    assert!(residual.abs() < 1e-8 * supplied, "residual {residual} J");
}

#[test]
fn a_sine_current_into_a_capacitor_and_a_ramp_and_table_into_a_resistor_are_exact() {
    // Sf sine into C alone (R infinite would be open: use a huge R so its
    // current is 1e-12 of the source's): v = A/(C w) (1 - cos w t).
    let (a, f, c) = (2e-3, 50.0, 1e-4);
    let w = std::f64::consts::TAU * f;
    let s = run(
        &circuit(
            "Sf",
            &format!("{{ fn = \"sine\", amplitude = {a}, frequency = {f} }}"),
            "0",
            ("C", c),
            1e12,
        ),
        0.04,
        400,
    );
    let (ti, ei) = (col(&s, "t"), col(&s, "e.b2"));
    assert_eq!(s.columns[ei].unit, "V");
    let peak = 2.0 * a / (c * w);
    for row in &s.rows {
        let exact = a / (c * w) * (1.0 - (w * row[ti]).cos());
        assert!(
            (row[ei] - exact).abs() < 1e-8 * peak,
            "t = {}: {} V, exact {exact} V",
            row[ti],
            row[ei]
        );
    }
    // A ramp and a table of currents into a 1 F capacitor (the resistor's
    // leak is 1e-12 of the source's current): the charge is the integral of
    // the source, piecewise quadratic, here by the trapezoid rule on a grid
    // holding every corner (exact on linear pieces).
    for signal in [
        "{ fn = \"ramp\", t0 = 0.1, t1 = 0.3, from = 1.0, to = 5.0 }",
        "{ fn = \"table\", t = [0.0, 0.2, 0.25, 0.4], v = [0.0, 3.0, -1.0, -1.0] }",
    ] {
        let text = circuit("Sf", signal, "0", ("C", 1.0), 1e12);
        let mf = file::parse(&text, Path::new("m.toml")).unwrap();
        let w = mf.signals[0].1.clone();
        let s = run(&text, 0.5, 500);
        let (ti, fi, qi) = (col(&s, "t"), col(&s, "f.b1"), col(&s, "state.store"));
        assert_eq!(s.columns[qi].unit, "C");
        let (mut charge, mut t_prev) = (0.0, 0.0);
        for row in &s.rows {
            let t = row[ti];
            charge += 0.5 * (w.at(t_prev) + w.at(t)) * (t - t_prev);
            t_prev = t;
            assert_eq!(row[fi], w.at(t), "{signal}: the source's flow at t = {t}");
            assert!(
                (row[qi] - charge).abs() < 1e-9,
                "{signal} at t = {t}: {} C, exact {charge} C",
                row[qi]
            );
        }
    }
}

#[test]
fn waveforms_take_their_values_and_refuse_bad_numbers_by_field() {
    let step = Waveform::Step {
        at: 1.0,
        before: 2.0,
        after: 3.0,
    };
    assert_eq!((step.at(0.999), step.at(1.0)), (2.0, 3.0));
    let ramp = Waveform::Ramp {
        t0: 1.0,
        t1: 3.0,
        from: 0.0,
        to: 4.0,
    };
    assert_eq!((ramp.at(0.0), ramp.at(2.0), ramp.at(9.0)), (0.0, 2.0, 4.0));
    let table = Waveform::Table {
        t: vec![0.0, 1.0, 2.0],
        v: vec![0.0, 10.0, 0.0],
    };
    assert_eq!(
        (table.at(-1.0), table.at(0.5), table.at(1.5), table.at(5.0)),
        (0.0, 5.0, 5.0, 0.0)
    );
    let bad = |signal: &str| match file::parse(
        &circuit("Se", signal, "1", ("I", 1e-3), 1.0),
        Path::new("m.toml"),
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{signal} was accepted"),
    };
    for (signal, expected) in [
        (
            "{ fn = \"step\", after = 1.0 }",
            "a `step` signal needs `at`",
        ),
        (
            "{ fn = \"ramp\", t0 = 1.0, t1 = 1.0, to = 2.0 }",
            "`t1` (1 s) must be after `t0` (1 s)",
        ),
        (
            "{ fn = \"table\", t = [0.0, 2.0, 1.0], v = [1.0, 2.0, 3.0] }",
            "t[2] = 1 s follows t[1] = 2 s",
        ),
        (
            "{ fn = \"table\", t = [0.0, 1.0], v = [1.0] }",
            "`t` has 2 times but `v` has 1 values",
        ),
        (
            "{ fn = \"sine\", amplitude = 1.0, frequency = nan }",
            "`frequency` is NaN",
        ),
        (
            "{ fn = \"sine\", amplitude = 1.0, frequency = 1.0, at = 2.0 }",
            "not `at`",
        ),
        (
            "{ fn = \"square\", amplitude = 1.0 }",
            "unknown signal function `square`",
        ),
    ] {
        let e = bad(signal);
        assert!(
            e.contains(expected) && e.starts_with("m.toml:") && e.contains("source `src`"),
            "{signal}: {e}"
        );
    }
}

#[test]
fn initial_values_can_be_flows_and_efforts_and_the_wrong_one_is_named() {
    // An I of 0.5 starting at 4 A holds a momentum of 2 V s; a C of 1e-3
    // at 3 V holds 3e-3 C.
    let mut text = circuit(
        "Se",
        "{ fn = \"step\", at = 0.0, after = 0.0 }",
        "1",
        ("I", 0.5),
        1.0,
    );
    text.push_str("\n[initial]\nstore = { flow = 4.0 }\n");
    let mf = file::parse(&text, Path::new("m.toml")).unwrap();
    assert_eq!(mf.initial, [2.0]);
    let mut text = circuit(
        "Sf",
        "{ fn = \"step\", at = 0.0, after = 0.0 }",
        "0",
        ("C", 1e-3),
        1.0,
    );
    text.push_str("\n[initial]\nstore = { effort = 3.0 }\n");
    let mf = file::parse(&text, Path::new("m.toml")).unwrap();
    assert_eq!(mf.initial, [3e-3]);
    text.push_str("");
    let wrong = text.replace("{ effort = 3.0 }", "{ flow = 3.0 }");
    let e = match file::parse(&wrong, Path::new("m.toml")) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a flow on a C was accepted"),
    };
    assert!(
        e.contains("initial value of `store`") && e.contains("only an I element's momentum"),
        "{e}"
    );
}

#[test]
fn graph_simulate_writes_the_series_as_csv_and_a_recording_and_csv_dash_is_stdout() {
    let dir = temp_dir("graph-csv");
    let model = dir.join("rl.toml");
    std::fs::write(
        &model,
        circuit(
            "Se",
            "{ fn = \"step\", at = 0.001, after = 5.0 }",
            "1",
            ("I", 1e-3),
            1.0,
        ),
    )
    .unwrap();
    let m = model.to_str().unwrap();
    let out = armbond(
        &[
            "graph",
            m,
            "--simulate",
            "0.01",
            "--samples",
            "50",
            "--csv",
            "rl.csv",
            "--rrd",
            "rl.rrd",
            "--dot",
            "rl.dot",
        ],
        &dir,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("wrote rl.csv") && stdout.contains("wrote rl.rrd"),
        "{stdout}"
    );
    // The summary names each state with its unit.
    assert!(stdout.contains(" V s"), "{stdout}");
    let csv = std::fs::read_to_string(dir.join("rl.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with("t (s),state.store (V s),e.b1 (V),f.b1 (A)")
            && header.contains("dissipated.res (J)")
            && header.ends_with("residual (J)"),
        "{header}"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 51);
    // The source's effort column is the step.
    assert_eq!((rows[0][2], rows[50][2]), (0.0, 5.0));
    let rrd = std::fs::metadata(dir.join("rl.rrd")).unwrap();
    assert!(rrd.len() > 1000, "recording of {} bytes", rrd.len());

    // `--csv -`: the series on standard output, nothing else there.
    let out = armbond(
        &[
            "graph",
            m,
            "--simulate",
            "0.01",
            "--samples",
            "10",
            "--csv",
            "-",
            "--dot",
            "rl.dot",
        ],
        &dir,
    );
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with("t (s),"), "{stdout}");
    assert_eq!(stdout.lines().count(), 12);
    assert!(String::from_utf8_lossy(&out.stderr).contains("simulated 0.01 s"));
    assert!(!dir.join("-").exists());

    // A waveform-driven input is not also set from the command line.
    let out = armbond(
        &[
            "graph",
            m,
            "--simulate",
            "0.01",
            "--input",
            "src.signal=3",
            "--dot",
            "rl.dot",
        ],
        &dir,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("is driven by its source's `signal`"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_run_that_diverges_stops_with_the_column_the_time_and_a_step() {
    // A capacitor discharging through a resistor behind a transformer whose
    // modulus is m = -sin(theta), theta = t (the resistor's effort is m
    // times the capacitor's): the mode's rate m^2 / (R C) grows from 0 at
    // the start (so RK4 at 0.01 s passes the start check) to 1e4 1/s at
    // t = pi/2, where h lambda = -100 is far past RK4's -2.785.
    let dir = temp_dir("graph-diverge");
    let model = dir.join("mtf.toml");
    std::fs::write(
        &model,
        r#"
[[element]]
name = "clock"
kind = "Sf"
value = 1.0

[[element]]
name = "sink"
kind = "R"
value = 1.0

[[element]]
name = "cap"
kind = "C"
value = 1e-4

[[element]]
name = "m"
kind = "MTF"
modulus = { fn = "cos", of = "theta", gain = 1.0, phase = 1.5707963267948966 }

[[element]]
name = "res"
kind = "R"
value = 1.0

[[bond]]
name = "b1"
from = "clock"
to = "sink"

[[bond]]
name = "b2"
from = "m"
to = "cap"
domain = "electrical"

[[bond]]
name = "b3"
from = "res"
to = "m"
domain = "electrical"

[[displacement]]
name = "theta"
bond = "b1"

[initial]
cap = 1e-4
"#,
    )
    .unwrap();
    let out = armbond(
        &[
            "graph",
            model.to_str().unwrap(),
            "--simulate",
            "3",
            "--samples",
            "300",
            "--integrator",
            "rk4",
            "--dt",
            "0.01",
            "--csv",
            "mtf.csv",
            "--dot",
            "mtf.dot",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("the run diverged:")
            // The capacitor's charge grows by 1e5 per step: its
            // dissipation, its square, overflows first.
            && stderr.contains("dissipated.res (J) is inf")
            && stderr.contains("the last finite sample is at t = ")
            && stderr.contains("is unstable for this model")
            && stderr.contains("use a step of at most"),
        "{stderr}"
    );
    assert!(
        !dir.join("mtf.csv").exists(),
        "a diverged run wrote its CSV"
    );
    // At a step within the limit at the fastest point (2.785e-4 s), it runs.
    let out = armbond(
        &[
            "graph",
            model.to_str().unwrap(),
            "--simulate",
            "3",
            "--integrator",
            "rk4",
            "--dt",
            "1e-4",
            "--csv",
            "mtf.csv",
            "--dot",
            "mtf.dot",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("mtf.csv").exists());
}

#[test]
fn a_polynomial_law_is_read_with_its_exact_value_and_misuse_is_named() {
    let linear = circuit(
        "Se",
        "{ fn = \"step\", at = 0.0, after = 1.0 }",
        "1",
        ("I", 1e-3),
        1.0,
    );
    let with_law =
        |law: &str| linear.replace("kind = \"R\"\nvalue = 1", &format!("kind = \"R\"\n{law}"));
    // e = f + 0.5 f |f| (a linear and a quadratic drag).
    let mf = file::parse(
        &with_law("law = { poly = [1.0, 0.5], odd = true }"),
        Path::new("m.toml"),
    )
    .unwrap();
    let r = mf
        .model
        .graph()
        .elements()
        .iter()
        .find(|e| e.name == "res")
        .unwrap();
    let armbond::bondgraph::graph::Kind::R(armbond::bondgraph::graph::Law::Nonlinear(l)) = &r.kind
    else {
        panic!("{:?}", r.kind);
    };
    // At f = -2: -2 - 0.5 * 4 = -4, slope 1 + 0.5 * 2 * 2 = 3.
    assert_eq!((l.value(-2.0), l.derivative(-2.0)), (-4.0, 3.0));
    for (law, expected) in [
        (
            "value = 1.0\nlaw = { poly = [1.0] }",
            "has both a `value` and a `law`",
        ),
        (
            "law = { poly = [] }",
            "`poly` needs at least one coefficient",
        ),
        ("law = { poly = [1.0, nan] }", "every one a finite number"),
        (
            "law = { poly = [1.0], even = true }",
            "unknown field `even`",
        ),
    ] {
        let e = match file::parse(&with_law(law), Path::new("m.toml")) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted {law}"),
        };
        assert!(
            e.starts_with("m.toml:") && e.contains(expected),
            "{law}: {e}"
        );
    }
}
