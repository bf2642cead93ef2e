//! How two MuJoCo versions' models of one robot differ: the joint-space
//! mass matrix, the bias forces and every body's frame at poses along the
//! robot's motions.
//!
//! The bond graph is checked against MuJoCo; this checks MuJoCo against
//! itself. Both versions load the same MJCF (or URDF), so they should
//! compute the same rigid-body quantities to round-off; a difference above
//! that is an importer or an algorithm that changed between releases
//! (MuJoCo issue 3559: 3.12.0's URDF importer dropped a rotated inertial
//! frame, M = 1.0 where 2.2.2 and 4.0 give 2.0). The check passes when each
//! quantity's largest difference, relative to that quantity's largest
//! magnitude at the pose, is within the `[versions]` bound of the tolerance
//! file. Cost: per pose one `mj_forward` per model and O(nv^2 + bodies)
//! comparisons.

use crate::mujoco::{Data, Model, MujocoError};

use super::scenario::Scenario;

/// The largest difference of one quantity over the poses.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Deviation {
    /// Largest |a - b| (the quantity's units: kg m^2, N m, m, or 1 for a
    /// rotation matrix's entries).
    pub max_abs: f64,
    /// That, divided by the largest |a| of the quantity at the same pose
    /// (the worst pose's ratio).
    pub relative: f64,
    /// Where the worst ratio is: the pose and the entry.
    pub at: String,
}

impl Deviation {
    fn new() -> Deviation {
        Deviation {
            max_abs: 0.0,
            relative: 0.0,
            at: String::new(),
        }
    }

    /// Folds in one pose's values of the quantity, `a` against `b`; `name(k)`
    /// names entry k.
    fn add(&mut self, pose: &str, a: &[f64], b: &[f64], name: impl Fn(usize) -> String) {
        let scale = a.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let (k, d) = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .enumerate()
            .fold((0, 0.0_f64), |best, (k, d)| {
                if d > best.1 || d.is_nan() {
                    (k, d)
                } else {
                    best
                }
            });
        self.max_abs = self.max_abs.max(d);
        let rel = if scale > 0.0 {
            d / scale
        } else if d > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        if rel > self.relative || rel.is_nan() || self.at.is_empty() {
            self.relative = rel;
            self.at = format!("{pose}, {}", name(k));
        }
    }
}

/// Two versions' models of one scenario compared.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VersionDifference {
    /// The scenario's name (without the version suffix).
    pub scenario: String,
    /// The version compared against, e.g. "2.2.2".
    pub reference: String,
    /// The other version, e.g. "4.1.0".
    pub other: String,
    /// How many poses.
    pub poses: usize,
    /// The joint-space mass matrix `M(q)` (armature included), kg m^2.
    pub mass_matrix: Deviation,
    /// The bias forces `c(q, qd) + g(q)`, N m or N.
    pub bias: Deviation,
    /// Every body's position in the world, m.
    pub positions: Deviation,
    /// Every body's orientation in the world (rotation matrix entries).
    pub orientations: Deviation,
    /// The bound on each relative difference.
    pub bound: f64,
    /// Every relative difference within the bound.
    pub pass: bool,
}

/// The poses: each motion's reference at `per_motion` evenly spaced times
/// from its start to its end, angles and speeds.
pub fn poses(scenario: &Scenario, per_motion: usize) -> Vec<(String, Vec<f64>, Vec<f64>)> {
    let mut out = Vec::new();
    for (name, t) in scenario.motions() {
        let n = per_motion.max(1);
        for k in 0..n {
            let time = if n == 1 {
                0.0
            } else {
                t.duration() * k as f64 / (n - 1) as f64
            };
            let r = t.at(time);
            out.push((
                format!("motion {name} at t = {time} s"),
                r.iter().map(|x| x.q).collect(),
                r.iter().map(|x| x.qd).collect(),
            ));
        }
    }
    out
}

/// One model's mass matrix, bias forces, body positions and orientations at
/// a pose (the scenario's joints, followers where their constraints hold
/// them).
fn evaluate(
    scenario: &Scenario,
    model: &Model,
    q: &[f64],
    qd: &[f64],
) -> Result<[Vec<f64>; 4], MujocoError> {
    let mut data = Data::new(model);
    let robot = scenario.trusted();
    for (k, j) in robot.joints.iter().enumerate() {
        let id = model.joint_id(&j.name)?;
        data.qpos_mut()[model.joint_qpos_adr(id)] = q[k];
        data.qvel_mut()[model.joint_dof_adr(id)] = qd[k];
    }
    for f in &robot.followers {
        let id = model.joint_id(&f.joint.name)?;
        data.qpos_mut()[model.joint_qpos_adr(id)] = f.coordinate(q[f.leader]);
        data.qvel_mut()[model.joint_dof_adr(id)] = f.multiplier * qd[f.leader];
    }
    data.forward()?;
    Ok([
        data.full_mass_matrix(),
        data.qfrc_bias().to_vec(),
        data.xpos().to_vec(),
        data.xmat().to_vec(),
    ])
}

/// Compares `other`'s MuJoCo model with `reference`'s (the same robot in two
/// versions, the scenario called `name`) at [`poses`]; `bound` is the
/// largest relative difference that passes.
pub fn compare(
    name: &str,
    reference: &Scenario,
    other: &Scenario,
    per_motion: usize,
    bound: f64,
) -> Result<VersionDifference, MujocoError> {
    let (ma, mb) = (reference.mujoco_model(), other.mujoco_model());
    let nv = ma.nv();
    let body = |k: usize| ma.body_name(k).unwrap_or_else(|| format!("body {k}"));
    let mut d = [
        Deviation::new(),
        Deviation::new(),
        Deviation::new(),
        Deviation::new(),
    ];
    let poses = poses(reference, per_motion);
    for (label, q, qd) in &poses {
        let a = evaluate(reference, ma, q, qd)?;
        let b = evaluate(reference, mb, q, qd)?;
        if a.iter().zip(&b).any(|(x, y)| x.len() != y.len()) {
            return Err(MujocoError::Load {
                version: mb.version(),
                path: other.name().into(),
                message: format!(
                    "its model has {} degrees of freedom and {} bodies, {} has {} and {}",
                    mb.nv(),
                    mb.nbody(),
                    ma.version(),
                    nv,
                    ma.nbody()
                ),
            });
        }
        d[0].add(label, &a[0], &b[0], |k| {
            format!("M[{}][{}]", k / nv, k % nv)
        });
        d[1].add(label, &a[1], &b[1], |k| format!("bias[{k}]"));
        d[2].add(label, &a[2], &b[2], |k| {
            format!("position of {}", body(k / 3))
        });
        d[3].add(label, &a[3], &b[3], |k| {
            format!("orientation of {}", body(k / 9))
        });
    }
    let pass = d.iter().all(|x| x.relative <= bound);
    let [mass_matrix, bias, positions, orientations] = d;
    Ok(VersionDifference {
        scenario: name.to_owned(),
        reference: ma.version().to_string(),
        other: mb.version().to_string(),
        poses: poses.len(),
        mass_matrix,
        bias,
        positions,
        orientations,
        bound,
        pass,
    })
}

impl VersionDifference {
    /// One line per quantity, for the terminal.
    pub fn lines(&self) -> Vec<String> {
        let mut v = vec![format!(
            "MuJoCo {} against {} on {} ({} poses): {}",
            self.other,
            self.reference,
            self.scenario,
            self.poses,
            if self.pass { "pass" } else { "FAIL" }
        )];
        for (name, x) in [
            ("mass matrix", &self.mass_matrix),
            ("bias forces", &self.bias),
            ("body positions", &self.positions),
            ("body orientations", &self.orientations),
        ] {
            v.push(format!(
                "  {name:<17} max |diff| {:.2e}, relative {:.2e} (bound {:.0e}) at {}",
                x.max_abs, x.relative, self.bound, x.at
            ));
        }
        v
    }
}
