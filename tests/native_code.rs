//! Native code (`bondgraph::program::native`): a model whose instructions
//! run as machine code gives the interpreter's bits in every evaluation it
//! offers (full, stage, positions, input response), on the arm, URDF
//! robots in the dense and the sparse form (long enough to split into many
//! functions), a published humanoid (whose full and stage codes are too
//! large and stay interpreted, its smaller codes native) and the reference
//! models (laws, calls, time functions between the native functions); the
//! native form is made after the runs its policy says, and a run that
//! switches to it midway keeps the interpreter's bits.

mod common;

use std::path::Path;

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::bondgraph::{Execution, Model, reference};
use armbond::harness::bench::chain_urdf;
use armbond::robot::Robot;
use armbond::robot::bondgraph::RobotGraph;
use common::{Rng, bits};

const G: f64 = 9.80665;

fn urdf_graph(text: &str, name: &str) -> RobotGraph {
    let r = Robot::from_urdf_str(text, Path::new(name), None).unwrap();
    RobotGraph::build(r, G).unwrap()
}

/// The arm, test robots, chains in the dense and the sparse form, and the
/// G1 humanoid with hands.
fn graphs() -> Vec<(String, RobotGraph)> {
    let p = ArmParams::builtin();
    let mut out = vec![(
        "arm".to_owned(),
        armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap(),
    )];
    for name in ["tree", "skew_axis", "prismatic", "damping", "mimic"] {
        let f = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/robots/{name}.urdf"));
        out.push((
            name.into(),
            urdf_graph(&std::fs::read_to_string(f).unwrap(), name),
        ));
    }
    out.push(("chain16".into(), urdf_graph(&chain_urdf(16), "chain16")));
    out.push(("chain64".into(), urdf_graph(&chain_urdf(64), "chain64")));
    let g1 = common::published("g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf");
    out.push((
        "g1".into(),
        urdf_graph(&std::fs::read_to_string(g1).unwrap(), "g1"),
    ));
    out
}

/// `model` interpreted and natively compiled from its first run.
fn both(model: &Model) -> (Model, Model) {
    let mut interpreted = model.clone();
    interpreted.set_execution(Execution::Interpreted);
    let mut native = model.clone();
    native.set_execution(Execution::Native { after: 0 });
    (interpreted, native)
}

/// Every evaluation of `a` (interpreted) and `b` (native) at `(t, x, u)`
/// agrees bit for bit: the rates of a full evaluation and every bond's
/// effort and flow after it, the input responses, a stage's rates and the
/// position-like states' rates.
fn check(name: &str, a: &Model, b: &Model, t: f64, x: &[f64], u: &[f64]) {
    let (mut wa, mut wb) = (a.workspace(), b.workspace());
    let n = x.len();
    let (mut da, mut db) = (vec![0.0; n], vec![0.0; n]);
    a.evaluate(&mut wa, t, x, u, &mut da).unwrap();
    b.evaluate(&mut wb, t, x, u, &mut db).unwrap();
    assert_eq!(bits(&da), bits(&db), "{name}: rates");
    for bond in a.graph().bond_ids() {
        let (ea, fa) = (wa.effort(bond), wa.flow(bond));
        let (eb, fb) = (wb.effort(bond), wb.flow(bond));
        assert_eq!(
            (ea.to_bits(), fa.to_bits()),
            (eb.to_bits(), fb.to_bits()),
            "{name}: bond {}",
            bond.index()
        );
    }
    for input in 0..u.len() {
        let (mut ra, mut rb) = (vec![0.0; n], vec![0.0; n]);
        a.input_response(&mut wa, t, x, u, &da, input, &mut ra)
            .unwrap();
        b.input_response(&mut wb, t, x, u, &db, input, &mut rb)
            .unwrap();
        assert_eq!(bits(&ra), bits(&rb), "{name}: response to input {input}");
    }
    let (mut sa, mut sb) = (vec![0.0; n], vec![0.0; n]);
    a.evaluate_rates(&mut wa, t, x, u, &mut sa).unwrap();
    b.evaluate_rates(&mut wb, t, x, u, &mut sb).unwrap();
    assert_eq!(bits(&sa), bits(&sb), "{name}: a stage's rates");
    let (mut pa, mut pb) = (vec![0.5; n], vec![0.5; n]);
    a.evaluate_positions(&mut wa, t, x, u, &mut pa).unwrap();
    b.evaluate_positions(&mut wb, t, x, u, &mut pb).unwrap();
    assert_eq!(bits(&pa), bits(&pb), "{name}: the positions' rates");
}

#[test]
fn native_code_gives_the_interpreters_bits() {
    let mut rng = Rng(0x4A71_C0DE);
    let mut sparse = false;
    for (name, g) in graphs() {
        let (a, b) = both(&g.model);
        sparse |= g.model.program_stats().sparse;
        for _ in 0..4 {
            let (x, u) = rng.point(&g);
            check(&name, &a, &b, 0.37, &x, &u);
        }
        let (bytes, failure) = b.native_code();
        assert_eq!(failure, None, "{name}");
        assert!(bytes > 0, "{name}: no native code made");
        assert_eq!(
            a.native_code(),
            (0, None),
            "{name}: the interpreted model compiled"
        );
    }
    assert!(sparse, "no robot in the sparse form");
    for r in reference::all() {
        let (a, b) = both(&r.model);
        for k in 0..4 {
            let x: Vec<f64> =
                r.x0.iter()
                    .map(|v| v * (1.0 + 0.1 * k as f64) + 0.01)
                    .collect();
            check(r.name, &a, &b, 0.21 + k as f64, &x, &r.u);
        }
        assert!(b.native_code().0 > 0, "{}: no native code made", r.name);
    }
}

/// Explicit Euler over `steps` steps of `model` from `x`, by stages.
fn euler(model: &Model, x: &[f64], u: &[f64], steps: usize) -> Vec<f64> {
    let mut ws = model.workspace();
    let (mut x, mut dx) = (x.to_vec(), vec![0.0; x.len()]);
    for k in 0..steps {
        model
            .evaluate_rates(&mut ws, k as f64 * 1e-3, &x, u, &mut dx)
            .unwrap();
        for (x, d) in x.iter_mut().zip(&dx) {
            *x += 1e-3 * d;
        }
    }
    x
}

#[test]
fn the_native_form_is_made_after_its_runs_and_a_run_switching_to_it_keeps_its_bits() {
    let p = ArmParams::builtin();
    let g = armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap();
    let (x, u) = Rng(7).point(&g);
    let mut m = g.model.clone();
    m.set_execution(Execution::Native { after: 3 });
    let mut ws = m.workspace();
    let mut dx = vec![0.0; x.len()];
    for _ in 0..3 {
        m.evaluate_rates(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
    }
    assert_eq!(m.native_code().0, 0, "made before its fourth run");
    m.evaluate_rates(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
    let stage = m.native_code().0;
    assert!(stage > 0, "not made at its fourth run");
    // The full evaluation's code has its own count.
    m.evaluate(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
    assert_eq!(
        m.native_code().0,
        stage,
        "the full code made at its first run"
    );

    // Interpreted throughout, native throughout, and switching at step 100
    // (the default policy's count, here) end at the same bits.
    let (a, b) = both(&g.model);
    let mut switching = g.model.clone();
    switching.set_execution(Execution::Native { after: 100 });
    let end = euler(&a, &x, &u, 300);
    assert_eq!(bits(&euler(&b, &x, &u, 300)), bits(&end), "native");
    assert_eq!(
        bits(&euler(&switching, &x, &u, 300)),
        bits(&end),
        "switching"
    );
    assert!(switching.native_code().0 > 0);
    // Interpreted again drops it.
    switching.set_execution(Execution::Interpreted);
    assert_eq!(switching.native_code(), (0, None));
}
