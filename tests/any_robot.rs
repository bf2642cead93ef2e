//! Any fixed-base URDF: the hand-written robots of `tests/robots/` (an origin
//! with rpy, a skew axis, a prismatic joint, full inertia tensors, welded
//! links, a branching tree, damping, limits) read by [`Robot`], against
//! MuJoCo's own URDF importer: the mass matrix and the bias forces of the
//! generated bond graph and of armbond's MJCF equal MuJoCo's at random
//! poses, and the matched verification passes on each.

use std::path::{Path, PathBuf};

use armbond::harness::compare::Tolerances;
use armbond::harness::scenario::{Scenario, Setup, UrdfSettings};
use armbond::harness::trajectory::{RampedMove, Trajectory};
use armbond::harness::verify::{self, Comparison};
use armbond::mujoco::{Data, Model};
use armbond::robot::bondgraph::{JointStorage, RobotGraph};
use armbond::robot::{Integrator, Robot, SimOptions};
use nalgebra::{DMatrix, DVector};

const ROBOTS: [&str; 8] = [
    "rpy_origin",
    "skew_axis",
    "prismatic",
    "full_inertia",
    "fixed_links",
    "tree",
    "damping",
    "limits",
];

/// MuJoCo's URDF importer uses this gravity.
const G: f64 = 9.81;

fn path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/robots")
        .join(name)
}

mod common;
use common::Rng;

/// Joint accelerations of the bond graph at `q`, `qd`, zero currents, with
/// external joint torques `tau`.
fn qdd(g: &RobotGraph, q: &[f64], qd: &[f64], tau: &[f64]) -> DVector<f64> {
    let mut x = g.rest_state(q);
    for (k, j) in g.joints.iter().enumerate() {
        x[j.momentum_state] = qd[k] / j.momentum_factor;
    }
    let mut u = vec![0.0; g.model.n_inputs()];
    g.inputs_into(&vec![0.0; q.len()], tau, &mut u);
    let mut ws = g.model.workspace();
    let mut dx = vec![0.0; x.len()];
    g.model.evaluate(&mut ws, 0.0, &x, &u, &mut dx).unwrap();
    DVector::from_fn(q.len(), |k, _| {
        dx[g.joints[k].momentum_state] * g.joints[k].momentum_factor
    })
}

/// M and the bias `c + g + damping` of the bond graph.
fn bond_graph_dynamics(g: &RobotGraph, q: &[f64], qd: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
    let (m, bias, _) = bond_graph_dynamics_amplified(g, q, qd);
    (m, bias)
}

/// As [`bond_graph_dynamics`], with how much recovering `M^-1` column by
/// column as `qdd(e_c) - qdd(0)` amplifies the round-off of `qdd`: each
/// accelerations vector carries round-off relative to its own size, so
/// the difference's relative error grows by `|qdd(0)| / |difference|`.
fn bond_graph_dynamics_amplified(
    g: &RobotGraph,
    q: &[f64],
    qd: &[f64],
) -> (DMatrix<f64>, DVector<f64>, f64) {
    let n = q.len();
    let zero = vec![0.0; n];
    let free = qdd(g, q, qd, &zero);
    let mut minv = DMatrix::zeros(n, n);
    let mut amplification = 1.0f64;
    for c in 0..n {
        let mut tau = zero.clone();
        tau[c] = 1.0;
        let col = qdd(g, q, qd, &tau) - &free;
        amplification = amplification.max(free.amax() / col.amax());
        minv.set_column(c, &col);
    }
    let m = minv.try_inverse().unwrap();
    let bias = -(&m * free);
    (m, bias, amplification)
}

/// M and `qfrc_bias - qfrc_passive` of a MuJoCo model, in the robot's joint order.
fn mujoco_dynamics(
    model: &Model,
    joints: &[String],
    q: &[f64],
    qd: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    let mut d = Data::new(model);
    let dofs: Vec<usize> = joints
        .iter()
        .map(|j| {
            let id = model.joint_id(j).unwrap();
            d.qpos_mut()[model.joint_qpos_adr(id)] = 0.0;
            model.joint_dof_adr(id)
        })
        .collect();
    for (k, j) in joints.iter().enumerate() {
        let id = model.joint_id(j).unwrap();
        d.qpos_mut()[model.joint_qpos_adr(id)] = q[k];
        d.qvel_mut()[dofs[k]] = qd[k];
    }
    d.forward().unwrap();
    let full = d.full_mass_matrix();
    let nv = model.nv();
    let n = joints.len();
    let m = DMatrix::from_fn(n, n, |r, c| full[dofs[r] * nv + dofs[c]]);
    let bias = DVector::from_fn(n, |r, _| d.qfrc_bias()[dofs[r]] - d.qfrc_passive()[dofs[r]]);
    (m, bias)
}

fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).abs().max() / b.abs().max().max(1e-3)
}

#[test]
fn each_robot_matches_mujocos_own_urdf_import() {
    let mut rng = Rng(0x9E3779B97F4A7C15);
    for name in ROBOTS {
        let file = path(&format!("{name}.urdf"));
        let robot = Robot::from_urdf_file(&file, None).unwrap();
        let joints = robot.joint_names();
        let theirs = Model::from_file(&file).expect("MuJoCo imports the URDF");
        let options = SimOptions {
            model_name: name.into(),
            timestep: 1e-3,
            integrator: Integrator::Rk4,
            gravity: G,
            implicit: Vec::new(),
        };
        let ours = Model::from_xml_str(
            &armbond::robot::mjcf::write(&robot, &options),
            &format!("{name}.xml"),
        )
        .unwrap();
        let graph = RobotGraph::build(robot.clone(), G).unwrap();
        // (bond graph vs our MJCF, our MJCF vs MuJoCo's import), over M and bias.
        let (mut ours_bg, mut ours_theirs, mut frames) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..20 {
            let q = rng.pose(&robot);
            let qd: Vec<f64> = joints.iter().map(|_| (rng.next() - 0.5) * 4.0).collect();
            let (mt, bt) = mujoco_dynamics(&theirs, &joints, &q, &qd);
            let (mb, bb) = bond_graph_dynamics(&graph, &q, &qd);
            let (mo, bo) = mujoco_dynamics(&ours, &joints, &q, &qd);
            ours_bg = ours_bg.max(rel(&mb, &mo)).max(relv(&bb, &bo));
            ours_theirs = ours_theirs.max(rel(&mo, &mt)).max(relv(&bo, &bt));
            frames = frames.max(frame_error(&robot, &theirs, &joints, &q));
        }
        // The body frames of robot::kinematics equal MuJoCo's own import's
        // (every moving body keeps its name there; welded ones it fuses).
        assert!(frames < 1e-12, "{name}: body frames differ by {frames:e}");
        eprintln!(
            "{name}: {} joints, {} bodies; bond graph vs our MJCF {ours_bg:.1e}; our MJCF vs MuJoCo's URDF import {ours_theirs:.1e}",
            joints.len(),
            robot.bodies.len()
        );
        assert!(ours_bg < 1e-12, "{name}: bond graph vs MJCF {ours_bg:e}");
        // MuJoCo diagonalises a full inertia tensor with its own iterative
        // solver (mju_eig3, stopping at 1e-12 on the off-diagonal terms), so
        // its principal axes carry an error of about 1e-12 / (eigenvalue gap);
        // full_inertia.urdf has gaps near 2e-3 kg m^2, hence 1e-10 to 1e-9.
        // The importer also fuses fixed_links' welded tool (its inertial
        // frame turned 0.4 rad) into l2 and diagonalises the sum the same
        // way. armbond diagonalises with nalgebra's symmetric eigensolver
        // (to round-off) and writes diaginertia, which MuJoCo takes as given.
        let bound = if matches!(name, "full_inertia" | "fixed_links") {
            2e-9
        } else {
            1e-12
        };
        assert!(
            ours_theirs < bound,
            "{name}: our MJCF vs MuJoCo's import {ours_theirs:e}"
        );
    }
}

/// Largest difference between the world position and orientation of every
/// moving body from [`Robot::body_frames`] and from MuJoCo at `q`.
fn frame_error(robot: &Robot, model: &Model, joints: &[String], q: &[f64]) -> f64 {
    let mut d = Data::new(model);
    for (k, j) in joints.iter().enumerate() {
        let id = model.joint_id(j).unwrap();
        d.qpos_mut()[model.joint_qpos_adr(id)] = q[k];
    }
    d.forward().unwrap();
    let ours = robot.body_frames(q);
    let mut worst = 0.0f64;
    for (b, body) in robot.bodies.iter().enumerate() {
        if body.joint.is_none() {
            continue;
        }
        let id = model.body_id(&body.name).unwrap();
        let (o, r) = &ours[b];
        for k in 0..3 {
            worst = worst.max((d.xpos()[3 * id + k] - o[k]).abs());
            for c in 0..3 {
                worst = worst.max((d.xmat()[9 * id + 3 * k + c] - r[(k, c)]).abs());
            }
        }
    }
    worst
}

fn relv(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).abs().max() / b.abs().max().max(1e-3)
}

fn verify_all(s: &Scenario) {
    let tol = Tolerances::builtin();
    for case in verify::matrix(s, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(s, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
        // Under the shared controller both engines stay inside the limits;
        // an open-loop replay whose round-off grows may wander out of them.
        if case.drive == verify::DriveKind::Closed {
            assert!(
                r.limit_violation.is_none(),
                "{}: {:?}",
                r.name,
                r.limit_violation
            );
        }
    }
}

#[test]
fn matched_verification_passes_on_each_robot_with_rk4() {
    for name in ROBOTS {
        let s = Scenario::from_urdf(
            &path(&format!("{name}.urdf")),
            None,
            &UrdfSettings::default(),
            &Default::default(),
        )
        .unwrap();
        verify_all(&s);
    }
}

#[test]
fn matched_verification_passes_with_euler_where_there_is_no_damping() {
    // MuJoCo's Euler integrates joint damping implicitly, the bond graph's
    // semi-implicit Euler explicitly: with damping only RK4 matches.
    for name in ROBOTS.iter().filter(|n| **n != "damping") {
        let s = Scenario::from_urdf(
            &path(&format!("{name}.urdf")),
            None,
            &UrdfSettings {
                integrator: Integrator::Euler,
                ..Default::default()
            },
            &Default::default(),
        )
        .unwrap();
        verify_all(&s);
    }
}

#[test]
fn a_drive_file_puts_a_dc_motor_on_one_joint_and_a_torque_source_on_the_other() {
    let s = Scenario::from_urdf(
        &path("rpy_origin.urdf"),
        Some(&path("drives.toml")),
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    assert!(s.trusted().joints[0].drive.is_some() && s.trusted().joints[1].drive.is_none());
    // The fastest drive mode sets the default step below 1 ms.
    assert!(s.options().timestep < 1e-3, "{}", s.options().timestep);
    let g = s.bond_graph();
    assert!(g.joints[0].current_state.is_some() && g.joints[1].current_state.is_none());
    let model = s.mujoco_model();
    assert_eq!((model.nu(), model.na()), (2, 1));
    verify_all(&s);
}

#[test]
fn the_storage_rule_is_reported_per_joint() {
    // rpy_origin's first link turns about its own z axis: its I3 carries the
    // joint speed; its second joint's axis is not a principal axis of l2
    // in general position of j1, so it needs the unit pair... unless l2's z
    // is the joint axis, which it is: every link here turns about its z.
    let g = RobotGraph::build(
        Robot::from_urdf_file(&path("rpy_origin.urdf"), None).unwrap(),
        G,
    )
    .unwrap();
    assert_eq!(g.joints[0].storage, JointStorage::Body);
    // The prismatic carriage moves along world z: its m_vz is the joint speed.
    let g = RobotGraph::build(
        Robot::from_urdf_file(&path("prismatic.urdf"), None).unwrap(),
        G,
    )
    .unwrap();
    assert_eq!(g.joints[0].storage, JointStorage::Body);
    let names: Vec<&str> = g.model.states().iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&"carriage.m_vz"), "{names:?}");
    // The tree's fingers turn about y of a wrist that rolls about z: a
    // finger's principal y component is its own speed only.
    let g = RobotGraph::build(Robot::from_urdf_file(&path("tree.urdf"), None).unwrap(), G).unwrap();
    assert!(g.describe().contains("finger_a_joint"), "{}", g.describe());
}

#[test]
fn welded_links_are_kept_and_massless_frames_dropped() {
    let r = Robot::from_urdf_file(&path("fixed_links.urdf"), None).unwrap();
    let names: Vec<&str> = r.bodies.iter().map(|b| b.name.as_str()).collect();
    // base_link is welded to the world (static), flange is a massless frame.
    assert_eq!(names, ["l1", "l2", "tool"]);
    assert_eq!(r.bodies[2].parent, Some(1));
    assert!(r.bodies[2].joint.is_none());
}

#[test]
fn default_sweeps_stay_inside_the_limits_and_a_trajectory_outside_is_refused() {
    let s = Scenario::from_urdf(
        &path("limits.urdf"),
        None,
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    for (name, t) in s.motions() {
        t.check_limits(s.trusted())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let outside = Trajectory {
        joints: vec![
            RampedMove {
                start: 0.5,
                stroke: 1.0,
                duration: 2.0,
                ramp: 0.5,
            },
            RampedMove {
                start: 0.0,
                stroke: 0.0,
                duration: 2.0,
                ramp: 0.5,
            },
        ],
    };
    let err = Scenario::new(
        Setup {
            name: "limits".into(),
            motions: vec![("out".into(), outside)],
            mujoco: Default::default(),
            motors: Default::default(),
            ..s.setup().clone()
        },
        &Default::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("`j1`") && err.contains("outside its limits"),
        "{err}"
    );
}

/// A slow joint (a PR2-like torso lift at 0.013 m/s) sets the length of
/// its own sweep and of `all_joints`, not of every other joint's sweep.
#[test]
fn a_slow_joint_lengthens_its_own_sweep_and_all_joints_only() {
    use armbond::harness::trajectory::{SWEEP_DURATION, SWEEP_RAMP, default_sweeps};
    let urdf = r#"<robot name="torso"><link name="base"/>
<link name="torso"><inertial><mass value="10"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
<link name="arm"><inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
<joint name="lift" type="prismatic"><parent link="base"/><child link="torso"/><axis xyz="0 0 1"/>
<limit lower="0" upper="0.31" effort="10000" velocity="0.013"/></joint>
<joint name="shoulder" type="revolute"><parent link="torso"/><child link="arm"/><axis xyz="0 0 1"/>
<limit lower="-2" upper="2" effort="100" velocity="3"/></joint></robot>"#;
    let robot = Robot::from_urdf_str(urdf, Path::new("torso.urdf"), None).unwrap();
    let sweeps = default_sweeps(&robot);
    let length = |name: &str| {
        let (_, t) = sweeps.iter().find(|(n, _)| n == name).unwrap();
        t.duration()
    };
    // The lift: 0.0775 m (a quarter of its range) at 0.0065 m/s.
    let lift = SWEEP_RAMP + 0.25 * 0.31 / (0.5 * 0.013);
    assert!((length("lift") - lift).abs() < 1e-12, "{}", length("lift"));
    assert_eq!(length("shoulder"), SWEEP_DURATION);
    assert_eq!(length("all_joints"), length("lift"));
    // The shoulder's sweep holds the lift where it starts, for as long.
    let (_, t) = sweeps.iter().find(|(n, _)| n == "shoulder").unwrap();
    assert_eq!(t.joints[0].stroke, 0.0);
    assert_eq!(t.joints[0].duration, SWEEP_DURATION);
}

#[test]
fn a_one_percent_mass_error_fails_open_loop_beyond_round_off_growth() {
    // fixed_links is a double pendulum: its open-loop replay amplifies
    // round-off (the unperturbed cases pass only as `pass~`), yet a model
    // error of 1 % must still fail, open loop and closed, and not be
    // explained away as growth.
    let s = Scenario::from_urdf(
        &path("fixed_links.urdf"),
        None,
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    let mut setup = s.setup().clone();
    setup.candidate.bodies[1].mass *= 1.01;
    let wrong = Scenario::new(setup, &Default::default()).unwrap();
    let tol = Tolerances::builtin();
    for case in verify::matrix(&wrong, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(&wrong, &case, &tol, &Default::default()).unwrap();
        assert!(!r.pass, "{}", verify::table(std::slice::from_ref(&r)));
        let (signal, t) = r.failures()[0];
        assert!(t < 0.5, "{}: {signal} first at {t}", r.name);
        // Against MuJoCo's own perturbed run: the replay's, or the closed
        // loop's (which the controller holds at round-off size).
        assert!(
            r.signals
                .iter()
                .any(|x| x.within_roundoff_growth == Some(false)),
            "{}",
            r.name
        );
        if case.drive == verify::DriveKind::Closed {
            assert_eq!(r.horizon, None, "{}: the loop holds", r.name);
        }
    }
}

/// A serial chain of `n` identical links with alternating hinge axes (z,
/// y, z, ...), each link 0.1 m along x with a full-ish inertia.
fn chain_urdf(n: usize) -> String {
    let mut s = String::from(r#"<robot name="chain"><link name="l0"/>"#);
    for k in 1..=n {
        let axis = if k % 2 == 0 { "0 1 0" } else { "0 0 1" };
        let origin = if k == 1 { "0 0 0" } else { "0.1 0 0" };
        s.push_str(&format!(
            r#"<link name="l{k}"><inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="0.5"/>
<inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/></inertial></link>
<joint name="j{k}" type="continuous"><parent link="l{}"/><child link="l{k}"/>
<origin xyz="{origin}" rpy="0 0 0"/><axis xyz="{axis}"/></joint>"#,
            k - 1
        ));
    }
    s.push_str("</robot>");
    s
}

#[test]
fn the_recursive_graph_grows_linearly_and_the_jacobian_one_quadratically() {
    use armbond::robot::bondgraph::GraphForm;
    let bonds = |n: usize, form: GraphForm| {
        let r = Robot::from_urdf_str(&chain_urdf(n), Path::new("chain.urdf"), None).unwrap();
        RobotGraph::build_form(r, G, form).unwrap().n_bonds()
    };
    let (r8, r16, r32) = (
        bonds(8, GraphForm::Recursive),
        bonds(16, GraphForm::Recursive),
        bonds(32, GraphForm::Recursive),
    );
    let (j8, j16) = (
        bonds(8, GraphForm::Jacobian),
        bonds(16, GraphForm::Jacobian),
    );
    eprintln!("bonds: recursive 8/16/32: {r8} {r16} {r32}; jacobian 8/16: {j8} {j16}");
    // Linear: every body past the first few (whose moduli are sparser,
    // being near the base's axes) adds the same number of bonds.
    let (per8, per16) = ((r16 - r8) as f64 / 8.0, (r32 - r16) as f64 / 16.0);
    assert!(
        (per16 - per8).abs() <= 0.05 * per8,
        "bonds per body {per8} then {per16}"
    );
    // Quadratic: the Jacobian form more than triples.
    assert!(j16 as f64 >= 3.0 * j8 as f64);
}

#[test]
fn the_recursive_and_jacobian_forms_give_the_same_dynamics() {
    use armbond::robot::bondgraph::GraphForm;
    let mut rng = Rng(0x1234_5678_9ABC_DEF1);
    let mut files: Vec<(String, String)> = ROBOTS
        .iter()
        .map(|n| {
            let f = path(&format!("{n}.urdf"));
            (n.to_string(), std::fs::read_to_string(f).unwrap())
        })
        .collect();
    files.push(("chain8".into(), chain_urdf(8)));
    for (name, text) in files {
        let robot = Robot::from_urdf_str(&text, Path::new("r.urdf"), None).unwrap();
        let rec = RobotGraph::build_form(robot.clone(), G, GraphForm::Recursive).unwrap();
        let jac = RobotGraph::build_form(robot.clone(), G, GraphForm::Jacobian).unwrap();
        let (mut worst, mut bound) = (0.0f64, 0.0f64);
        let mut cond = 1.0f64;
        for _ in 0..10 {
            let q = rng.pose(&robot);
            let qd: Vec<f64> = q.iter().map(|_| (rng.next() - 0.5) * 4.0).collect();
            let (ma, ba, amp_a) = bond_graph_dynamics_amplified(&rec, &q, &qd);
            let (mb, bb, amp_b) = bond_graph_dynamics_amplified(&jac, &q, &qd);
            let err = rel(&ma, &mb).max(relv(&ba, &bb));
            let sv = mb.clone().singular_values();
            let c = sv.max() / sv.min();
            // Each engine solves M qdd = tau - b and the test inverts M^-1
            // back: both lose about cond(M) epsilons, times what recovering
            // M^-1 by differences of accelerations amplifies.
            let b = 64.0 * f64::EPSILON * c * amp_a.max(amp_b);
            worst = worst.max(err / b);
            bound = bound.max(b);
            cond = cond.max(c);
        }
        eprintln!(
            "{name}: recursive {} bonds, jacobian {} bonds, dynamics agree to {worst:.2} of the bound (cond(M) up to {cond:.1e}, bound up to {bound:.1e})",
            rec.n_bonds(),
            jac.n_bonds()
        );
        assert!(
            worst < 1.0,
            "{name}: the forms differ by {worst:.2} times the round-off bound"
        );
    }
}

#[test]
fn a_trajectory_file_gives_the_motions_and_bad_ones_name_the_joint() {
    let s = Scenario::from_files(
        &path("tree.urdf"),
        None,
        Some(&path("tree_motions.toml")),
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    let names: Vec<&str> = s.motions().iter().map(|m| m.0.as_str()).collect();
    assert_eq!(names, ["grasp", "release"]);
    let grasp = s.motion("grasp").unwrap();
    assert!((grasp.end()[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    // Joints a motion does not list hold still.
    let release = s.motion("release").unwrap();
    assert!((release.joints[1].stroke - (-0.8)).abs() < 1e-15);
    assert_eq!(
        (release.joints[0].stroke, release.joints[2].stroke),
        (0.0, 0.0)
    );
    verify_all(&s);

    let dir = std::env::temp_dir().join(format!("armbond-traj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(path("tree_motions.toml")).unwrap();
    for (bad, expect) in [
        (
            text.replace("finger_b_joint", "finger_c_joint"),
            "finger_c_joint",
        ),
        (
            text.replacen("unit = \"rad\"", "unit = \"m\"", 1),
            "finger_a_joint",
        ),
        (
            text.replacen("value = 0.6", "value = 2.5", 1),
            "outside its limits",
        ),
        (
            text.replacen("value = 0.5, unit = \"s\"", "value = 1.5, unit = \"s\"", 1),
            "ramp",
        ),
    ] {
        let f = dir.join("bad.toml");
        std::fs::write(&f, bad).unwrap();
        let err = Scenario::from_files(
            &path("tree.urdf"),
            None,
            Some(&f),
            &UrdfSettings::default(),
            &Default::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains(expect), "{expect}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn euler_with_damping_is_refused_with_the_reason() {
    let err = Scenario::from_urdf(
        &path("damping.urdf"),
        None,
        &UrdfSettings {
            integrator: Integrator::Euler,
            ..Default::default()
        },
        &Default::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("`j1`") && err.contains("RK4"), "{err}");
}

#[test]
fn the_mass_matrix_diagonal_alone_is_the_whole_matrixs_diagonal_to_the_bit() {
    // `mjcf` and the default step read only the diagonal; computing it
    // alone is O(bodies x joints) instead of O(bodies x joints^2).
    let mut rng = common::Rng(0x9E3779B97F4A7C15);
    let robots = arm_and_test_robots();
    for robot in &robots {
        for _ in 0..20 {
            let q = rng.pose(robot);
            let m = robot.mass_matrix(&q);
            let d = robot.mass_matrix_diagonal(&q);
            for (k, dk) in d.iter().enumerate() {
                assert_eq!(
                    dk.to_bits(),
                    m[(k, k)].to_bits(),
                    "{} joint {k}",
                    robot.name
                );
            }
        }
    }
}

#[test]
fn the_mass_matrix_product_is_the_matrix_times_the_vector() {
    // The plausibility check multiplies `M(q) qdd` 400 times per motion;
    // the product alone is O(bodies x joints). A bug that dropped a body,
    // a component or the rotors, or transposed a Jacobian, departs by far
    // more than the rounding of a reordered sum. The scale is the bound
    // every body's share obeys, |(J^T I J v)_k| <= sqrt(M_kk v^T M v)
    // (Cauchy-Schwarz in the inertia's metric), so cancellation between
    // bodies cannot make a correct sum look wrong; rounding is then about
    // (joints + 6 bodies) x 1.1e-16 of it, and the bound is 1e-12.
    let mut rng = common::Rng(0x2545F4914F6CDD1D);
    let robots = arm_and_test_robots();
    for robot in &robots {
        let n = robot.joints.len();
        for _ in 0..20 {
            let q = rng.pose(robot);
            let v: Vec<f64> = rng.pose(robot).iter().map(|x| x - 0.1).collect();
            let m = robot.mass_matrix(&q);
            let got = robot.mass_matrix_times(&q, &v);
            let want = &m * nalgebra::DVector::from_column_slice(&v);
            let energy = want.dot(&nalgebra::DVector::from_column_slice(&v));
            assert!(energy > 0.0, "{}", robot.name);
            assert_eq!(got.len(), n);
            for (k, gk) in got.iter().enumerate() {
                let want = want[k];
                let scale = (m[(k, k)] * energy).sqrt();
                assert!(
                    (gk - want).abs() <= 1e-12 * scale,
                    "{} joint {k}: {gk} against {want}",
                    robot.name
                );
            }
        }
    }
}

#[test]
fn gravity_torques_from_subtree_moments_are_the_jacobians_sum() {
    // The controller's gravity compensation asks for `g(q)` at every step:
    // it sums subtree masses and first moments (O(bodies)) where the
    // definition is `sum over bodies of m g Jz` (O(bodies x joints)). A
    // subtree gathered into the wrong body, a lever arm from the wrong
    // anchor, a prismatic joint taken as revolute or a follower's share
    // dropped or not scaled departs by a body's whole term; reordered sums
    // round differently, by about bodies x 1.1e-16 of the sum of the
    // terms' magnitudes, which is the scale here.
    let mut rng = common::Rng(0x6A09E667F3BCC909);
    let mut robots = arm_and_test_robots();
    robots.push(Robot::from_urdf_file(&path("mimic.urdf"), None).unwrap());
    assert!(robots.iter().any(|r| !r.followers.is_empty()));
    assert!(robots.iter().any(|r| {
        r.joints
            .iter()
            .any(|j| j.kind == armbond::robot::JointKind::Prismatic)
    }));
    let gravity = 9.81;
    for robot in &robots {
        let n = robot.joints.len();
        for _ in 0..20 {
            let q = rng.pose(robot);
            let mut got = vec![f64::NAN; n];
            robot.gravity_torques(&q, gravity, &mut got);
            let mut jac = vec![0.0; robot.n_jacobian_entries()];
            robot.jacobians(&q, &mut jac);
            for (k, gk) in got.iter().enumerate() {
                let terms = robot
                    .bodies
                    .iter()
                    .enumerate()
                    .map(|(b, body)| body.mass * gravity * jac[robot.jacobian_entry(b, 2, k)]);
                let want: f64 = terms.clone().sum();
                let scale: f64 = terms.map(f64::abs).sum();
                assert!(
                    (gk - want).abs() <= 1e-12 * scale,
                    "{} joint {k}: {gk} against {want} (terms of magnitude {scale})",
                    robot.name
                );
            }
        }
    }
}

/// The built-in arm (harvest load) and the hand-written robots of
/// [`ROBOTS`].
fn arm_and_test_robots() -> Vec<Robot> {
    let arm = armbond::arm::robot(
        &armbond::arm::params::ArmParams::builtin(),
        armbond::arm::params::LoadMode::Harvest,
    )
    .unwrap();
    let mut robots = vec![arm];
    for name in ROBOTS {
        robots.push(Robot::from_urdf_file(&path(&format!("{name}.urdf")), None).unwrap());
    }
    robots
}
