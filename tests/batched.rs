//! Batched evaluation: graphs that differ only in parameter values run side
//! by side in lanes (`ModelBatch`, `BondGraphLanes`, `sweep::points`), and
//! every lane's rates, bond signals, samples and sweep figures are the bits
//! of its own run; graphs that fold differently are not batched together;
//! a batch one lane of which fails gives the error of that lane's own run.

mod common;

use std::path::Path;

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::sweep::{self, Axis, Point};
use armbond::bondgraph::ledger::Accounts;
use armbond::bondgraph::{Model, ModelBatch, Workspace, reference};
use armbond::harness::bench::chain_urdf;
use armbond::robot::Robot;
use armbond::robot::bondgraph::RobotGraph;
use armbond::run::RunContext;
use common::{Rng, bits};

const G: f64 = 9.80665;

/// `text` with every `<mass value="m"` scaled by `k`.
fn scale_masses(text: &str, k: f64) -> String {
    let key = "<mass value=\"";
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find(key) {
        let (head, tail) = rest.split_at(at + key.len());
        out.push_str(head);
        let end = tail.find('"').unwrap();
        let m: f64 = tail[..end].parse().unwrap();
        out.push_str(&format!("{}", m * k));
        rest = &tail[end..];
    }
    out.push_str(rest);
    out
}

/// Eight graphs (`ModelBatch::LANES`) of each robot, their masses scaled
/// by factors that fold no differently (none makes a value exactly 0 or 1,
/// or two constants equal).
fn families() -> Vec<(String, Vec<RobotGraph>)> {
    let factors = [1.1, 1.37, 0.73, 0.91, 1.21, 0.67, 1.53, 0.83];
    let mut out = Vec::new();
    let p = ArmParams::builtin();
    out.push((
        "arm".to_owned(),
        [0.55, 0.85, 1.3, 1.9, 0.7, 1.15, 1.45, 1.7]
            .iter()
            .map(|&m| {
                let mut p = p.clone();
                p.end_effector.mass = m;
                armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap()
            })
            .collect(),
    ));
    let mut urdfs: Vec<(String, String)> = ["tree", "skew_axis", "prismatic", "damping"]
        .iter()
        .map(|name| {
            let f = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/robots/{name}.urdf"));
            (name.to_string(), std::fs::read_to_string(f).unwrap())
        })
        .collect();
    // Chains in the dense and (long enough) the sparse form.
    urdfs.push(("chain16".into(), chain_urdf(16)));
    urdfs.push(("chain64".into(), chain_urdf(64)));
    for (name, text) in urdfs {
        let graphs = factors
            .iter()
            .map(|&k| {
                let t = scale_masses(&text, k);
                let r = Robot::from_urdf_str(&t, Path::new("scaled.urdf"), None).unwrap();
                RobotGraph::build(r, G).unwrap()
            })
            .collect();
        out.push((name, graphs));
    }
    out
}

/// Runs `models` as one batch at `points` (one per lane) and one by one,
/// asserting the same bits: every rate; after a full evaluation every
/// bond's effort and flow, and an input response from the lane's
/// workspace.
fn check_lanes(name: &str, models: &[&Model], points: &[(Vec<f64>, Vec<f64>)], t: f64) {
    let mut batch = ModelBatch::new(models).unwrap_or_else(|| panic!("{name}: not one batch"));
    assert_eq!(batch.lanes(), models.len());
    let mut lanes: Vec<Workspace> = models.iter().map(|m| m.workspace()).collect();
    let mut solo: Vec<Workspace> = models.iter().map(|m| m.workspace()).collect();
    for full in [true, false] {
        for (l, (x, u)) in points.iter().enumerate() {
            batch.load(l, t, x, u);
        }
        batch.exec(full, t);
        // Solved side by side where the system allows: none, or dense and
        // symmetric by construction (not the sparse form's).
        let in_lanes = batch.solve_lanes();
        let st = models[0].program_stats();
        let dense = st.unknowns == 0 || (!st.sparse && st.symmetric);
        assert_eq!(in_lanes, dense, "{name}: solved in lanes");
        let mut lane_rates = vec![Vec::new(); models.len()];
        let mut lane_signals = vec![Vec::new(); models.len()];
        if in_lanes {
            let m = models[0];
            for k in 0..m.n_states() {
                let v = batch.rate_lanes(k);
                lane_rates.iter_mut().zip(v).for_each(|(r, v)| r.push(v));
            }
            let accounts = Accounts::of(m);
            let all: Vec<_> = m.graph().bond_ids().collect();
            let bonds: Vec<_> = match full {
                true => all,
                false => accounts
                    .sources
                    .iter()
                    .chain(&accounts.resistors)
                    .map(|e| e.bond)
                    .collect(),
            };
            for b in bonds {
                let (e, f) = (batch.effort_lanes(b), batch.flow_lanes(b));
                for (l, v) in lane_signals.iter_mut().enumerate() {
                    v.push((b, e[l], f[l]));
                }
            }
        }
        for (l, (m, (x, u))) in models.iter().zip(points).enumerate() {
            let mut dx = vec![0.0; x.len()];
            let mut ds = vec![0.0; x.len()];
            batch.finish(l, t, &mut lanes[l], &mut dx).unwrap();
            if full {
                m.evaluate(&mut solo[l], t, x, u, &mut ds).unwrap();
            } else {
                m.evaluate_rates(&mut solo[l], t, x, u, &mut ds).unwrap();
            }
            assert_eq!(bits(&dx), bits(&ds), "{name} lane {l} (full {full}): rates");
            if in_lanes {
                assert_eq!(
                    bits(&lane_rates[l]),
                    bits(&ds),
                    "{name} lane {l}: rates in lanes"
                );
                for &(b, e, f) in &lane_signals[l] {
                    let (es, fs) = (solo[l].effort(b), solo[l].flow(b));
                    assert_eq!(
                        (e.to_bits(), f.to_bits()),
                        (es.to_bits(), fs.to_bits()),
                        "{name} lane {l} (full {full}): bond {} in lanes",
                        b.index()
                    );
                }
            }
            if !full {
                continue;
            }
            for b in m.graph().bond_ids() {
                let (e, f) = (lanes[l].effort(b), lanes[l].flow(b));
                let (es, fs) = (solo[l].effort(b), solo[l].flow(b));
                assert_eq!(
                    (e.to_bits(), f.to_bits()),
                    (es.to_bits(), fs.to_bits()),
                    "{name} lane {l}: bond {}",
                    b.index()
                );
            }
            if !u.is_empty() {
                // The lane's workspace holds only what its rates and
                // signals read, so the response is made by evaluations:
                // the same bits as the one from a workspace of its own.
                let mut r = vec![0.0; x.len()];
                let mut rs = vec![0.0; x.len()];
                let reused = m
                    .input_response(&mut lanes[l], t, x, u, &dx, 0, &mut r)
                    .unwrap();
                m.input_response(&mut solo[l], t, x, u, &ds, 0, &mut rs)
                    .unwrap();
                assert!(!reused, "{name}: factors reused from a lane's workspace");
                assert_eq!(bits(&r), bits(&rs), "{name} lane {l}: input response");
            }
        }
    }
}

#[test]
fn each_lane_of_a_batch_gets_the_bits_of_its_own_evaluation() {
    let mut rng = Rng(0xBA7C_4ED5);
    let mut sparse = false;
    for (name, graphs) in families() {
        let models: Vec<&Model> = graphs.iter().map(|g| &g.model).collect();
        sparse |= models[0].program_stats().sparse;
        assert_eq!(
            graphs.len(),
            ModelBatch::LANES,
            "{name}: one graph per lane"
        );
        for lanes in [1, 2, ModelBatch::LANES] {
            for _ in 0..5 {
                let points: Vec<_> = graphs[..lanes].iter().map(|g| rng.point(g)).collect();
                check_lanes(&name, &models[..lanes], &points, 0.37);
            }
        }
    }
    assert!(sparse, "no robot in the sparse form");
    // Laws, calls and time functions run lane by lane: one reference model
    // in every lane, at different states.
    for r in reference::all() {
        let models = vec![&r.model; ModelBatch::LANES];
        let points: Vec<_> = (0..ModelBatch::LANES)
            .map(|l| {
                let x =
                    r.x0.iter()
                        .map(|v| v * (1.0 + 0.1 * l as f64) + 0.01 * l as f64)
                        .collect();
                (x, r.u.clone())
            })
            .collect();
        check_lanes(r.name, &models, &points, 0.21);
    }
}

#[test]
fn graphs_that_fold_differently_or_too_many_are_not_one_batch() {
    let arm = |m: f64| arm_with(|p| p.end_effector.mass = m);
    let (a, b, one) = (arm(0.55), arm(0.85), arm(1.0));
    assert!(ModelBatch::fits(&a.model, &b.model));
    // A mass of exactly 1 kg multiplies by nothing: other instructions.
    assert!(!ModelBatch::fits(&a.model, &one.model));
    assert!(ModelBatch::new(&[&a.model, &one.model]).is_none());
    // Another robot altogether.
    let chain = Robot::from_urdf_str(&chain_urdf(4), Path::new("chain.urdf"), None).unwrap();
    let chain = RobotGraph::build(chain, G).unwrap();
    assert!(!ModelBatch::fits(&a.model, &chain.model));
    assert!(ModelBatch::new(&[]).is_none());
    let too_many = vec![&a.model; ModelBatch::LANES + 1];
    assert!(ModelBatch::new(&too_many).is_none());
    assert!(ModelBatch::new(&too_many[1..]).is_some());
}

/// The arm's harvest graph with `set` applied to the built-in parameters.
fn arm_with(set: impl Fn(&mut ArmParams)) -> RobotGraph {
    let mut p = ArmParams::builtin();
    set(&mut p);
    armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).unwrap()
}

#[test]
fn a_class_splits_into_batches_that_keep_every_thread_busy() {
    let class = |m: usize| (0..m).collect::<Vec<usize>>();
    let sizes = |classes: &[Vec<usize>], t| -> Vec<usize> {
        sweep::batches(classes, t).iter().map(Vec::len).collect()
    };
    let l = sweep::LANES;
    // One thread: full batches, the rest in near-equal ones.
    assert_eq!(sizes(&[class(l)], 1), vec![l]);
    let big = (l + 1).div_ceil(2);
    assert_eq!(sizes(&[class(l + 1)], 1), vec![big, l + 1 - big]);
    // Two threads: an even number of batches where the class allows.
    assert_eq!(sizes(&[class(l)], 2), vec![l / 2, l / 2]);
    // 2 l + 2 points: four batches (two would exceed LANES), sizes within one.
    let four = sizes(&[class(2 * l + 2)], 2);
    assert_eq!(four.len(), 4);
    assert_eq!(four.iter().sum::<usize>(), 2 * l + 2);
    assert!(
        four.iter().all(|&s| s == four[0] || s + 1 == four[0]),
        "{four:?}"
    );
    // A singleton and a pair: no more batches than points.
    assert_eq!(sizes(&[class(1), class(2)], 2), vec![1, 1, 1]);
    // Every point exactly once, no batch empty or over LANES.
    let classes = vec![class(13), (13..20).collect(), vec![20]];
    for t in 1..=3 {
        let b = sweep::batches(&classes, t);
        let mut all: Vec<usize> = b.iter().flatten().copied().collect();
        assert!(b.iter().all(|g| !g.is_empty() && g.len() <= l));
        all.sort_unstable();
        assert_eq!(all, (0..21).collect::<Vec<_>>());
    }
}

fn figures(q: &Point) -> Vec<u64> {
    let mut v = vec![q.value];
    v.extend(
        q.energy
            .iter()
            .chain(&q.copper)
            .chain(&q.peak_torque)
            .chain(&q.peak_current),
    );
    bits(&v)
}

#[test]
fn a_batched_sweep_gives_each_point_the_bits_of_its_own_run() {
    let p = ArmParams::builtin();
    let ctx = RunContext::default();
    let axes = sweep::axes();
    // The end-effector mass with a value of exactly 1 kg (not batched with
    // the others) and the citrus offset from exactly 0: groups of several
    // kinds, and points that run alone.
    let jobs: Vec<(&Axis, f64)> = [0.5, 0.8, 1.0, 1.3, 1.7, 2.0]
        .iter()
        .map(|&v| (&axes[0], v))
        .chain([0.0, 0.02].iter().map(|&v| (&axes[2], v)))
        .collect();
    // Those the first group takes: the sweep runs them as one batch.
    let first = arm_with(|p| p.end_effector.mass = 0.5);
    for m in [0.8, 1.3, 1.7] {
        let other = arm_with(|p| p.end_effector.mass = m);
        assert!(ModelBatch::fits(&first.model, &other.model), "{m} kg");
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let batched = sweep::points(&p, &jobs, &ctx, &|| {
        done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.into_inner(), jobs.len());
    assert_eq!(batched.len(), jobs.len());
    for (q, &(axis, v)) in batched.iter().zip(&jobs) {
        let own = sweep::point(&p, axis, v, &ctx).unwrap();
        assert_eq!(q.parameter, axis.name);
        assert_eq!(figures(q), figures(&own), "{} = {v}", axis.name);
    }
}

#[test]
fn a_batch_with_a_diverging_lane_gives_that_points_own_error() {
    // A winding inductance of 1e-9 H makes the electrical time constant
    // L / R about 4e-10 s, far below RK4's stability limit at the step:
    // that lane diverges, the others do not.
    let axis = Axis {
        name: "motor.inductance",
        unit: "H",
        from: 1e-9,
        to: 6e-3,
        set: |p, v| p.motor.inductance = v,
    };
    let p = ArmParams::builtin();
    let ctx = RunContext::default();
    let jobs: Vec<(&Axis, f64)> = [5.4e-3, 4e-3, 1e-9, 7e-3]
        .iter()
        .map(|&v| (&axis, v))
        .collect();
    // One batch: the diverging lane among the others.
    let first = arm_with(|p| p.motor.inductance = 5.4e-3);
    for l in [4e-3, 1e-9, 7e-3] {
        let other = arm_with(|p| p.motor.inductance = l);
        assert!(ModelBatch::fits(&first.model, &other.model), "{l} H");
    }
    let (k, e) = *sweep::points(&p, &jobs, &ctx, &|| ()).unwrap_err();
    assert_eq!(k, 2);
    let own = sweep::point(&p, &axis, 1e-9, &ctx).unwrap_err();
    assert_eq!(e.to_string(), own.to_string());
    assert!(e.to_string().contains("unstable"), "{e}");
}
