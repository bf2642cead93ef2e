//! The whole 6-DOF picking arm: with joints I to IV held (fixed), its
//! generated bond graph reproduces the two-joint model's trajectories to
//! round-off; with all six joints moving it passes the matched
//! verification; the checked-in files are what the generator writes.

use std::path::Path;

use armbond::arm::motions::Motion;
use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::six_dof::{self, SixDofParams};
use armbond::arm::{self};
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::compare::Tolerances;
use armbond::harness::engine;
use armbond::harness::verify::{self, Case, Comparison, DriveKind};
use armbond::robot::bondgraph::RobotGraph;

#[test]
fn held_base_joints_reproduce_the_two_joint_model_to_round_off() {
    let p = ArmParams::builtin();
    let six = SixDofParams::builtin();
    for mode in LoadMode::ALL {
        let two = arm::bondgraph::for_mode(&p, mode).unwrap();
        let held =
            RobotGraph::build(six_dof::robot(&p, &six, mode, true).unwrap(), p.gravity).unwrap();
        assert_eq!(held.robot.joint_names(), ["joint5", "joint6"]);
        assert_eq!(held.model.n_states(), two.model.n_states());
        let names = |g: &RobotGraph| -> Vec<String> {
            g.model.states().iter().map(|s| s.name.clone()).collect()
        };
        assert_eq!(
            names(&held),
            names(&two),
            "the same states, by the same rule"
        );
        let traj = Motion::Both.trajectory(&p);
        let c = arm::controller(&p);
        let run = |g: &RobotGraph| {
            let mut e = BondGraphEngine::new(
                g,
                Scheme::Fixed(p.simulation.integrator),
                p.simulation.timestep,
            )
            .unwrap();
            engine::run(&mut e, &traj, &c, 10, &Default::default()).unwrap()
        };
        let (a, b) = (run(&two), run(&held));
        let worst = |f: fn(&engine::Sample) -> &[f64]| {
            a.iter()
                .zip(&b)
                .flat_map(|(x, y)| {
                    f(x).iter()
                        .zip(f(y))
                        .map(|(u, v)| (u - v).abs())
                        .collect::<Vec<_>>()
                })
                .fold(0.0, f64::max)
        };
        let (dq, di, dtau) = (worst(|s| &s.q), worst(|s| &s.i), worst(|s| &s.tau));
        eprintln!(
            "{mode}: held 6-DOF vs two-joint: |dq| {dq:.1e} rad, |di| {di:.1e} A, |dtau| {dtau:.1e} N m"
        );
        assert!(
            dq < 1e-12 && di < 1e-11 && dtau < 1e-10,
            "{mode}: {dq:e} {di:e} {dtau:e}"
        );
    }
}

#[test]
fn all_six_joints_moving_pass_the_matched_verification() {
    let p = ArmParams::builtin();
    let six = SixDofParams::builtin();
    let s = six_dof::scenario(&p, &six, LoadMode::Harvest, &Default::default()).unwrap();
    assert_eq!(s.trusted().joints.len(), 6);
    let g = s.bond_graph();
    eprintln!("{}", g.describe());
    for drive in [DriveKind::Closed, DriveKind::Open] {
        let case = Case {
            model: s.name().to_owned(),
            motion: "all".into(),
            drive,
            comparison: Comparison::Matched,
        };
        let (r, traces) =
            verify::run_case(&s, &case, &Tolerances::builtin(), &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
        assert!(r.signals.iter().all(|x| x.pass), "no breach at all");
        // Every joint moved: the base joints through their strokes.
        let last = traces.mujoco.last().unwrap();
        for (k, j) in six.joints.iter().enumerate() {
            assert!(
                (last.q[k] - (j.start + j.stroke)).abs() < 0.05,
                "{}: {} vs {}",
                j.name,
                last.q[k],
                j.start + j.stroke
            );
        }
    }
}

#[test]
fn checked_in_six_dof_files_match_the_generator() {
    let p = ArmParams::builtin();
    let six = SixDofParams::builtin();
    let repo = |f: &str| Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf").join(f);
    for mode in LoadMode::ALL {
        let path = repo(&six_dof::file_name(&six, mode));
        let on_disk = std::fs::read_to_string(&path).unwrap();
        assert!(
            on_disk == six_dof::generate(&p, &six, mode, false),
            "{} is stale: run `armbond urdf`",
            path.display()
        );
    }
    let path = repo(&six_dof::drives_file_name(&six));
    assert!(
        std::fs::read_to_string(&path).unwrap() == six_dof::drives_toml(&p, &six),
        "{} is stale: run `armbond urdf`",
        path.display()
    );
}

#[test]
fn a_bad_six_dof_file_names_the_field() {
    let bad = six_dof::BUILTIN_TOML.replacen("unit = \"kg\"", "unit = \"g\"", 1);
    let err = SixDofParams::from_toml_str(&bad, Path::new("six.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("six.toml") && err.contains("joint1") && err.contains("mass"),
        "{err}"
    );
}
