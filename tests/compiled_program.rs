//! The compiled program of the bond-graph engine: moduli traced into it give
//! the same numbers as calling their dual-number closures; scheduling its
//! instructions into runs of one kind moves no bit; an integrator's stage
//! computes one triangle of a mass matrix and gives the full evaluation's
//! rates; the implicit
//! system of a mechanical graph is factored as a mass matrix; the sparse form
//! of that system agrees with the dense one and grows linearly with a chain;
//! a step and an evaluation allocate nothing.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

use armbond::arm::params::{ArmParams, Integrator, LoadMode};
use armbond::bondgraph::graph::Kind;
use armbond::bondgraph::{Factorization, Model, NATIVE_AFTER, SystemForm, reference};
use armbond::harness::bench::{chain_urdf, fit_exponent};
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::engine::Engine;
use armbond::robot::Robot;
use armbond::robot::bondgraph::RobotGraph;
use common::Rng;

/// Counts allocations per thread (tests run in parallel), so a test can
/// show a loop makes none.
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

fn count() {
    ALLOCATIONS.with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const G: f64 = 9.80665;

fn robots() -> Vec<(String, RobotGraph)> {
    let mut out = Vec::new();
    let p = ArmParams::builtin();
    out.push((
        "arm".to_owned(),
        armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap(),
    ));
    for name in ["tree", "skew_axis", "prismatic", "fixed_links", "damping"] {
        let f = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/robots/{name}.urdf"));
        let r = Robot::from_urdf_file(&f, None).unwrap();
        out.push((name.to_owned(), RobotGraph::build(r, G).unwrap()));
    }
    for n in [8, 16] {
        let r = Robot::from_urdf_str(&chain_urdf(n), Path::new("chain.urdf"), None).unwrap();
        out.push((format!("chain{n}"), RobotGraph::build(r, G).unwrap()));
    }
    out
}

/// Evaluates both models at one point; the largest difference of any state
/// rate or bond signal, relative to the largest magnitude.
fn difference(a: &Model, b: &Model, x: &[f64], u: &[f64]) -> f64 {
    let (mut wa, mut wb) = (a.workspace(), b.workspace());
    let (mut da, mut db) = (vec![0.0; x.len()], vec![0.0; x.len()]);
    a.evaluate(&mut wa, 0.3, x, u, &mut da).unwrap();
    b.evaluate(&mut wb, 0.3, x, u, &mut db).unwrap();
    let mut va: Vec<f64> = da.clone();
    let mut vb: Vec<f64> = db.clone();
    for bond in a.graph().bond_ids() {
        va.extend([wa.effort(bond), wa.flow(bond)]);
        vb.extend([wb.effort(bond), wb.flow(bond)]);
    }
    let scale = va.iter().fold(1e-300f64, |m, v| m.max(v.abs()));
    va.iter()
        .zip(&vb)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max)
        / scale
}

#[test]
fn traced_moduli_give_the_bits_of_their_dual_number_closures() {
    // The tracer applies the dual-number rules term for term and folds
    // constants with the run-time operations, so the traced program and the
    // program calling the closures should agree exactly.
    let mut rng = Rng(0x05EE_D0F7_AACE);
    for (name, g) in robots() {
        let traced = &g.model;
        let opaque = Model::compile_opaque(g.model.graph().clone()).unwrap();
        assert!(
            traced.program_stats().calls < opaque.program_stats().calls,
            "{name}: nothing was traced"
        );
        let mut worst = 0.0f64;
        for _ in 0..20 {
            let (x, u) = rng.point(&g);
            worst = worst.max(difference(traced, &opaque, &x, &u));
        }
        eprintln!("{name}: traced vs closures, worst relative difference {worst:e}");
        assert_eq!(worst, 0.0, "{name}");
    }
    for r in reference::all() {
        let opaque = Model::compile_opaque(r.model.graph().clone()).unwrap();
        let d = difference(&r.model, &opaque, &r.x0, &r.u);
        assert_eq!(d, 0.0, "{}", r.name);
    }
}

#[test]
fn scheduling_the_instructions_into_runs_moves_no_bit() {
    // The schedule only reorders instructions that do not read each other,
    // each doing the same operations in the same order; a sign is applied
    // by flipping the sign bit, as negation does. Full evaluations and the
    // position-only evaluation of semi-implicit Euler must agree exactly
    // with the program run in the order the lowering emitted it.
    let mut rng = Rng(0x5C4E_D01E);
    for (name, g) in robots() {
        let scheduled = &g.model;
        let in_order = Model::compile_unscheduled(g.model.graph().clone()).unwrap();
        let p = scheduled.program_stats();
        let instructions = p.sums + p.products + p.trig + p.calls;
        let (runs, runs_in_order) = (p.runs, in_order.program_stats().runs);
        eprintln!(
            "{name}: {instructions} instructions in {runs} runs scheduled, {runs_in_order} in the lowering's order"
        );
        if name.starts_with("chain") {
            // Long programs: several instructions per dispatch (chain8:
            // 8.7, against 2.6 in the lowering's order).
            assert!(
                5 * runs < instructions && 2 * runs < runs_in_order,
                "{name}: the schedule does not group instructions"
            );
        }
        let (mut ws, mut wo) = (scheduled.workspace(), in_order.workspace());
        for _ in 0..20 {
            let (x, u) = rng.point(&g);
            assert_eq!(difference(scheduled, &in_order, &x, &u), 0.0, "{name}");
            let (mut ds, mut d_o) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            scheduled
                .evaluate_positions(&mut ws, 0.3, &x, &u, &mut ds)
                .unwrap();
            in_order
                .evaluate_positions(&mut wo, 0.3, &x, &u, &mut d_o)
                .unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&ds), bits(&d_o), "{name}: position rates");
        }
    }
    for r in reference::all() {
        let in_order = Model::compile_unscheduled(r.model.graph().clone()).unwrap();
        let d = difference(&r.model, &in_order, &r.x0, &r.u);
        assert_eq!(d, 0.0, "{}", r.name);
    }
}

/// Whether either end of bond `b` is an element of a kind `pick` accepts.
fn touches(m: &Model, b: armbond::bondgraph::BondId, pick: impl Fn(&Kind) -> bool) -> bool {
    let bond = &m.graph().bonds()[b.index()];
    [bond.from, bond.to]
        .iter()
        .any(|p| pick(&m.graph().elements()[p.element.index()].kind))
}

#[test]
fn a_stage_gives_the_rates_of_a_full_evaluation_bit_for_bit() {
    // An integrator's stage (`evaluate_rates`) runs only what the rates and
    // the energy accounts need: for a robot, one triangle of its mass
    // matrix, which is symmetric by construction. The rates, and the
    // sources' and resistors' signals, must be those of a full evaluation.
    let mut rng = Rng(0x57A6_E0F1);
    for (name, g) in robots() {
        let m = &g.model;
        let p = m.program_stats();
        if m.n_unknowns() > 0 {
            assert!(p.symmetric, "{name}: not symmetric by construction");
        }
        assert!(p.stage_flops <= p.flops, "{name}");
        let (mut wf, mut wh) = (m.workspace(), m.workspace());
        for _ in 0..10 {
            let (x, u) = rng.point(&g);
            let (mut df, mut dh) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            m.evaluate(&mut wf, 0.3, &x, &u, &mut df).unwrap();
            m.evaluate_rates(&mut wh, 0.3, &x, &u, &mut dh).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&df), bits(&dh), "{name}: rates");
            for b in m.graph().bond_ids() {
                if touches(m, b, |k| {
                    matches!(k, Kind::Se(_) | Kind::Sf(_) | Kind::R(_))
                }) {
                    assert_eq!(wf.effort(b).to_bits(), wh.effort(b).to_bits(), "{name}");
                    assert_eq!(wf.flow(b).to_bits(), wh.flow(b).to_bits(), "{name}");
                }
            }
        }
        // Any other signal is not current after a stage: reading it is a
        // programming error, caught.
        let inertia = m
            .graph()
            .bond_ids()
            .find(|&b| touches(m, b, |k| matches!(k, Kind::I(_))));
        if let Some(b) = inertia {
            let read = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| wh.effort(b)));
            assert!(read.is_err(), "{name}: a stale signal was read");
        }
    }
    // A torn algebraic loop is not symmetric by construction: its system is
    // assembled whole and checked at run time.
    let lp = reference::algebraic_loop();
    assert!(lp.model.n_unknowns() > 0);
    assert!(!lp.model.program_stats().symmetric);
}

#[test]
fn a_mechanical_implicit_system_is_factored_by_cholesky() {
    let mut rng = Rng(0xC401_E5C1);
    for (name, g) in robots() {
        if g.model.n_unknowns() == 0 {
            continue;
        }
        let q = rng.pose(&g.robot);
        let x = g.rest_state(&q);
        let u = vec![0.0; g.model.n_inputs()];
        let mut ws = g.model.workspace();
        let mut dx = vec![0.0; x.len()];
        g.model.evaluate(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
        assert_eq!(ws.factorization(), Factorization::Cholesky, "{name}");
        // Its matrix is the symmetric mass matrix of the independent momenta.
        let (n, s) = ws.implicit_matrix();
        for i in 0..n {
            assert!(s[i * n + i] > 0.0, "{name}");
            for j in 0..i {
                let scale = (s[i * n + i] * s[j * n + j]).sqrt();
                assert!(
                    (s[i * n + j] - s[j * n + i]).abs() <= 1e-14 * scale,
                    "{name}"
                );
            }
        }
    }
    // A graph with neither derivative causality nor loops solves nothing.
    let rc = reference::rc();
    let mut ws = rc.model.workspace();
    let mut dx = vec![0.0; rc.x0.len()];
    rc.model
        .evaluate(&mut ws, 0.0, &rc.x0, &rc.u, &mut dx)
        .unwrap();
    assert_eq!(ws.factorization(), Factorization::None);
}

#[test]
fn a_step_and_an_evaluation_allocate_nothing() {
    for (name, g) in robots() {
        for integrator in [Integrator::Rk4, Integrator::Euler] {
            let Ok(mut bg) = BondGraphEngine::new(&g, Scheme::Fixed(integrator), 1e-3) else {
                continue;
            };
            let q0 = vec![0.1; g.joints.len()];
            let u = vec![0.5; g.joints.len()];
            // The first steps make the native code (once per code, after
            // its first NATIVE_AFTER runs: a step runs each of its codes at
            // least once), from the start pose again every 256 steps (a held
            // torque spins a light robot up), and size the integrator's
            // buffers.
            for _ in 0..=NATIVE_AFTER / 256 {
                bg.reset(&q0).unwrap();
                for _ in 0..256 {
                    bg.step(&u).unwrap();
                }
            }
            assert!(g.model.native_code().0 > 0, "{name}: no native code made");
            bg.reset(&q0).unwrap();
            for _ in 0..3 {
                bg.step(&u).unwrap();
            }
            let before = allocations();
            for _ in 0..1000 {
                bg.step(&u).unwrap();
            }
            let steps = allocations() - before;
            let mut ws = g.model.workspace();
            let x = g.rest_state(&q0);
            let inputs = vec![0.0; g.model.n_inputs()];
            let mut dx = vec![0.0; x.len()];
            for _ in 0..=NATIVE_AFTER {
                g.model
                    .evaluate(&mut ws, 0.0, &x, &inputs, &mut dx)
                    .unwrap();
            }
            let before = allocations();
            for _ in 0..1000 {
                g.model
                    .evaluate(&mut ws, 0.0, &x, &inputs, &mut dx)
                    .unwrap();
            }
            let evals = allocations() - before;
            assert_eq!(
                (steps, evals),
                (0, 0),
                "{name} {integrator}: allocations in 1000 steps, 1000 evaluations"
            );
        }
    }
}

#[test]
fn the_run_loop_allocates_nothing_per_step_in_either_engine() {
    // The harness evaluates and steps both engines at every step of every
    // case (and a sweep point runs 120,000 steps): the loop refills one
    // sample, one state and one reference vector in place. Counted over a
    // closed-loop run of the arm of 100 steps and one of 600 (after a
    // first run that sizes the buffers), setup allocations are the same
    // and the difference is what the steps cost.
    use armbond::harness::engine::{Drive, run_drive_each};
    let p = ArmParams::builtin();
    let s = armbond::arm::scenario(&p, &p, LoadMode::Harvest, &Default::default()).unwrap();
    let (_, trajectory) = &s.motions()[0];
    let drive = Drive::Closed {
        trajectory,
        controller: s.controller(),
    };
    let ctx = armbond::run::RunContext::default();
    let count = |engine: &mut dyn Engine, steps: usize| {
        let mut last = 0.0;
        let before = allocations();
        run_drive_each(engine, &drive, steps, &ctx, &mut |_, sample| {
            last = sample.e
        })
        .unwrap();
        let n = allocations() - before;
        assert!(last.is_finite());
        n
    };
    let mut bg = s.bondgraph_engine(Scheme::Fixed(Integrator::Rk4)).unwrap();
    let mut mj = s.mujoco_engine().unwrap();
    for (name, engine) in [
        ("bond graph", &mut bg as &mut dyn Engine),
        ("MuJoCo", &mut mj as &mut dyn Engine),
    ] {
        // A first run sizes the integrator's and the engine's buffers.
        count(engine, 10);
        let (short, long) = (count(engine, 100), count(engine, 600));
        assert_eq!(
            short, long,
            "{name}: {short} allocations in a run of 100 steps, {long} in one of 600"
        );
    }
}

#[test]
fn bench_reports_both_engines_side_by_side_in_the_documented_json() {
    let dir = std::env::temp_dir().join(format!("armbond-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let json = dir.join("bench.json");
    let png = dir.join("scaling.png");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(["bench", "--quick", "--chains", "2,4,8", "--json"])
        .arg(&json)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let steps = v["steps"].as_array().unwrap();
    // The arm and the 6-DOF arm, each with both integrators.
    assert_eq!(steps.len(), 4);
    for s in steps {
        let (m, b, r) = (
            s["mujoco_us"].as_f64().unwrap(),
            s["bondgraph_us"].as_f64().unwrap(),
            s["ratio"].as_f64().unwrap(),
        );
        assert!(m > 0.0 && b > 0.0 && (r - b / m).abs() <= 1e-12 * r);
        assert!(["rk4", "euler"].contains(&s["integrator"].as_str().unwrap()));
        // The bare step by the interpreter too (the same bits, timed).
        assert!(s["interpreted_us"].as_f64().unwrap() > 0.0, "{s}");
    }
    // Evaluate + step: both engines only.
    for s in v["evaluate_step"].as_array().unwrap() {
        assert!(s["bondgraph_us"].as_f64().unwrap() > 0.0);
        assert!(s.get("interpreted_us").is_none(), "{s}");
    }
    // Both arms hold the semi-implicit Euler from the held pose: nothing
    // tried and not timed.
    assert_eq!(v["untimed"], serde_json::json!([]), "{v}");
    let scaling = v["scaling"].as_array().unwrap();
    assert_eq!(
        scaling
            .iter()
            .map(|r| r["n"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [2, 4, 8]
    );
    for r in scaling {
        assert!(r["dense_us"].as_f64().unwrap() > 0.0);
        assert!(r["sparse_us"].as_f64().unwrap() > 0.0);
        // Chains this short keep the dense form (fewer counted operations).
        assert_eq!(r["form"], "dense");
    }
    for k in ["mujoco", "bondgraph", "dense", "sparse"] {
        assert!(v["exponents"][k].as_f64().unwrap().is_finite(), "{k}");
    }
    let p = ArmParams::builtin();
    let steps = (p.motion.duration / p.simulation.timestep).round() as u64;
    assert_eq!(v["cases"][0]["steps"].as_u64(), Some(steps));
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // verify's phases and the parallel runs.
    let verify = &v["verify"];
    assert_eq!(
        verify["cases"].as_u64(),
        Some(6),
        "harvest: 3 motions x 2 drives"
    );
    for k in [
        "mujoco_s",
        "bondgraph_s",
        "compare_s",
        "record_s",
        "serial_s",
        "parallel_s",
    ] {
        assert!(verify[k].as_f64().unwrap() > 0.0, "{k}");
    }
    let sum: f64 = ["mujoco_s", "bondgraph_s", "compare_s", "record_s", "plot_s"]
        .iter()
        .map(|k| verify[k].as_f64().unwrap())
        .sum();
    // The phases are parts of the serial wall time.
    assert!(sum <= verify["serial_s"].as_f64().unwrap() * 1.001);
    let sweep = &v["sweep"];
    for k in [
        "serial_per_s",
        "parallel_per_s",
        "batched_serial_per_s",
        "batched_parallel_per_s",
        "batched_gain",
    ] {
        assert!(sweep[k].as_f64().unwrap() > 0.0, "sweep {k}");
    }
    assert_eq!(sweep["lanes"].as_u64(), Some(8));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_fitted_exponent_of_a_power_law_is_its_power() {
    let pts: Vec<(f64, f64)> = [2.0, 4.0, 8.0, 16.0]
        .iter()
        .map(|&n: &f64| (n, 3.0 * n.powf(1.5)))
        .collect();
    assert!((fit_exponent(&pts) - 1.5).abs() < 1e-12);
}

fn chain(n: usize) -> RobotGraph {
    let r = Robot::from_urdf_str(&chain_urdf(n), Path::new("chain.urdf"), None).unwrap();
    RobotGraph::build(r, G).unwrap()
}

/// The largest difference between two vectors, relative to the larger's
/// largest entry.
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = a.iter().chain(b).fold(0.0f64, |m, v| m.max(v.abs()));
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    if scale == 0.0 { d } else { d / scale }
}

#[test]
fn the_sparse_form_agrees_with_the_dense_oracle() {
    // The same graph lowered both ways: the sparse form cuts wide forms
    // into unknowns and eliminates them in an order fixed at compile time,
    // the dense form assembles the mass matrix and factors it. Their state
    // rates and every bond signal agree to round-off at random points, and
    // the sparse elimination's static pivots never needed the fallback.
    let mut rng = Rng(0x5A55_E11A);
    let mut cases = robots();
    for n in [4, 32] {
        cases.push((format!("chain{n}"), chain(n)));
    }
    let mut worst = 0.0f64;
    for (name, g) in cases {
        if g.model.n_unknowns() == 0 {
            continue;
        }
        let dense = Model::compile_form(g.model.graph().clone(), SystemForm::Dense).unwrap();
        let sparse = Model::compile_form(g.model.graph().clone(), SystemForm::Sparse).unwrap();
        assert!(sparse.program_stats().sparse, "{name}");
        assert!(!dense.program_stats().sparse, "{name}");
        let (mut wd, mut wsp) = (dense.workspace(), sparse.workspace());
        for _ in 0..10 {
            let (x, u) = rng.point(&g);
            let (mut dd, mut ds) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            dense.evaluate(&mut wd, 0.3, &x, &u, &mut dd).unwrap();
            sparse.evaluate(&mut wsp, 0.3, &x, &u, &mut ds).unwrap();
            assert_eq!(wsp.factorization(), Factorization::Sparse, "{name}");
            let d = rel_diff(&dd, &ds);
            let (mut sd, mut ss) = (Vec::new(), Vec::new());
            for b in dense.graph().bond_ids() {
                sd.extend([wd.effort(b), wd.flow(b)]);
                ss.extend([wsp.effort(b), wsp.flow(b)]);
            }
            let ds_ = rel_diff(&sd, &ss);
            worst = worst.max(d).max(ds_);
            assert!(d <= 1e-11, "{name}: rates differ by {d:e} of the largest");
            assert!(
                ds_ <= 1e-11,
                "{name}: signals differ by {ds_:e} of the largest"
            );
        }
    }
    eprintln!("sparse against dense: {worst:e} of the largest at worst");
}

#[test]
fn the_sparse_form_grows_linearly_with_a_chain() {
    // Counted operations of an integrator's stage and its solution: the
    // dense form grows as n^2 and more, the sparse one as n (its greedy
    // order is a heuristic, so single doublings scatter: n = 64 costs 0.9
    // of n = 96; the fit over 16 to 128 links is the claim).
    let cost = |g: &RobotGraph, form| {
        let m = Model::compile_form(g.model.graph().clone(), form).unwrap();
        let p = m.program_stats();
        (p.stage_flops + p.solve_flops) as f64
    };
    let ns = [16, 32, 64, 128];
    let chains: Vec<RobotGraph> = ns.iter().map(|&n| chain(n)).collect();
    let sparse: Vec<(f64, f64)> = ns
        .iter()
        .zip(&chains)
        .map(|(&n, g)| (n as f64, cost(g, SystemForm::Sparse)))
        .collect();
    let dense: Vec<(f64, f64)> = ns[..3]
        .iter()
        .zip(&chains)
        .map(|(&n, g)| (n as f64, cost(g, SystemForm::Dense)))
        .collect();
    let (ks, kd) = (fit_exponent(&sparse), fit_exponent(&dense));
    eprintln!("sparse {sparse:?}: n^{ks:.2}; dense {dense:?}: n^{kd:.2}");
    assert!(ks <= 1.2, "sparse: n^{ks:.2}, not linear");
    assert!(kd >= 1.8, "dense: n^{kd:.2}");
    assert!(
        sparse[2].1 < dense[2].1,
        "at n = 64 the sparse form costs more than the dense"
    );
    // Auto keeps the cheaper: the sparse form for a chain of 64.
    assert!(chains[2].model.program_stats().sparse);
    assert!(!chains[0].model.program_stats().sparse);
}

#[test]
fn an_input_response_is_two_evaluations_difference_to_the_bit() {
    // The linearly implicit Euler needs each implicit input's effect on
    // every rate; re-running only what the input reaches and substituting
    // with the evaluation's factors must give the bits two evaluations
    // give, and leave the workspace as the base evaluation left it (its
    // rates and every hot signal, read again, unchanged). In both forms,
    // the reuse taken for every input of these graphs (none reaches a
    // mass matrix), so the cheap path is what is tested.
    let mut rng = Rng(0x1A9_7E5);
    let mut cases = robots();
    cases.push(("chain32".to_owned(), chain(32)));
    for (name, g) in cases {
        for form in [SystemForm::Dense, SystemForm::Sparse] {
            let m = Model::compile_form(g.model.graph().clone(), form).unwrap();
            let (mut ws, mut full) = (m.workspace(), m.workspace());
            for point in 0..4 {
                let (x, u) = rng.point(&g);
                let n = x.len();
                let mut dx = vec![0.0; n];
                // A stage (what the integrator refreshes from), then a full
                // evaluation, whose every bond signal can be read back.
                let all = point % 2 == 1;
                if all {
                    m.evaluate(&mut ws, 0.3, &x, &u, &mut dx).unwrap();
                } else {
                    m.evaluate_rates(&mut ws, 0.3, &x, &u, &mut dx).unwrap();
                }
                let hot = |ws: &armbond::bondgraph::Workspace| -> Vec<u64> {
                    if !all {
                        return Vec::new();
                    }
                    m.graph()
                        .bond_ids()
                        .flat_map(|b| [ws.effort(b).to_bits(), ws.flow(b).to_bits()])
                        .collect()
                };
                let before = hot(&ws);
                for input in 0..u.len() {
                    let mut got = vec![0.0; n];
                    let reused = m
                        .input_response(&mut ws, 0.3, &x, &u, &dx, input, &mut got)
                        .unwrap();
                    assert!(reused, "{name} {form:?}: input {input} evaluated");
                    let mut raised = u.clone();
                    raised[input] += 1.0;
                    let mut want = vec![0.0; n];
                    m.evaluate_rates(&mut full, 0.3, &x, &raised, &mut want)
                        .unwrap();
                    for (k, (w, d)) in want.iter_mut().zip(&dx).enumerate() {
                        *w -= d;
                        assert_eq!(
                            got[k].to_bits(),
                            w.to_bits(),
                            "{name} {form:?}: input {input}, rate {k}: {} against {w}",
                            got[k]
                        );
                    }
                    assert!(hot(&ws) == before, "{name} {form:?}: workspace moved");
                }
                let mut again = vec![0.0; n];
                m.evaluate_rates(&mut full, 0.3, &x, &u, &mut again)
                    .unwrap();
                assert_eq!(
                    again.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    dx.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                );
                // From a positions-only run (no factors to reuse) the
                // response falls back to evaluations, with the same bits,
                // and leaves a full evaluation (every signal readable).
                let mut pos = dx.clone();
                m.evaluate_positions(&mut ws, 0.3, &x, &u, &mut pos)
                    .unwrap();
                let mut got = vec![0.0; n];
                let reused = m
                    .input_response(&mut ws, 0.3, &x, &u, &dx, 0, &mut got)
                    .unwrap();
                assert!(
                    !reused,
                    "{name} {form:?}: factors reused after a positions run"
                );
                let mut raised = u.clone();
                raised[0] += 1.0;
                let mut want = vec![0.0; n];
                m.evaluate_rates(&mut full, 0.3, &x, &raised, &mut want)
                    .unwrap();
                for ((w, d), g) in want.iter_mut().zip(&dx).zip(&got) {
                    *w -= d;
                    assert_eq!(g.to_bits(), w.to_bits(), "{name} {form:?}: fallback");
                }
                let signals: f64 = m.graph().bond_ids().map(|b| ws.effort(b).abs()).sum();
                assert!(signals.is_finite(), "{name} {form:?}");
            }
        }
    }
}
