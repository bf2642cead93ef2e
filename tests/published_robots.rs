//! Arms nobody here wrote: the UR5 and the Kinova Jaco (j2s6s200) of
//! example-robot-data (PyPI, BSD, measured inertial parameters), installed
//! by `scripts/setup.sh` (which exports `ARMBOND_ROBOTS_DIR`). Matched
//! verification passes on every default motion, closed and open loop, and
//! the bond graph's inverse dynamics equal `mj_inverse` to 1e-9 relative.

use armbond::harness::analysis::{inverse_dynamics, inverse_max_relative};
use armbond::harness::compare::Tolerances;
use armbond::harness::scenario::{Scenario, UrdfSettings};
use armbond::harness::verify::{self, Comparison};

mod common;
use common::published;

fn check(rel: &str, joints: usize) {
    let s = Scenario::from_urdf(
        &published(rel),
        None,
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    assert_eq!(s.trusted().joints.len(), joints);
    let g = s.bond_graph();
    eprintln!("{}", g.describe());
    let tol = Tolerances::builtin();
    let mut worst_closed = 0.0f64;
    for case in verify::matrix(&s, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(&s, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
        if case.drive == verify::DriveKind::Closed {
            let dq = r
                .signals
                .iter()
                .filter(|x| x.signal.starts_with("q."))
                .map(|x| x.max_abs)
                .fold(0.0, f64::max);
            worst_closed = worst_closed.max(dq);
        }
    }
    eprintln!("{rel}: worst closed-loop matched |dq| {worst_closed:.2e} rad");
    assert!(worst_closed < 1e-11, "{worst_closed:e}");
    let rows = inverse_dynamics(&s, "all_joints", 10, &Default::default()).unwrap();
    let rel_err = inverse_max_relative(&rows);
    eprintln!("{rel}: inverse dynamics {rel_err:.2e} relative");
    assert!(
        rel_err < 1e-9,
        "{rel}: inverse dynamics differ by {rel_err:e}"
    );
}

#[test]
fn ur5_passes_verify_and_inverse_dynamics() {
    check("ur_description/urdf/ur5_robot.urdf", 6);
}

#[test]
fn kinova_passes_verify_and_inverse_dynamics() {
    check("kinova_description/robots/kinova.urdf", 6);
}

/// Robots that were refused for a link welded to a moving body with mass
/// properties no rigid body has (a foot or contact frame with zero or
/// point-mass inertia, a gripper frame): the link is merged into the body
/// it is welded to, with a note, and the robot verifies. (The legged ones
/// with their base fixed, as Pinocchio's fixed-base model.)
#[test]
fn robots_with_degenerate_welded_links_verify_with_them_merged() {
    for (rel, joints) in [
        ("so_arm_description/urdf/so101.urdf", 6),
        ("bolt_description/robots/bolt.urdf", 6),
        ("quadruped_description/urdf/quadruped.urdf", 8),
        ("hyq_description/robots/hyq_no_sensors.urdf", 12),
    ] {
        let robot = armbond::robot::Robot::from_urdf_file(&published(rel), None).unwrap();
        assert!(
            robot.notes.iter().any(|n| n.contains("no rigid body has")),
            "{rel}: {:?}",
            robot.notes
        );
        check(rel, joints);
    }
}

/// A robot published with Coulomb friction on every joint (Unitree Go1,
/// its base fixed, with a note that says so): smoothed in both engines, it
/// verifies at the default step. (The xArm7 and the Z1 need the smaller step the step check names,
/// for their damping as much as their friction: 16 of 16 cases each at
/// `--dt 1e-5` and `2e-5`, in the note.)
#[test]
fn go1_with_coulomb_friction_verifies() {
    let rel = "go1_description/urdf/go1.urdf";
    let robot = armbond::robot::Robot::from_urdf_file(&published(rel), None).unwrap();
    assert!(robot.joints.iter().all(|j| j.friction.is_some()));
    // Its base is fixed, and said to be.
    assert!(
        robot
            .notes
            .iter()
            .any(|n| n.starts_with("4 limbs hang from the root link \"base\": it is fixed")),
        "{:?}",
        robot.notes
    );
    let ur5 = armbond::robot::Robot::from_urdf_file(
        &published("ur_description/urdf/ur5_robot.urdf"),
        None,
    )
    .unwrap();
    assert!(ur5.notes.is_empty(), "an arm: {:?}", ur5.notes);
    check(rel, 12);
}

/// The finger of the TriFinger kit (finger_edu): its lower link is a rod
/// (`izz = 0`) with the fingertip welded to it, accepted as MuJoCo accepts
/// it, with a note.
#[test]
fn finger_edu_whose_lower_link_is_a_rod_verifies() {
    let rel = "finger_edu_description/robots/finger_edu.urdf";
    let robot = armbond::robot::Robot::from_urdf_file(&published(rel), None).unwrap();
    assert!(
        robot.notes.iter().any(|n| n.contains("finger_lower_link")),
        "{:?}",
        robot.notes
    );
    check(rel, 3);
}

/// The human model's shoulder sweep in closed loop: the default controller
/// does not hold it (MuJoCo's own closed loop, started 1e-14 away and each
/// command nudged by 1e-15, departs from the unperturbed run by a
/// tolerance near t = 2.5 s), so the bond graph's departure from the same
/// time is round-off grown by the loop (`pass~`, with the horizon), while a
/// motion the controller holds passes outright, and its perturbed run is
/// never needed.
#[test]
fn a_closed_loop_the_controller_loses_is_judged_against_mujocos_own_growth() {
    let s = Scenario::from_urdf(
        &published("human_description/robots/human.urdf"),
        None,
        &UrdfSettings::default(),
        &Default::default(),
    )
    .unwrap();
    let tol = Tolerances::builtin();
    let case = |motion: &str| verify::Case {
        model: s.name().to_owned(),
        motion: motion.to_owned(),
        drive: verify::DriveKind::Closed,
        comparison: Comparison::Matched,
    };
    let (r, _) = verify::run_case(&s, &case("left_shoulder_X"), &tol, &Default::default()).unwrap();
    let table = verify::table(std::slice::from_ref(&r));
    assert!(r.pass, "{table}");
    assert!(
        r.signals.iter().any(|x| !x.pass),
        "over tolerance, explained: {table}"
    );
    assert!(
        r.signals
            .iter()
            .filter(|x| !x.pass)
            .all(|x| x.within_roundoff_growth == Some(true)),
        "{table}"
    );
    let h = r.horizon.expect("MuJoCo's own closed loop departs");
    assert!((1.5..3.0).contains(&h), "horizon {h}: {table}");
    // The elbow's sweep is held: within tolerance, no horizon.
    let (r, _) = verify::run_case(&s, &case("left_elbow_Z"), &tol, &Default::default()).unwrap();
    assert!(
        r.signals.iter().all(|x| x.pass),
        "{}",
        verify::table(std::slice::from_ref(&r))
    );
    assert_eq!(r.horizon, None);
}
