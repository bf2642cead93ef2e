//! Mimic joints (`<mimic joint multiplier offset>`): read as followers of an
//! independent joint, exact in the bond graph (the follower's flow is a
//! transformer of its leader's, with no state of its own), an equality
//! constraint in MuJoCo, whose softness the harness extrapolates away
//! (`compare::classify_softness`). `tests/robots/mimic.urdf` has a follower
//! under its own leader, a chain of mimics and a gripper's second finger;
//! the Panda of example-robot-data has one mimic finger.

mod common;

use std::path::{Path, PathBuf};

use armbond::harness::analysis::{inverse_dynamics, inverse_max_relative};
use armbond::harness::compare::Tolerances;
use armbond::harness::scenario::{CaseEnergy, Scenario, Setup, UrdfSettings};
use armbond::harness::verify::{self, Comparison, DriveKind};
use armbond::robot::{Robot, RobotError};
use common::{Rng, published};

fn mimic_urdf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/mimic.urdf")
}

fn scenario(path: &Path) -> Scenario {
    Scenario::from_urdf(path, None, &UrdfSettings::default(), &Default::default()).unwrap()
}

#[test]
fn mimic_joints_are_read_as_followers_with_chains_resolved_and_the_leader_narrowed() {
    let r = Robot::from_urdf_file(&mimic_urdf(), None).unwrap();
    assert_eq!(r.joint_names(), ["shoulder", "finger_l"]);
    let f: Vec<(&str, &str, f64, f64)> = r
        .followers
        .iter()
        .map(|f| {
            (
                f.joint.name.as_str(),
                r.joints[f.leader].name.as_str(),
                f.multiplier,
                f.offset,
            )
        })
        .collect();
    // tip = 2 elbow - 0.1 = 2 (-0.5 shoulder + 0.2) - 0.1.
    assert_eq!(
        f,
        [
            ("elbow", "shoulder", -0.5, 0.2),
            ("tip", "shoulder", -1.0, 2.0 * 0.2 - 0.1),
            ("finger_r", "finger_l", 1.0, 0.0),
        ]
    );
    // The elbow's limits [-0.5, 0.9] allow the shoulder [-1.4, 1.4] of its [-1.5, 1.5].
    let (lo, hi) = r.joints[0].limits.unwrap();
    assert!(
        (lo + 1.4).abs() < 1e-15 && (hi - 1.4).abs() < 1e-15,
        "{lo} {hi}"
    );
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("narrowed") && n.contains("elbow")),
        "{:?}",
        r.notes
    );
}

/// The centre of mass of every body in the world at `q`.
fn centres(r: &Robot, q: &[f64]) -> Vec<nalgebra::Vector3<f64>> {
    r.body_frames(q)
        .iter()
        .zip(&r.bodies)
        .map(|((o, rot), b)| o + rot * b.com)
        .collect()
}

#[test]
fn the_jacobian_of_a_mimic_robot_is_the_derivative_of_its_centres_of_mass() {
    // Central differences of every body's centre of mass along each
    // independent coordinate: the follower's columns, times the
    // multiplier, are folded into the leader's, which is on the same path
    // for the elbow and the tip.
    let r = Robot::from_urdf_file(&mimic_urdf(), None).unwrap();
    let n = r.joints.len();
    let mut rng = Rng(7);
    let mut jac = vec![0.0; r.n_jacobian_entries()];
    for _ in 0..5 {
        let q = rng.pose(&r);
        r.jacobians(&q, &mut jac);
        for k in 0..n {
            let h = 1e-6;
            let (mut up, mut down) = (q.clone(), q.clone());
            up[k] += h;
            down[k] -= h;
            let (cu, cd) = (centres(&r, &up), centres(&r, &down));
            for b in 0..r.bodies.len() {
                let fd = (cu[b] - cd[b]) / (2.0 * h);
                for c in 0..3 {
                    let j = jac[r.jacobian_entry(b, c, k)];
                    assert!(
                        (j - fd[c]).abs() < 1e-8,
                        "body {} component {c} joint {k}: {j} against {}",
                        r.bodies[b].name,
                        fd[c]
                    );
                }
            }
        }
    }
}

#[test]
fn the_mjcf_holds_each_follower_by_an_equality_and_gives_it_no_actuator() {
    let s = scenario(&mimic_urdf());
    let mjcf = s.mjcf();
    assert_eq!(mjcf.matches("<joint joint1=").count(), 3, "{mjcf}");
    assert!(
        mjcf.contains(r#"joint1="elbow" joint2="shoulder" polycoef="0.2 -0.5 0 0 0""#),
        "{mjcf}"
    );
    assert!(
        !mjcf.contains(r#"joint="elbow""#),
        "no actuator on a follower: {mjcf}"
    );
    let m = s.mujoco_model();
    assert_eq!((m.nq(), m.nu()), (5, 2));
}

/// Every case of `s` in the given comparisons passes; returns the results.
fn verify_all(s: &Scenario, comparisons: &[Comparison]) -> Vec<verify::CaseResult> {
    let tol = Tolerances::builtin();
    verify::matrix(s, comparisons)
        .iter()
        .map(|case| {
            let (r, _) = verify::run_case(s, case, &tol, &Default::default()).unwrap();
            assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
            r
        })
        .collect()
}

#[test]
fn a_robot_with_mimic_joints_verifies_against_mujoco_extrapolated_to_exact_constraints() {
    let s = scenario(&mimic_urdf());
    let results = verify_all(&s, &[Comparison::Matched, Comparison::Reference]);
    let tol = Tolerances::builtin();
    for r in &results {
        // The follower's damping and friction are booked to the leader's
        // account and the ledger closes.
        if let CaseEnergy::Robot(e) = &r.energy {
            assert!(e.relative_residual.abs() < 1e-9, "{}: {e}", r.name);
        }
        // Where a signal is over tolerance against MuJoCo's own run, every
        // signal has its softness measured, and in a closed loop MuJoCo
        // extrapolated to exact constraints is within the plain tolerance
        // of the bond graph: the extrapolation leaves round-off, not a band.
        if r.signals.iter().all(|x| x.pass) {
            assert!(r.signals.iter().all(|x| x.constraint_softness.is_none()));
            continue;
        }
        for sig in &r.signals {
            let soft = sig.constraint_softness.expect("measured");
            let residual = sig.softness_residual.expect("measured");
            assert!(soft.is_finite() && residual.is_finite());
            if r.case.drive == DriveKind::Closed && r.case.comparison == Comparison::Matched {
                let kind = sig.signal.split('.').next().unwrap();
                let t = &tol.matched[kind];
                assert!(
                    residual <= t.abs + t.rel * sig.tolerance_max.max(1.0),
                    "{} {}: {residual:e} after extrapolation",
                    r.name,
                    sig.signal
                );
            }
        }
    }
    // The constraints do yield in MuJoCo: without the extrapolation some
    // signal of some case would be over its tolerance.
    assert!(
        results.iter().any(|r| r.signals.iter().any(|s| !s.pass)),
        "MuJoCo's soft constraints should show"
    );
    let shoulder = results
        .iter()
        .find(|r| r.name.contains("shoulder-closed-matched"))
        .unwrap();
    if let CaseEnergy::Robot(e) = &shoulder.energy {
        assert!(e.joints[0].friction_loss > 0.0, "{e}");
    }
}

#[test]
fn inverse_dynamics_of_a_mimic_robot_agree_with_mj_inverse_projected_on_the_leaders() {
    let s = scenario(&mimic_urdf());
    let rows = inverse_dynamics(&s, "all_joints", 10, &Default::default()).unwrap();
    let rel = inverse_max_relative(&rows);
    assert!(rel < 1e-12, "{rel:e}");
}

#[test]
fn a_one_percent_error_in_a_follower_link_fails_verification() {
    let s = scenario(&mimic_urdf());
    let mut setup: Setup = s.setup().clone();
    let tip = setup
        .candidate
        .bodies
        .iter()
        .position(|b| b.name == "tip")
        .unwrap();
    setup.candidate.bodies[tip].mass *= 1.01;
    let wrong = Scenario::new(setup, &Default::default()).unwrap();
    let case = verify::matrix(&wrong, &[Comparison::Matched])
        .into_iter()
        .find(|c| c.motion == "shoulder" && c.drive == DriveKind::Closed)
        .unwrap();
    let (r, _) =
        verify::run_case(&wrong, &case, &Tolerances::builtin(), &Default::default()).unwrap();
    assert!(!r.pass, "{}", verify::table(std::slice::from_ref(&r)));
    assert!(
        !verify::failure_lines(&r).is_empty()
            && verify::failure_lines(&r)[0].contains("extrapolated to exact constraints"),
        "{:?}",
        verify::failure_lines(&r)
    );
}

#[test]
fn panda_with_its_mimic_finger_verifies_and_its_inverse_dynamics_agree() {
    let s = scenario(&published("panda_description/urdf/panda.urdf"));
    assert_eq!(s.trusted().joints.len(), 8);
    assert_eq!(s.trusted().followers.len(), 1);
    // The matched cases, verify's default.
    let results = verify_all(&s, &[Comparison::Matched]);
    let worst = results
        .iter()
        .filter(|r| r.case.drive == DriveKind::Closed && r.case.comparison == Comparison::Matched)
        .flat_map(|r| &r.signals)
        .filter(|x| x.signal.starts_with("q."))
        .map(|x| x.softness_residual.unwrap_or(x.max_abs))
        .fold(0.0, f64::max);
    eprintln!("panda: worst closed-loop matched |dq| after extrapolation {worst:.2e} rad");
    assert!(worst < 1e-11, "{worst:e}");
    let rows = inverse_dynamics(&s, "all_joints", 10, &Default::default()).unwrap();
    let rel = inverse_max_relative(&rows);
    assert!(rel < 1e-9, "{rel:e}");
}

fn error_of(urdf: &str) -> (String, String) {
    match Robot::from_urdf_str(urdf, Path::new("m.urdf"), None) {
        Err(RobotError::Element {
            element, message, ..
        }) => (element, message),
        other => panic!("{other:?}"),
    }
}

/// `mimic.urdf` with its `<mimic .../>` elements replaced.
fn with_mimics(elbow: &str, tip: &str) -> String {
    std::fs::read_to_string(mimic_urdf())
        .unwrap()
        .replace(
            r#"<mimic joint="shoulder" multiplier="-0.5" offset="0.2"/>"#,
            elbow,
        )
        .replace(
            r#"<mimic joint="elbow" multiplier="2" offset="-0.1"/>"#,
            tip,
        )
}

#[test]
fn a_mimic_loop_a_missing_leader_and_a_zero_multiplier_are_refused_naming_the_joint() {
    let (el, msg) = error_of(&with_mimics(
        r#"<mimic joint="tip"/>"#,
        r#"<mimic joint="elbow"/>"#,
    ));
    assert_eq!(el, "joint \"elbow\"");
    assert!(msg.contains("loop"), "{msg}");
    // A leader the file does not have is ignored (tests/bad_inputs.rs);
    // one that moves no mass and is dropped is refused naming it.
    let robot = Robot::from_urdf_str(
        &with_mimics(r#"<mimic joint="wrist"/>"#, ""),
        Path::new("m.urdf"),
        None,
    )
    .unwrap();
    assert!(robot.joint_index("elbow").is_some(), "elbow is independent");
    let (el, msg) = error_of(&with_mimics(
        r#"<mimic joint="shoulder" multiplier="0"/>"#,
        "",
    ));
    assert_eq!(el, "joint \"elbow\"");
    assert!(msg.contains("fixed"), "{msg}");
    // No shoulder position keeps the elbow within [-0.5, 0.9] if it is
    // offset by 5.
    let (el, msg) = error_of(&with_mimics(
        r#"<mimic joint="shoulder" multiplier="-0.5" offset="5"/>"#,
        "",
    ));
    assert_eq!(el, "joint \"elbow\"");
    assert!(msg.contains("within its own"), "{msg}");
}

#[test]
fn a_drive_for_a_mimic_joint_is_refused_naming_its_leader() {
    let dir = common::temp_dir("mimic_drive");
    let drives = dir.join("drives.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/drives.toml"),
    )
    .unwrap();
    let first = text
        .lines()
        .find_map(|l| l.strip_prefix("[joint.").and_then(|r| r.strip_suffix(']')))
        .unwrap()
        .to_owned();
    std::fs::write(
        &drives,
        text.replace(&format!("[joint.{first}]"), "[joint.elbow]"),
    )
    .unwrap();
    let d = armbond::robot::DriveFile::load(&drives).unwrap();
    let err = Robot::from_urdf_file(&mimic_urdf(), Some(&d))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("elbow") && err.contains("mimics `shoulder`"),
        "{err}"
    );
}

#[test]
fn locking_the_gripper_verifies_the_arm_alone_without_softness_runs() {
    let settings = UrdfSettings {
        locks: vec![("panda_finger_joint1".into(), Some(0.02))],
        ..Default::default()
    };
    let s = Scenario::from_urdf(
        &published("panda_description/urdf/panda.urdf"),
        None,
        &settings,
        &Default::default(),
    )
    .unwrap();
    let r = s.trusted();
    assert_eq!(r.joints.len(), 7);
    assert!(r.followers.is_empty());
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("panda_finger_joint2") && n.contains("0.02")),
        "{:?}",
        r.notes
    );
    // No mimic constraint is left: one MuJoCo model, plain matched agreement.
    assert!(s.softened_mujoco_engines().unwrap().is_empty());
    assert!(!s.mjcf().contains("<equality>"));
    let tol = Tolerances::builtin();
    for case in verify::matrix(&s, &[Comparison::Matched]) {
        if case.drive != DriveKind::Closed {
            continue;
        }
        let (res, _) = verify::run_case(&s, &case, &tol, &Default::default()).unwrap();
        assert!(
            res.signals.iter().all(|x| x.pass),
            "{}",
            verify::table(std::slice::from_ref(&res))
        );
    }
}

#[test]
fn a_lock_of_a_mimic_joint_an_unknown_joint_or_outside_the_limits_is_refused_by_name() {
    let r = Robot::from_urdf_file(&mimic_urdf(), None).unwrap();
    let msg = |name: &str, at: Option<f64>| r.clone().lock(name, at).unwrap_err().to_string();
    let m = msg("elbow", None);
    assert!(m.contains("mimics \"shoulder\""), "{m}");
    let m = msg("wrist", None);
    assert!(
        m.contains("no moving joint") && m.contains("shoulder"),
        "{m}"
    );
    let m = msg("finger_l", Some(0.05));
    assert!(m.contains("outside its limits"), "{m}");
    // Locking the shoulder welds its two followers with it and leaves the
    // gripper: one joint, one follower.
    let mut locked = r.clone();
    locked.lock("shoulder", Some(0.5)).unwrap();
    assert_eq!(locked.joint_names(), ["finger_l"]);
    assert_eq!(locked.followers.len(), 1);
    assert_eq!(locked.followers[0].leader, 0);
    // The locked robot's poses are the original's with the shoulder at 0.5.
    let (a, b) = (r.body_frames(&[0.5, 0.01]), locked.body_frames(&[0.01]));
    for ((pa, ra), (pb, rb)) in a.iter().zip(&b) {
        assert!((pa - pb).norm() < 1e-15 && (ra - rb).norm() < 1e-15);
    }
    let m = locked
        .clone()
        .lock("finger_l", None)
        .unwrap_err()
        .to_string();
    assert!(m.contains("only moving joint"), "{m}");
}

#[test]
fn a_mimic_joint_that_moves_no_mass_is_dropped_with_a_note() {
    let text = std::fs::read_to_string(mimic_urdf()).unwrap().replace(
        "</robot>",
        r#"  <link name="marker"/>
  <joint name="marker_joint" type="revolute">
    <parent link="lower"/><child link="marker"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="finger_l" multiplier="3"/>
  </joint>
</robot>"#,
    );
    let r = Robot::from_urdf_str(&text, Path::new("m.urdf"), None).unwrap();
    assert_eq!(r.followers.len(), 3);
    assert!(!r.bodies.iter().any(|b| b.name == "marker"));
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("marker_joint") && n.contains("dropped")),
        "{:?}",
        r.notes
    );
    // A joint that mimics the dropped one has nothing to follow.
    let text = text.replace(
        "</robot>",
        r#"  <link name="bead"><inertial><mass value="0.01"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>
  <joint name="bead_joint" type="revolute">
    <parent link="lower"/><child link="bead"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="marker_joint"/>
  </joint>
</robot>"#,
    );
    let (el, msg) = error_of(&text);
    assert_eq!(el, "joint \"bead_joint\"");
    assert!(
        msg.contains("marker_joint") && msg.contains("dropped"),
        "{msg}"
    );
}

#[test]
fn a_joint_that_moves_no_mass_is_welded_unless_a_joint_that_mimics_it_moves_one() {
    // A hand as romeo publishes it: the leader's link has no mass, nor has
    // the finger that mimics it. The finger is dropped, the leader welded.
    let hand = |finger_mass: &str| {
        std::fs::read_to_string(mimic_urdf()).unwrap().replace(
            "</robot>",
            &format!(
                r#"  <link name="hand"/>
  <link name="finger">{finger_mass}</link>
  <joint name="hand_joint" type="revolute">
    <parent link="lower"/><child link="hand"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_joint" type="revolute">
    <parent link="lower"/><child link="finger"/><origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
    <mimic joint="hand_joint"/>
  </joint>
</robot>"#
            ),
        )
    };
    let r = Robot::from_urdf_str(&hand(""), Path::new("m.urdf"), None).unwrap();
    assert_eq!(r.joint_names(), ["shoulder", "finger_l"]);
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("hand_joint") && n.contains("welded")),
        "{:?}",
        r.notes
    );
    let massive = r#"<inertial><mass value="0.02"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>"#;
    let (el, msg) = error_of(&hand(massive));
    assert_eq!(el, "link \"hand\"");
    assert!(msg.contains("move nothing"), "{msg}");
}

/// A gripper's leader taken implicitly by the linearly implicit Euler
/// (damping of 50 N s/m on the finger and its mimic twin): in MuJoCo the
/// correction moves the follower with its leader (the response with the
/// equality held exactly, the bond graph's transformer), and every matched
/// case verifies against MuJoCo extrapolated to exact constraints. With the
/// follower left free in MuJoCo's response the gripper's accelerations
/// differed by 1.6e3 m/s^2 on talos_full_v2.
#[test]
fn a_mimic_grippers_leader_taken_implicitly_verifies() {
    let dir = common::temp_dir("mimic_implicit");
    let path = dir.join("mimic.urdf");
    let text = std::fs::read_to_string(mimic_urdf()).unwrap();
    let stiff = text.replacen(
        r#"<joint name="finger_l" type="prismatic">"#,
        r#"<joint name="finger_l" type="prismatic"><dynamics damping="50"/>"#,
        1,
    );
    assert_ne!(stiff, text);
    std::fs::write(&path, stiff).unwrap();
    let s = scenario(&path);
    let mut setup = s.setup().clone();
    let k = setup
        .candidate
        .joints
        .iter()
        .position(|j| j.name == "finger_l")
        .unwrap();
    setup.options.integrator = armbond::robot::Integrator::LinearlyImplicitEuler;
    setup.options.implicit = vec![k];
    let s = Scenario::new(setup, &Default::default()).unwrap();
    assert!(!s.softened_mujoco_engines().unwrap().is_empty());
    verify_all(&s, &[Comparison::Matched]);
    let _ = std::fs::remove_dir_all(&dir);
}
