//! Links as robots are published: a link welded to a moving body with a
//! mass, a centre and an inertia no rigid body has alone (a point-mass
//! foot, a frame with rotational inertia but no mass, a camera of 1e-20
//! kg) is merged into the body it is welded to, with a note, instead of
//! refusing the robot. The merge is checked against MuJoCo's own
//! composition of welded bodies: the tool of `tests/robots/fixed_links.urdf`
//! split into a point mass at its centre and a massless rotational inertia
//! (together exactly the tool) gives MuJoCo's inverse dynamics of the
//! original, where the tool is a body of its own, to round-off. A
//! material's `<texture />` without a filename (visual only) is ignored
//! with a note.

mod common;

use std::path::{Path, PathBuf};

use armbond::harness::analysis::inverse_dynamics;
use armbond::harness::compare::Tolerances;
use armbond::harness::scenario::{Scenario, UrdfSettings};
use armbond::harness::verify::{self, Comparison};
use armbond::robot::Robot;
use common::temp_dir;

fn fixed_links() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/fixed_links.urdf"),
    )
    .unwrap()
}

/// `fixed_links.urdf` with its tool as two welded links: `tool` keeps the
/// mass at the centre with no rotational inertia, `tool_spin` the
/// rotational inertia with no mass, in the same frame. `extra` adds links
/// and joints before `</robot>`.
fn split_tool(extra: &str) -> String {
    let text = fixed_links();
    let tool_inertial = r#"<inertial><origin xyz="0.03 0.01 0" rpy="0 0 0.4"/><mass value="0.4"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0005"/></inertial>"#;
    assert!(text.contains(tool_inertial));
    let text = text.replace(
        tool_inertial,
        r#"<inertial><origin xyz="0.03 0.01 0" rpy="0 0 0.4"/><mass value="0.4"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"#,
    );
    text.replace(
        "</robot>",
        &format!(
            r#"  <link name="tool_spin">
    <inertial><origin xyz="0.03 0.01 0" rpy="0 0 0.4"/><mass value="0"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0005"/></inertial>
  </link>
  <joint name="tool_spin_fixed" type="fixed">
    <parent link="tool"/><child link="tool_spin"/>
  </joint>
{extra}</robot>"#
        ),
    )
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn scenario(path: &Path) -> Scenario {
    Scenario::from_urdf(path, None, &UrdfSettings::default(), &Default::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_welded_point_mass_and_a_massless_inertia_merge_as_mujoco_composes_the_body() {
    let dir = temp_dir("links-published");
    let original = write(&dir, "original.urdf", &fixed_links());
    let split = write(&dir, "split.urdf", &split_tool(""));

    let robot = Robot::from_urdf_file(&split, None).unwrap();
    assert_eq!(robot.notes.len(), 2, "{:?}", robot.notes);
    assert!(
        robot.notes[0].starts_with("link \"tool\", welded to \"l2\", has mass properties no rigid body has (inertia is not positive definite"),
        "{}",
        robot.notes[0]
    );
    assert!(
        robot.notes[1].contains("link \"tool_spin\", welded to \"l2\"")
            && robot.notes[1].contains("rotational inertia but no mass"),
        "{}",
        robot.notes[1]
    );
    let kept = Robot::from_urdf_file(&original, None).unwrap();
    assert!(kept.notes.is_empty());
    // The original keeps the tool as a welded body; the split one has it
    // in l2.
    assert_eq!(kept.bodies.len(), robot.bodies.len() + 1);
    let l2 = robot.bodies.iter().find(|b| b.name == "l2").unwrap();
    assert!((l2.mass - 1.0).abs() < 1e-15, "{}", l2.mass);

    // MuJoCo's inverse dynamics along the default motion: its composition
    // of the welded tool against the merged body.
    let (a, b) = (scenario(&original), scenario(&split));
    let motion = a.motions()[0].0.clone();
    let ra = inverse_dynamics(&a, &motion, 20, &Default::default()).unwrap();
    let rb = inverse_dynamics(&b, &motion, 20, &Default::default()).unwrap();
    assert_eq!(ra.len(), rb.len());
    let scale = ra
        .iter()
        .flat_map(|r| r.tau_mujoco.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = ra
        .iter()
        .zip(&rb)
        .flat_map(|(x, y)| {
            x.tau_mujoco
                .iter()
                .zip(&y.tau_mujoco)
                .map(|(p, q)| (p - q).abs())
        })
        .fold(0.0f64, f64::max);
    eprintln!("merged tool: MuJoCo's torques differ by {worst:.2e} N m of {scale:.3} N m");
    assert!(worst < 1e-12 * scale, "{worst:e} of {scale:e}");

    // And the split robot verifies to round-off, both engines on the merge.
    let tol = Tolerances::builtin();
    for case in verify::matrix(&b, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(&b, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
    }
}

#[test]
fn a_welded_link_below_what_mujoco_accepts_is_merged_at_the_limit() {
    let dir = temp_dir("links-tiny");
    let camera = |mass: &str, moment: &str| {
        format!(
            r#"  <link name="camera"><inertial><origin xyz="0.05 0 0"/><mass value="{mass}"/>
    <inertia ixx="{moment}" ixy="0" ixz="0" iyy="{moment}" iyz="0" izz="{moment}"/></inertial></link>
  <joint name="camera_fixed" type="fixed"><parent link="l1"/><child link="camera"/></joint>
"#
        )
    };
    let read =
        |name: &str, text: String| Robot::from_urdf_file(&write(&dir, name, &text), None).unwrap();
    // Below 1e-15 (MuJoCo's mjMINVAL): merged, said.
    let tiny = read(
        "tiny.urdf",
        fixed_links().replace("</robot>", &format!("{}</robot>", camera("1e-20", "1e-22"))),
    );
    assert_eq!(tiny.notes.len(), 1, "{:?}", tiny.notes);
    assert!(
        tiny.notes[0].contains("below the 1e-15 MuJoCo accepts"),
        "{}",
        tiny.notes[0]
    );
    assert!(tiny.bodies.iter().all(|b| b.name != "camera"));
    // At it: kept as a body of its own, and MuJoCo loads it.
    let at = fixed_links().replace("</robot>", &format!("{}</robot>", camera("1e-15", "1e-15")));
    let robot = read("at.urdf", at);
    assert!(robot.notes.is_empty(), "{:?}", robot.notes);
    assert!(robot.bodies.iter().any(|b| b.name == "camera"));
    scenario(&dir.join("at.urdf"));
}

#[test]
fn a_merge_that_leaves_no_rigid_body_names_both_links() {
    // A negative moment welded on: the sum is not positive definite.
    let dir = temp_dir("links-bad-merge");
    let text = fixed_links().replace(
        "</robot>",
        r#"  <link name="bad"><inertial><mass value="0.1"/>
    <inertia ixx="-1" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <joint name="bad_fixed" type="fixed"><parent link="l1"/><child link="bad"/></joint>
</robot>"#,
    );
    let err = Robot::from_urdf_file(&write(&dir, "bad.urdf", &text), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "link \"l1\" with link \"bad\" welded to it: inertia is not positive definite"
        ),
        "{err}"
    );
}

#[test]
fn a_material_texture_without_a_filename_is_ignored_with_a_note() {
    // iCub's and Romeo's files carry `<texture />` in their materials; it
    // was "custom: missing field `filename`" with no line and no element.
    let dir = temp_dir("links-texture");
    let text = fixed_links().replace(
        "<link name=\"l1\">",
        "<link name=\"l1\">\n    <visual><geometry><box size=\"0.2 0.02 0.02\"/></geometry>\n      <material name=\"grey\"><color rgba=\"0.5 0.5 0.5 1\"/><texture /></material></visual>",
    );
    let robot = Robot::from_urdf_file(&write(&dir, "texture.urdf", &text), None).unwrap();
    assert_eq!(
        robot.notes,
        ["1 <texture> element(s) without a filename (a material's, visual only) ignored"]
    );
    let plain = Robot::from_urdf_file(&write(&dir, "plain.urdf", &fixed_links()), None).unwrap();
    assert_eq!(robot.joints, plain.joints);
}

/// A two-joint arm whose second link is `lower` (its inertial element
/// given) with a tool welded to it and `child` added under it.
fn rod_arm(lower: &str, child: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="rod_arm">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0 0 0.1"/><mass value="1.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="lower">{lower}</link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="upper"/><child link="lower"/><origin xyz="0 0.05 0.2" rpy="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
{child}</robot>"#
    )
}

const ROD: &str = r#"<inertial><origin xyz="0 0 0.12"/><mass value="0.3"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.0015" iyz="0" izz="0"/></inertial>"#;

const TIP: &str = r#"  <link name="tip">
    <inertial><origin xyz="0.01 0 0"/><mass value="0.05"/>
      <inertia ixx="2e-6" ixy="0" ixz="0" iyy="2e-6" iyz="0" izz="2e-6"/></inertial>
  </link>
  <joint name="tip_fixed" type="fixed">
    <parent link="lower"/><child link="tip"/><origin xyz="0 0 0.25"/>
  </joint>
"#;

#[test]
fn a_moving_rod_with_a_welded_tip_is_accepted_and_agrees_with_mujoco() {
    // The rod's spin about its own axis has no inertia: the bond graph
    // gives that component no storage, yet its flow still turns the
    // transport ring w x (m v); MuJoCo checks the rod with its tip.
    let dir = temp_dir("rod_arm");
    let path = write(&dir, "rod_arm.urdf", &rod_arm(ROD, TIP));
    let s = scenario(&path);
    assert!(
        s.trusted()
            .notes
            .iter()
            .any(|n| n.contains("\"lower\"") && n.contains("point mass or a rod")),
        "{:?}",
        s.trusted().notes
    );
    verifies(&s);
    // A point mass (no rotational inertia at all) with the tip welded to it
    // is a rigid body too.
    let point = r#"<inertial><origin xyz="0 0 0.12"/><mass value="0.3"/>
      <inertia ixx="0" ixy="0" ixz="1e-20" iyy="0" iyz="0" izz="0"/></inertial>"#;
    let path = write(&dir, "point_arm.urdf", &rod_arm(point, TIP));
    let rows = inverse_dynamics(&scenario(&path), "all_joints", 10, &Default::default()).unwrap();
    let rel = armbond::harness::analysis::inverse_max_relative(&rows);
    assert!(rel < 1e-12, "{rel:e}");
}

/// `scenario`'s MuJoCo models in both versions hold `robot`'s published
/// mass and moments for every body it names, though the MJCF carries
/// placeholders MuJoCo's compiler accepts, and MuJoCo's compiler refuses
/// the MJCF with the published values written in instead: the placeholders
/// are needed, and gone once compiled.
fn placeholders_written_back(s: &Scenario, published_refused_with: &[&str]) {
    use armbond::mujoco::{BodyField, Model, Version};
    let robot = s.trusted();
    let placeholders = robot.mujoco_placeholders();
    assert!(!placeholders.is_empty());
    let xml = armbond::robot::mjcf::write(robot, s.options());
    let mut published = xml.clone();
    for (b, mass, p) in &placeholders {
        let body = &robot.bodies[*b];
        let inertial = |m: f64, v: [f64; 3]| {
            format!("mass=\"{m}\" diaginertia=\"{} {} {}\"", v[0], v[1], v[2])
        };
        assert!(published.contains(&inertial(*mass, *p)), "{xml}");
        published = published.replace(&inertial(*mass, *p), &inertial(body.mass, body.principal));
    }
    for version in Version::ALL {
        let err = Model::from_xml_str_with(&published, "published.xml", version)
            .err()
            .unwrap_or_else(|| panic!("MuJoCo {version} loads the published values"))
            .to_string();
        assert!(
            published_refused_with.iter().any(|w| err.contains(w)),
            "{version}: {err}"
        );
        let model = armbond::robot::mjcf::load(robot, &xml, "x.xml", version).unwrap();
        for (b, _, _) in &placeholders {
            let body = &robot.bodies[*b];
            let id = model.body_id(&body.name).unwrap();
            assert_eq!(model.body_array(BodyField::Mass)[id], body.mass);
            assert_eq!(
                &model.body_array(BodyField::Inertia)[3 * id..3 * id + 3],
                &body.principal
            );
        }
    }
}

/// The matched cases of `s` pass, and MuJoCo's inverse dynamics agree with
/// the bond graph's to round-off.
fn verifies(s: &Scenario) {
    let rows = inverse_dynamics(s, "all_joints", 10, &Default::default()).unwrap();
    let rel = armbond::harness::analysis::inverse_max_relative(&rows);
    assert!(rel < 1e-12, "{rel:e}");
    let tol = Tolerances::builtin();
    for case in verify::matrix(s, &[Comparison::Matched]) {
        let (r, _) = verify::run_case(s, &case, &tol, &Default::default()).unwrap();
        assert!(r.pass, "{}", verify::table(std::slice::from_ref(&r)));
    }
}

#[test]
fn a_moving_rod_with_nothing_welded_to_it_is_verified_with_a_placeholder_in_mujoco() {
    // The rod's tip moves on a joint of its own: the rod alone is no rigid
    // body, which MuJoCo's compiler refuses, but its joint moves the rod's
    // and the tip's inertia, so the dynamics are defined.
    let moving_tip = TIP.replace(r#"type="fixed""#, r#"type="revolute""#).replace(
        r#"<origin xyz="0 0 0.25"/>"#,
        r#"<origin xyz="0 0 0.25"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="5" velocity="3"/>"#,
    );
    let dir = temp_dir("rod_moving_tip");
    let path = write(&dir, "rod.urdf", &rod_arm(ROD, &moving_tip));
    let s = scenario(&path);
    assert!(
        s.trusted()
            .notes
            .iter()
            .any(|n| n.starts_with("link \"lower\"")
                && n.contains("physics all the same")
                && n.contains("MuJoCo's compiler refuses")),
        "{:?}",
        s.trusted().notes
    );
    placeholders_written_back(&s, &["mass and inertia of moving bodies"]);
    verifies(&s);
    // A tensor no body has (moments 0, a, b with a < b: not a rod) stays
    // refused, whatever is welded to it.
    let bad = ROD.replace(r#"iyy="0.0015""#, r#"iyy="0.004""#);
    let err = Robot::from_urdf_str(&rod_arm(&bad, TIP), Path::new("rod.urdf"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("link \"lower\"") && err.contains("not positive definite"),
        "{err}"
    );
    // A point mass on its joint's axis with nothing beyond it: the joint
    // moves no inertia, so it has no dynamics: refused.
    let on_axis = r#"<inertial><origin xyz="0 0 0"/><mass value="0.3"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"#;
    let err = Robot::from_urdf_str(&rod_arm(on_axis, ""), Path::new("rod.urdf"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("link \"lower\"") && err.contains("moves no inertia about its axis"),
        "{err}"
    );
}

#[test]
fn a_massless_link_between_two_joints_is_verified_with_a_placeholder_in_mujoco() {
    // A two-axis wrist as URDFs write one (a human's hip, a gimbal): a link
    // with no inertial between two revolute joints at one point. The tip's
    // moments are on the triangle's edge, 1e-4 + 3e-4 = 4e-4, a sum that
    // rounds below 4e-4 in floating point: MuJoCo's compiler refuses that
    // too, and it gets a placeholder as well.
    let gimbal = r#"<link name="tip">
    <inertial><origin xyz="0.02 0 0.1"/><mass value="0.4"/>
      <inertia ixx="3e-4" ixy="0" ixz="0" iyy="4e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <joint name="j3" type="revolute">
    <parent link="lower"/><child link="tip"/><origin xyz="0 0 0" rpy="0 0.4 0"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
"#;
    let dir = temp_dir("gimbal");
    let path = write(&dir, "gimbal.urdf", &rod_arm("", gimbal));
    let s = scenario(&path);
    let lower = s
        .trusted()
        .bodies
        .iter()
        .find(|b| b.name == "lower")
        .unwrap();
    assert_eq!(lower.mass, 0.0);
    assert_eq!(s.trusted().mujoco_placeholders().len(), 2);
    // MuJoCo names whichever body it checks first.
    placeholders_written_back(&s, &["mass and inertia of moving bodies", "A + B >= C"]);
    verifies(&s);
}

/// A moving link whose principal moments break the triangle inequality
/// (0.0015 + 0.0015 < 0.004 kg m^2: no real body, as several published
/// URDFs have it), its frame turned so that its tensor is not diagonal.
const NO_BODY: &str = r#"<inertial><origin xyz="0 0 0.12" rpy="0.2 0.1 0"/><mass value="0.3"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.0015" iyz="0" izz="0.004"/></inertial>"#;

#[test]
fn an_inertia_no_body_has_is_verified_as_published_in_both_engines() {
    use armbond::mujoco::{BodyField, Data, Model, Version};
    let dir = temp_dir("no_body");
    let path = write(&dir, "no_body.urdf", &rod_arm(NO_BODY, TIP));
    let s = scenario(&path);
    let robot = s.trusted();
    assert!(
        robot
            .notes
            .iter()
            .any(|n| n.starts_with("link \"lower\" has principal moments")
                && n.contains("triangle inequality")),
        "{:?}",
        robot.notes
    );
    let placeholders = robot.mujoco_placeholders();
    assert_eq!(placeholders.len(), 1, "{placeholders:?}");
    let (b, mass, placeholder) = placeholders[0];
    assert_eq!(mass, 0.3);
    let lower = &robot.bodies[b];
    assert_eq!(lower.name, "lower");
    let mut ev = lower.principal;
    ev.sort_by(f64::total_cmp);
    assert!(ev[0] + ev[1] < 0.8 * ev[2], "{ev:?}");

    // MuJoCo's compiler refuses the moments as published (this is why the
    // MJCF carries a placeholder), and computes with them once written in.
    let xml = armbond::robot::mjcf::write(robot, s.options());
    let fmt = |v: [f64; 3]| format!("diaginertia=\"{} {} {}\"", v[0], v[1], v[2]);
    assert!(xml.contains(&fmt(placeholder)), "{xml}");
    let published = xml.replace(&fmt(placeholder), &fmt(lower.principal));
    let q = [0.4, -0.7];
    let own = robot.mass_matrix(&q);
    let mass_matrix = |model: &Model| {
        let mut d = Data::new(model);
        d.qpos_mut().copy_from_slice(&q);
        d.forward().unwrap();
        d.full_mass_matrix()
    };
    let departure = |m: &[f64]| {
        (0..4)
            .map(|k| (m[k] - own[(k / 2, k % 2)]).abs() / own[(1, 1)])
            .fold(0.0f64, f64::max)
    };
    for version in Version::ALL {
        let err = Model::from_xml_str_with(&published, "no_body.xml", version)
            .err()
            .unwrap_or_else(|| panic!("MuJoCo {version} loads an inertia with A + B < C"))
            .to_string();
        assert!(err.contains("A + B >= C"), "{version}: {err}");
        let model = armbond::robot::mjcf::load(robot, &xml, "no_body.xml", version).unwrap();
        let id = model.body_id("lower").unwrap();
        assert_eq!(
            &model.body_array(BodyField::Inertia)[3 * id..3 * id + 3],
            &lower.principal,
            "MuJoCo {version}"
        );
        // Its mass matrix is the robot's (which the bond graph's is, to
        // round-off: tests/any_robot.rs); the placeholder's is not.
        let patched = departure(&mass_matrix(&model));
        let bare = Model::from_xml_str_with(&xml, "no_body.xml", version).unwrap();
        let unpatched = departure(&mass_matrix(&bare));
        eprintln!(
            "MuJoCo {version}: mass matrix off by {patched:.1e} patched, {unpatched:.1e} on the placeholder (of M[1][1])"
        );
        assert!(patched < 1e-13, "{patched:e}");
        assert!(unpatched > 1e-2, "{unpatched:e}");
    }

    // MuJoCo's inverse dynamics agree with the bond graph's on the
    // published inertia, and the matched cases pass.
    verifies(&s);
}

/// icub.urdf's neck carries three point masses (zero inertia in the file),
/// and in an open-loop run MuJoCo's factorization finds the neck's pivot
/// below its floor: "Inertia matrix is too close to singular at DOF 22".
/// The warning must name the joint and why, from MuJoCo's own model: here
/// a hinge whose own body is a point mass on its axis and whose only
/// descendant, a point mass on the same axis behind a second hinge, takes
/// up its motion: its pivot with that hinge free is the first body's own
/// moment, zero. (MuJoCo's compiler refuses such a body as written, so
/// the model is compiled with placeholder moments and the file's are
/// written in after, as armbond does for a URDF's point masses.) A body
/// with real rotational inertia in the subtree is no point-mass case, and
/// the warning then says no more than the joint.
#[test]
fn a_singular_inertia_warning_names_the_joint_and_its_point_masses() {
    use armbond::mujoco::{Data, Model};
    let xml = r#"<mujoco><worldbody><body name="a"><joint name="ja" type="hinge" axis="0 0 1"/>
<inertial pos="0 0 0" mass="0.1" diaginertia="1e-10 1e-10 1e-10"/>
<body name="b"><joint name="jb" type="hinge" axis="0 0 1"/>
<inertial pos="0 0 0" mass="1" diaginertia="1e-10 1e-10 1e-10"/></body></body></worldbody></mujoco>"#;
    let warn = |b_inertia: [f64; 3]| {
        let mut m = Model::from_xml_str(xml, "point.xml").unwrap();
        let (a, b) = (m.body_id("a").unwrap(), m.body_id("b").unwrap());
        m.set_body_mass_properties(&[(a, 0.1, [0.0; 3]), (b, 1.0, b_inertia)])
            .unwrap();
        let mut d = Data::new(&m);
        d.forward().unwrap_err().to_string()
    };
    let err = warn([1e-10; 3]);
    assert!(err.contains("too close to singular"), "{err}");
    assert!(err.contains("DOF 0 is joint `ja`"), "{err}");
    assert!(
        err.contains("is a point mass") && err.contains("`a`") && err.contains("`b`"),
        "{err}"
    );
    // b with a real inertia about x and y (a 1 kg body's radius of
    // gyration of 10 cm), none about the shared axis: `jb` now moves no
    // inertia (MuJoCo's factorization starts from the leaf and reports
    // the first pivot it meets), and b is no point mass.
    let err = warn([1e-2, 1e-2, 0.0]);
    assert!(err.contains("DOF 1 is joint `jb`"), "{err}");
    assert!(!err.contains("point mass"), "{err}");
}

/// A robot whose mass matrix double precision cannot resolve (icub's neck:
/// point masses, so `neck_yaw` moves 3.6e-18 kg m^2 with the others free)
/// is refused before any run, naming the joint and the ratio, where MuJoCo
/// otherwise stops 0.7 s into a closed-loop run naming an ancestor whose
/// pivot the round-off took. Here two coaxial hinges with a nearly
/// inertia-free link between them: either moves about 1e-16 kg m^2 with
/// the other free (which of the two reads lighter is round-off: 0.041 +
/// 1e-16 keeps the 1e-16 to 10 %), 2.5e-15 of what the first moves alone.
/// The same robot with that link's inertia at 1e-3 kg m^2 (a ratio of
/// 2.4e-2) is accepted.
#[test]
fn a_mass_matrix_double_precision_cannot_resolve_is_refused_by_joint() {
    let dir = temp_dir("ill-conditioned");
    let urdf = |izz: &str| {
        format!(
            r#"<robot name="coaxial"><link name="base"/>
<link name="a"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/>
<inertia ixx="{izz}" ixy="0" ixz="0" iyy="{izz}" iyz="0" izz="{izz}"/></inertial></link>
<link name="b"><inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="1"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
<joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
<joint name="jb" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="10" velocity="2"/></joint></robot>"#
        )
    };
    let bad = write(&dir, "bad.urdf", &urdf("1e-16"));
    let err = match Scenario::from_urdf(&bad, None, &UrdfSettings::default(), &Default::default()) {
        Ok(_) => panic!("an ill-conditioned robot accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        (err.contains("joint `ja` moves 1.0") || err.contains("joint `jb` moves 1.0"))
            && err.contains("e-16 kg m^2 with the other joints free")
            && err.contains("that `ja` moves alone")
            && err.contains("condition number is at least 4."),
        "{err}"
    );
    let good = write(&dir, "good.urdf", &urdf("1e-3"));
    scenario(&good);
}
