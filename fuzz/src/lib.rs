//! The fuzz targets' bodies: each takes raw bytes as a user's file would
//! arrive and drives them down the same path the command line does, a few
//! steps past loading, so a crash anywhere from parsing to the first
//! integration steps is found. An `Err` is the right answer to a bad
//! input; a panic, abort, stack overflow or hang is a bug.
//!
//! | target | the path of |
//! |---|---|
//! | [`model_file`] | `armbond graph FILE --simulate` |
//! | [`params`] | `--params FILE` (the arm in all three load modes, both engines) |
//! | [`urdf`] | `--urdf FILE` (any robot, both engines) |
//! | [`mjcf`] | `simulate --mjcf FILE` |
//! | [`drives`] | `--urdf ARM --drives FILE` (the arm's URDF, both engines) |
//! | [`trajectory`] | `--urdf ARM --trajectory FILE` (every motion, both engines) |

use std::path::Path;
use std::process::ExitCode;

use armbond::arm::{self, params::ArmParams, params::LoadMode};
use armbond::bondgraph::run as graph_run;
use armbond::bondgraph::{dot, file};
use armbond::harness::bondgraph_engine::Scheme;
use armbond::harness::engine::Engine;
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::harness::scenario::{Scenario, UrdfSettings};
use armbond::mujoco::Model;
use armbond::harness::trajectory::load_motions;
use armbond::robot::{DriveFile, Integrator, Robot};

/// Steps each engine takes after a model loads.
const STEPS: usize = 5;

/// Largest input taken, bytes: the loaders' own limits are megabytes, and
/// AFL's inputs stay far below; the bound keeps one exec short.
const MAX_INPUT: usize = 64 << 10;

fn text(data: &[u8]) -> Option<&str> {
    if data.len() > MAX_INPUT {
        return None;
    }
    std::str::from_utf8(data).ok()
}

/// A model file: parse and compile, the DOT, the up-front step check, a
/// few RK4 steps, a short DOPRI5 run on a small step budget, the ledger.
pub fn model_file(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(mf) = file::parse(text, Path::new("fuzz.toml")) else {
        return;
    };
    let _ = dot::to_dot(&mf.model);
    let mut sys = mf.system();
    sys.set_inputs(&vec![1.0; mf.model.n_inputs()]);
    // The CLI's run: the step check, the series with its divergence check,
    // the ledger; fixed and adaptive, on small budgets.
    for stepping in [
        graph_run::Stepping::Fixed {
            kind: Integrator::Rk4,
            dt: 1e-3,
        },
        graph_run::Stepping::Adaptive { rtol: 1e-6 },
    ] {
        let req = graph_run::Request {
            t_end: 5e-3,
            samples: 5,
            stepping,
            max_steps: 500,
            max_values: 1e6,
        };
        if let Ok(out) = graph_run::run(&mut sys, &mf.initial, &req, &|b| {
            mf.domains.get(b.index()).copied().flatten()
        }) {
            let _ = out.series.to_csv();
        }
    }
}

/// Runs both engines of a scenario (its compiled models) for a few steps
/// at rest.
fn run_scenario(sc: &Scenario) {
    let q0 = sc.motions()[0].1.start();
    if let Ok(mut eng) = sc.mujoco_engine() {
        step(&mut eng, &q0);
    }
    if let Ok(mut eng) = sc.bondgraph_engine(Scheme::Fixed(sc.options().integrator)) {
        step(&mut eng, &q0);
    }
}

fn step(eng: &mut dyn Engine, q0: &[f64]) {
    if eng.reset(q0).is_err() {
        return;
    }
    let u = vec![0.5; eng.n_joints()];
    for _ in 0..STEPS {
        if eng.evaluate(&u).is_err() || eng.step(&u).is_err() {
            return;
        }
    }
}

/// An arm parameter file: load and check, then each load mode's URDF,
/// MJCF in MuJoCo and bond graph, a few steps each.
pub fn params(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(p) = ArmParams::from_toml_str(text, Path::new("fuzz.toml")) else {
        return;
    };
    for mode in [LoadMode::Idle, LoadMode::Unload, LoadMode::Harvest] {
        if let Ok(sc) = arm::scenario(&p, &p, mode, &Default::default()) {
            run_scenario(&sc);
        }
    }
}

/// A URDF: read it as `--urdf` does, the default scenario, then MJCF in
/// MuJoCo and the generated bond graph, a few steps each.
pub fn urdf(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(robot) = Robot::from_urdf_str(text, Path::new("fuzz.urdf"), None) else {
        return;
    };
    if let Ok(sc) = Scenario::from_robot("fuzz".into(), robot, None, &UrdfSettings::default(), &Default::default()) {
        run_scenario(&sc);
    }
}

/// A drive file for the arm's unload URDF, as `verify --urdf ARM --drives
/// FILE` reads it: validate, attach to the joints, the default scenario
/// (the default step from the drives' modes, the step check), a few steps
/// of each engine.
pub fn drives(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(d) = DriveFile::from_toml_str(text, Path::new("fuzz.toml")) else {
        return;
    };
    let urdf = arm::urdf::generate(&ArmParams::builtin(), LoadMode::Unload);
    let Ok(robot) = Robot::from_urdf_str(&urdf, Path::new("arm.urdf"), Some(&d)) else {
        return;
    };
    if let Ok(sc) = Scenario::from_robot("fuzz".into(), robot, None, &UrdfSettings::default(), &Default::default()) {
        run_scenario(&sc);
    }
}

/// A trajectory file for the arm's unload URDF, as `verify --urdf ARM
/// --trajectory FILE` reads it: every motion loaded and checked against the
/// joints and limits, sampled along its length, each motion's step count,
/// then a few steps of each engine from its start.
pub fn trajectory(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(robot) = arm::robot(&ArmParams::builtin(), LoadMode::Unload) else {
        return;
    };
    let Ok(motions) = load_motions(text, Path::new("fuzz.toml"), &robot) else {
        return;
    };
    for (_, t) in &motions {
        for k in 0..=8 {
            let _ = t.at(t.duration() * f64::from(k) / 8.0);
        }
    }
    if let Ok(sc) = Scenario::from_robot("fuzz".into(), robot, Some(motions), &UrdfSettings::default(), &Default::default()) {
        for (_, t) in sc.motions() {
            let _ = sc.steps(t);
        }
        run_scenario(&sc);
    }
}

/// An MJCF for the arm, as `simulate --mjcf FILE --mode harvest` takes it:
/// load in MuJoCo, check its step and its joints and motors against the
/// arm, a few steps.
pub fn mjcf(data: &[u8]) {
    let Some(text) = text(data) else { return };
    let Ok(sc) = arm::scenario(
        &ArmParams::builtin(),
        &ArmParams::builtin(),
        LoadMode::Harvest,
        &Default::default(),
    ) else {
        return;
    };
    let Ok(model) = Model::from_xml_str(text, "fuzz.xml") else {
        return;
    };
    if sc.check_model_step(&model).is_err() {
        return;
    }
    if let Ok(mut eng) = MujocoEngine::new(&model, sc.trusted()) {
        step(&mut eng, &sc.motions()[0].1.start());
    }
}

/// Replays every file named on the command line, and every file in each
/// directory named (AFL's `README.txt` and dot-files skipped), through
/// `target`; a panic is reported with the file and fails the run.
pub fn replay(name: &str, target: fn(&[u8])) -> ExitCode {
    let mut files = Vec::new();
    for arg in std::env::args_os().skip(1) {
        let p = std::path::PathBuf::from(arg);
        if p.is_dir() {
            let Ok(rd) = std::fs::read_dir(&p) else {
                eprintln!("{name}: cannot read directory {}", p.display());
                return ExitCode::FAILURE;
            };
            let mut v: Vec<_> = rd
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|f| {
                    f.is_file()
                        && f.file_name().is_some_and(|n| {
                            let n = n.to_string_lossy();
                            !n.starts_with('.') && n != "README.txt"
                        })
                })
                .collect();
            v.sort();
            files.extend(v);
        } else {
            files.push(p);
        }
    }
    let mut failed = 0;
    for f in &files {
        let data = match std::fs::read(f) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("{name}: cannot read {}: {e}", f.display());
                return ExitCode::FAILURE;
            }
        };
        if std::panic::catch_unwind(|| target(&data)).is_err() {
            eprintln!("{name}: {} panicked", f.display());
            failed += 1;
        }
    }
    println!("{name}: replayed {} inputs, {failed} panicked", files.len());
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
