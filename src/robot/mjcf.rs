//! The MJCF of a [`Robot`]: what URDF cannot carry added from the robot's
//! drives and the simulation options. A joint with a drive gets a DC-motor
//! actuator with electrical dynamics (`<general dyntype="user">`, see
//! [`crate::mujoco::dc_motor`]) and its rotor as `armature = Je N^2`; a joint
//! without one gets a `<motor>` (a torque or force source, gear 1, command
//! unclamped: the shared controller clamps it). MuJoCo 2.2 wants stateless
//! actuators before stateful ones, so the torque sources come first.
//!
//! Every joint is written `limited="false"`: limits are checked by the
//! harness, not enforced by either engine (see [`super`]).
//!
//! A joint with Coulomb friction carries its force and smoothing speed in
//! its `user` numbers (`<size nuser_jnt="2"/>`, `user="F v_s"`), and the
//! model says so with `<custom><numeric name="armbond_coulomb_friction"
//! data="0"/>` (the offset of `F` in `user`); MuJoCo's passive-force
//! callback ([`crate::mujoco::friction`]) applies `-F tanh(qd / v_s)` from
//! them, so the MJCF file is self-contained.
//!
//! A mimic joint ([`super::Follower`]) is a joint of its own in MuJoCo,
//! without an actuator, held to its leader by an equality constraint
//! `<joint joint1="follower" joint2="leader" polycoef="offset multiplier 0
//! 0 0">`. MuJoCo's constraints are soft: written as hard as MuJoCo makes
//! them ([`MIMIC_IMPEDANCE`], and a time constant of two steps, the
//! smallest its `refsafe` keeps), they still yield by a part in 1e4 of the
//! constraint force, which the harness measures and extrapolates away (see
//! [`mimic_impedance`]).

use std::fmt::Write as _;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

use super::{JointKind, Robot, Shape, SimOptions, actuator_name};
use crate::mujoco::{Model, MujocoError, Version};

pub(crate) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `s` made safe inside an XML comment, which may not hold `--` nor end
/// with `-`: a space goes between two hyphens and after a last one.
fn comment(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if c == '-' && out.ends_with('-') {
            out.push(' ');
        }
        out.push(c);
    }
    if out.ends_with('-') {
        out.push(' ');
    }
    out
}

/// Compiles `xml`, the MJCF [`write_with_impedance`] made of `robot`, in
/// MuJoCo `version` (`name` names it in errors), then writes the published
/// mass and principal moments of each body [`Robot::mujoco_placeholders`]
/// names into the compiled model, where the MJCF carries a placeholder
/// MuJoCo's compiler accepts. Every MuJoCo model of a [`Robot`] is made here, so
/// both engines compute with the same inertias. `O(bodies)` beyond the
/// compile.
pub fn load(robot: &Robot, xml: &str, name: &str, version: Version) -> Result<Model, MujocoError> {
    let mut model = Model::from_xml_str_with(xml, name, version)?;
    let placeholders = robot.mujoco_placeholders();
    if !placeholders.is_empty() {
        let published = placeholders
            .iter()
            .map(|(b, _, _)| {
                let body = &robot.bodies[*b];
                Ok((model.body_id(&body.name)?, body.mass, body.principal))
            })
            .collect::<Result<Vec<_>, MujocoError>>()?;
        model.set_body_mass_properties(&published)?;
    }
    Ok(model)
}

fn fmt3(v: &[f64]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn quat(r: &Matrix3<f64>) -> String {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

fn quat_rpy(rpy: [f64; 3]) -> String {
    let q = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
    format!("{} {} {} {}", q.w, q.i, q.j, q.k)
}

/// The name of the custom numeric that marks a model whose joints carry
/// Coulomb friction in their `user` numbers; its one value is the offset of
/// the force in them (the smoothing speed follows).
pub const FRICTION_NUMERIC: &str = "armbond_coulomb_friction";

/// The impedance `d` of the mimic joints' equality constraints (`solimp`'s
/// `dmin = dmax`): MuJoCo's largest, `mjMAXIMP` = 0.9999. MuJoCo gives a
/// constraint the fraction `d` of the force that would hold it exactly;
/// the rest, `(1 - d) / d` ~ 1e-4 relative, lets it yield.
pub const MIMIC_IMPEDANCE: f64 = 0.9999;

/// The impedance at which the mimic constraints yield `k` times as much as
/// at [`MIMIC_IMPEDANCE`]: the `d` with `(1 - d) / d = k (1 - d0) / d0`.
/// The harness runs MuJoCo at `k` = 1, 2 and 4 ([`MIMIC_CHECK_FACTORS`]):
/// MuJoCo's departure from the exact constraint is a power series in the
/// yielding part, so the three runs extrapolate it to zero (Richardson)
/// and bound what the extrapolation leaves.
pub fn mimic_impedance(k: f64) -> f64 {
    1.0 / (1.0 + k * (1.0 - MIMIC_IMPEDANCE) / MIMIC_IMPEDANCE)
}

/// The yielding factors of the two check runs of a robot with mimic joints
/// (see [`mimic_impedance`]).
pub const MIMIC_CHECK_FACTORS: [f64; 2] = [2.0, 4.0];

/// The deepest chain of bodies an MJCF may nest for MuJoCo 2.2 to load
/// it. Its XML reader (tinyxml2) refuses an element nested 100 deep
/// (`XML_ELEMENT_DEPTH_EXCEEDED`), and a body `k` deep sits under
/// `<mujoco>` and `<worldbody>` with its own `<joint>` and `<inertial>` one
/// level further: `k + 3 < 100`. Measured: a serial chain of 96 moving
/// links loads, of 97 is refused (tests/bad_inputs.rs).
pub const MAX_MJCF_BODY_DEPTH: usize = 96;

/// A robot whose bodies nest deeper than MuJoCo's reader takes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{path}: link `{body}` is {depth} bodies deep; MuJoCo 2.2 reads MJCF bodies nested at most {MAX_MJCF_BODY_DEPTH} deep (its XML reader refuses elements nested 100 levels), so this robot cannot be simulated in MuJoCo"
)]
pub struct TooDeep {
    /// The robot's file.
    pub path: std::path::PathBuf,
    /// The deepest body.
    pub body: String,
    /// Its depth, in bodies from the world.
    pub depth: usize,
}

/// Refuses a robot whose MJCF MuJoCo would refuse for its nesting, naming
/// the deepest body. `O(bodies)`: each body's depth from its parent's.
pub fn check_depth(robot: &Robot) -> Result<(), TooDeep> {
    // 0: not known yet. Each body's depth is set once, walking up to the
    // first body whose depth is known.
    let mut depth = vec![0usize; robot.bodies.len()];
    let mut deepest = None::<usize>;
    let mut chain = Vec::new();
    for k in 0..robot.bodies.len() {
        let mut at = Some(k);
        while let Some(i) = at.filter(|&i| depth[i] == 0) {
            chain.push(i);
            at = robot.bodies[i].parent;
        }
        let mut d = at.map_or(0, |i| depth[i]);
        while let Some(i) = chain.pop() {
            d += 1;
            depth[i] = d;
        }
        if deepest.is_none_or(|j| depth[k] > depth[j]) {
            deepest = Some(k);
        }
    }
    match deepest {
        Some(k) if depth[k] > MAX_MJCF_BODY_DEPTH => Err(TooDeep {
            path: robot.source.clone(),
            body: robot.bodies[k].name.clone(),
            depth: depth[k],
        }),
        _ => Ok(()),
    }
}

/// The MJCF text of a robot with the given options. The robot is valid by
/// construction; the options are checked by their maker.
pub fn write(robot: &Robot, o: &SimOptions) -> String {
    write_with_impedance(robot, o, MIMIC_IMPEDANCE, MotorForm::default())
}

/// How a drive's DC motor is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotorForm {
    /// `<general dyntype="user">` with armbond's `mjcb_act_dyn`
    /// ([`crate::mujoco::dc_motor`]): any MuJoCo version, and the current
    /// advanced by the model's integrator like every other state.
    #[default]
    UserDynamics,
    /// MuJoCo's own `<dcmotor>` actuator (3.7 and later; here 4.1):
    /// `resistance`, `motorconst="Kt Ke"`, `inductance="L 0"`, `gear`,
    /// the voltage as its control. MuJoCo advances its current by its own
    /// scheme (`actearly`, an exact first-order filter with the back-EMF
    /// held over the step), whatever the integrator.
    DcMotor,
}

/// As [`write()`], with the mimic constraints at impedance `impedance` (in
/// (0, 0.9999]) and the drives' motors as `motors` says; the same text as
/// [`write()`] for a robot without mimic joints and the default form.
pub fn write_with_impedance(
    robot: &Robot,
    o: &SimOptions,
    impedance: f64,
    motors: MotorForm,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<!-- Generated by armbond from {}; do not edit. -->",
        comment(&robot.source.file_name().map_or_else(
            || robot.source.display().to_string(),
            |n| n.to_string_lossy().into_owned()
        ))
    );
    let placeholders = robot.mujoco_placeholders();
    for (b, mass, placeholder) in &placeholders {
        let body = &robot.bodies[*b];
        let _ = writeln!(
            s,
            "<!-- Body {}: mass {} kg and principal moments {} kg m^2, which MuJoCo's compiler refuses (below mjMINVAL, or breaking the triangle inequality); written here as {} kg and {}, and the published values are written into the compiled model by armbond (mjcf::load). Loaded without armbond, this body has the values written here. -->",
            comment(&body.name),
            body.mass,
            fmt3(&body.principal),
            mass,
            fmt3(placeholder)
        );
    }
    let _ = writeln!(s, r#"<mujoco model="{}">"#, esc(&o.model_name));
    let _ = writeln!(
        s,
        r#"  <compiler angle="radian" inertiafromgeom="false" balanceinertia="false"/>"#
    );
    let _ = writeln!(
        s,
        r#"  <option timestep="{}" integrator="{}" gravity="0 0 {}">
    <flag energy="enable"/>
  </option>"#,
        o.timestep,
        o.integrator.mjcf_name(),
        -o.gravity
    );
    let friction = robot.joints.iter().any(|j| j.friction.is_some())
        || robot.followers.iter().any(|f| f.joint.friction.is_some());
    if friction {
        let _ = writeln!(s, r#"  <size nuser_jnt="2"/>"#);
        let _ = writeln!(
            s,
            r#"  <custom><numeric name="{FRICTION_NUMERIC}" data="0"/></custom>"#
        );
    }
    let _ = writeln!(s, "  <worldbody>");
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.bodies.len()];
    let mut roots = Vec::new();
    for (i, b) in robot.bodies.iter().enumerate() {
        match b.parent {
            Some(p) => children[p].push(i),
            None => roots.push(i),
        }
    }
    // Depth first with an explicit stack: open a body, then its children,
    // then close it.
    enum Step {
        Open(usize, usize),
        Close(usize),
    }
    let mut stack: Vec<Step> = roots.iter().rev().map(|&r| Step::Open(r, 2)).collect();
    while let Some(step) = stack.pop() {
        match step {
            Step::Close(depth) => {
                let _ = writeln!(s, "{}</body>", "  ".repeat(depth));
            }
            Step::Open(i, depth) => {
                body(&mut s, robot, i, depth, &placeholders);
                stack.push(Step::Close(depth));
                for &c in children[i].iter().rev() {
                    stack.push(Step::Open(c, depth + 1));
                }
            }
        }
    }
    let _ = writeln!(s, "  </worldbody>");
    if !robot.followers.is_empty() {
        let _ = writeln!(s, "  <equality>");
        for f in &robot.followers {
            let _ = writeln!(
                s,
                r#"    <joint joint1="{}" joint2="{}" polycoef="{} {} 0 0 0" solref="{} 1" solimp="{impedance} {impedance} 0.001 0.5 2"/>"#,
                esc(&f.joint.name),
                esc(&robot.joints[f.leader].name),
                f.offset,
                f.multiplier,
                2.0 * o.timestep
            );
        }
        let _ = writeln!(s, "  </equality>");
    }
    let _ = writeln!(s, "  <actuator>");
    for j in robot.joints.iter().filter(|j| j.drive.is_none()) {
        let _ = writeln!(
            s,
            r#"    <motor name="{}" joint="{}" gear="1" ctrllimited="false"/>"#,
            esc(&actuator_name(&j.name)),
            esc(&j.name)
        );
    }
    for j in robot.joints.iter().filter(|_| motors == MotorForm::DcMotor) {
        let Some(d) = &j.drive else { continue };
        let _ = writeln!(
            s,
            r#"    <dcmotor name="{}" joint="{}" gear="{}" resistance="{}" motorconst="{} {}" inductance="{} 0" ctrllimited="true" ctrlrange="{} {}"/>"#,
            esc(&actuator_name(&j.name)),
            esc(&j.name),
            d.gear_ratio,
            d.motor.resistance,
            d.motor.torque_constant,
            d.motor.back_emf_constant,
            d.motor.inductance,
            -d.voltage_limit,
            d.voltage_limit
        );
    }
    for j in robot
        .joints
        .iter()
        .filter(|_| motors == MotorForm::UserDynamics)
    {
        let Some(d) = &j.drive else { continue };
        let _ = writeln!(
            s,
            r#"    <general name="{}" joint="{}" gear="{}" dyntype="user" dynprm="{} {} {}" gaintype="fixed" gainprm="{}" biastype="none" ctrllimited="true" ctrlrange="{} {}"/>"#,
            esc(&actuator_name(&j.name)),
            esc(&j.name),
            d.gear_ratio,
            d.motor.inductance,
            d.motor.resistance,
            d.motor.back_emf_constant,
            d.motor.torque_constant,
            -d.voltage_limit,
            d.voltage_limit
        );
    }
    let _ = writeln!(s, "  </actuator>");
    let _ = writeln!(s, "</mujoco>");
    s
}

fn body(
    s: &mut String,
    robot: &Robot,
    i: usize,
    depth: usize,
    placeholders: &[(usize, f64, [f64; 3])],
) {
    let pad = "  ".repeat(depth);
    let b = &robot.bodies[i];
    let _ = writeln!(
        s,
        r#"{pad}<body name="{}" pos="{}" quat="{}">"#,
        esc(&b.name),
        fmt3(b.origin.as_slice()),
        quat(&b.rotation)
    );
    let placeholder = placeholders.iter().find(|(k, _, _)| *k == i);
    if b.mass > 0.0 || placeholder.is_some() {
        let (mass, p) = placeholder.map_or((b.mass, b.principal), |(_, m, p)| (*m, *p));
        let _ = writeln!(
            s,
            r#"{pad}  <inertial pos="{}" quat="{}" mass="{}" diaginertia="{} {} {}"/>"#,
            fmt3(b.com.as_slice()),
            quat(&b.principal_axes),
            mass,
            p[0],
            p[1],
            p[2]
        );
    }
    if let Some(j) = robot.joint_of(b) {
        // The rotor is the drive's, and a mimic joint has none.
        let armature = b.joint.map_or(0.0, |k| robot.reflected_rotor_inertia(k));
        let ty = match j.kind {
            JointKind::Prismatic => "slide",
            _ => "hinge",
        };
        let user = j.friction.map_or(String::new(), |f| {
            format!(r#" user="{} {}""#, f.force, f.speed)
        });
        let _ = writeln!(
            s,
            r#"{pad}  <joint name="{}" type="{ty}" pos="0 0 0" axis="{}" limited="false" armature="{}" damping="{}"{user}/>"#,
            esc(&j.name),
            fmt3(j.axis.as_slice()),
            armature,
            j.damping
        );
    }
    // Visuals: geometry only, no collisions, no mass.
    for v in &b.visuals {
        let (ty, size) = match v.shape {
            Shape::Box(size) => ("box", fmt3(&size.map(|x| x / 2.0))),
            Shape::Cylinder(r, l) => ("cylinder", format!("{r} {}", l / 2.0)),
            Shape::Capsule(r, l) => ("capsule", format!("{r} {}", l / 2.0)),
            Shape::Sphere(r) => ("sphere", format!("{r}")),
        };
        let _ = writeln!(
            s,
            r#"{pad}  <geom type="{ty}" size="{size}" pos="{}" quat="{}" contype="0" conaffinity="0" group="1" mass="0"/>"#,
            fmt3(v.origin.as_slice()),
            quat_rpy(v.rpy)
        );
    }
}
