//! The arm's kinematic chain, read from its URDF (via urdf-rs), and its body
//! Jacobians over dual numbers: for each body, the world-frame velocity of
//! its centre of mass and its angular velocity in its principal axes, as
//! linear maps of the joint speeds. These are the moduli of the bond graph's
//! MTFs; their rates along the motion come out exact.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::mjcf::MjcfError;
use crate::bondgraph::Dual;

/// A rigid body of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainBody {
    /// URDF link name.
    pub name: String,
    /// Parent body (index), `None` when attached to the world.
    pub parent: Option<usize>,
    /// The joint that moves it relative to its parent, `None` when fixed.
    pub joint: Option<usize>,
    /// Joint frame origin in the parent frame, m.
    pub origin: Vector3<f64>,
    /// Joint frame orientation in the parent frame.
    pub rotation: Matrix3<f64>,
    /// Centre of mass in the body frame, m.
    pub com: Vector3<f64>,
    /// Principal axes in the body frame (columns; a proper rotation).
    pub principal_axes: Matrix3<f64>,
    /// Principal moments, kg m^2.
    pub principal: [f64; 3],
    /// Mass, kg.
    pub mass: f64,
}

/// A revolute joint of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// URDF joint name.
    pub name: String,
    /// Unit axis in the child body frame.
    pub axis: Vector3<f64>,
    /// The body it moves.
    pub body: usize,
    /// Viscous friction (URDF `<dynamics damping>`), N m s/rad.
    pub damping: f64,
}

/// A tree of rigid bodies with revolute joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// Bodies, parents before children.
    pub bodies: Vec<ChainBody>,
    /// Joints, in the order their bodies appear.
    pub joints: Vec<ChainJoint>,
}

type V3 = [Dual; 3];
type M3 = [[Dual; 3]; 3];

fn cm(m: &Matrix3<f64>) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| Dual::constant(m[(i, j)])))
}
fn mm(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
    })
}
fn mv(a: &M3, v: &V3) -> V3 {
    std::array::from_fn(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}
fn mtv(a: &M3, v: &V3) -> V3 {
    std::array::from_fn(|i| a[0][i] * v[0] + a[1][i] * v[1] + a[2][i] * v[2])
}
fn add(a: &V3, b: &V3) -> V3 {
    std::array::from_fn(|i| a[i] + b[i])
}
fn sub(a: &V3, b: &V3) -> V3 {
    std::array::from_fn(|i| a[i] - b[i])
}
fn cross(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn cv(v: &Vector3<f64>) -> V3 {
    [v[0].into(), v[1].into(), v[2].into()]
}

/// Rotation by angle `q` about the unit axis `a` (Rodrigues).
fn axis_angle(a: &Vector3<f64>, q: Dual) -> M3 {
    let (s, c) = (q.sin(), q.cos());
    let one_c = Dual::constant(1.0) - c;
    let k = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]];
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let id = if i == j { c } else { Dual::constant(0.0) };
            id + s * k[i][j] + one_c * (a[i] * a[j])
        })
    })
}

impl Chain {
    /// Reads the chain from URDF text; `path` names it in errors.
    pub fn from_urdf_str(text: &str, path: &Path) -> Result<Chain, MjcfError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| MjcfError::Urdf {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let err = |element: String, message: String| MjcfError::Element {
            path: path.to_owned(),
            element,
            message,
        };
        let children: std::collections::HashSet<&str> =
            robot.joints.iter().map(|j| j.child.link.as_str()).collect();
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !children.contains(n))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(err(
                "robot".into(),
                format!("expected one root link, found {roots:?}"),
            ));
        };
        let mut chain = Chain {
            bodies: vec![],
            joints: vec![],
        };
        // Breadth-first from the root, so parents come first.
        let mut frontier: Vec<(String, Option<usize>)> = vec![((*root).to_owned(), None)];
        while let Some((link, parent)) = frontier.pop() {
            for j in robot.joints.iter().filter(|j| j.parent.link == link) {
                let l = robot
                    .links
                    .iter()
                    .find(|l| l.name == j.child.link)
                    .ok_or_else(|| {
                        err(format!("joint \"{}\"", j.name), "child link missing".into())
                    })?;
                let el = format!("link \"{}\"", l.name);
                let inertial = &l.inertial;
                if inertial.mass.value.is_nan() || inertial.mass.value <= 0.0 {
                    return Err(err(el, "needs an <inertial> with a positive mass".into()));
                }
                let i = &inertial.inertia;
                let tensor = Matrix3::new(
                    i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
                );
                let r_in = Rotation3::from_euler_angles(
                    inertial.origin.rpy.0[0],
                    inertial.origin.rpy.0[1],
                    inertial.origin.rpy.0[2],
                )
                .into_inner();
                let (axes, principal) = if i.ixy == 0.0 && i.ixz == 0.0 && i.iyz == 0.0 {
                    (r_in, [i.ixx, i.iyy, i.izz])
                } else {
                    let eig = tensor.symmetric_eigen();
                    let mut v = eig.eigenvectors;
                    if v.determinant() < 0.0 {
                        v.column_mut(2).neg_mut();
                    }
                    (
                        r_in * v,
                        [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]],
                    )
                };
                if principal.iter().any(|x| x.is_nan() || *x <= 0.0) {
                    return Err(err(
                        el,
                        format!("principal inertia must be positive, got {principal:?}"),
                    ));
                }
                let joint = match j.joint_type {
                    urdf_rs::JointType::Fixed => None,
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                        let a = Vector3::from(j.axis.xyz.0);
                        let n = a.norm();
                        if n.is_nan() || n <= 1e-12 {
                            return Err(err(format!("joint \"{}\"", j.name), "zero axis".into()));
                        }
                        let damping = j.dynamics.as_ref().map_or(0.0, |d| d.damping);
                        if damping.is_nan() || damping < 0.0 {
                            return Err(err(
                                format!("joint \"{}\"", j.name),
                                format!("damping must be >= 0, got {damping}"),
                            ));
                        }
                        if j.dynamics.as_ref().is_some_and(|d| d.friction != 0.0) {
                            return Err(err(
                                format!("joint \"{}\"", j.name),
                                "Coulomb friction (<dynamics friction>) is not modelled in the bond graph; only damping".into(),
                            ));
                        }
                        chain.joints.push(ChainJoint {
                            name: j.name.clone(),
                            axis: a / n,
                            body: chain.bodies.len(),
                            damping,
                        });
                        Some(chain.joints.len() - 1)
                    }
                    ref t => {
                        return Err(err(
                            format!("joint \"{}\"", j.name),
                            format!("type {t:?} is not supported"),
                        ));
                    }
                };
                let o = j.origin.rpy.0;
                chain.bodies.push(ChainBody {
                    name: l.name.clone(),
                    parent,
                    joint,
                    origin: Vector3::from(j.origin.xyz.0),
                    rotation: Rotation3::from_euler_angles(o[0], o[1], o[2]).into_inner(),
                    com: Vector3::from(inertial.origin.xyz.0),
                    principal_axes: axes,
                    principal,
                    mass: inertial.mass.value,
                });
                frontier.insert(0, (l.name.clone(), Some(chain.bodies.len() - 1)));
            }
        }
        Ok(chain)
    }

    /// Number of Jacobian entries: `6 x n_joints` per body.
    pub fn n_entries(&self) -> usize {
        self.bodies.len() * 6 * self.joints.len()
    }

    /// Index of entry (body, component, joint); components 0..3 are the
    /// world-frame centre-of-mass velocity, 3..6 the angular velocity in
    /// the body's principal axes.
    pub fn entry(&self, body: usize, component: usize, joint: usize) -> usize {
        (body * 6 + component) * self.joints.len() + joint
    }

    /// All Jacobian entries at joint angles `q` (duals: value and rate).
    pub fn jacobians(&self, q: &[Dual], out: &mut [Dual]) {
        let nj = self.joints.len();
        let nb = self.bodies.len();
        // World pose of each body frame; world axis and origin of each joint.
        let mut rot: Vec<M3> = Vec::with_capacity(nb);
        let mut org: Vec<V3> = Vec::with_capacity(nb);
        let mut axis_w = vec![[Dual::default(); 3]; nj];
        let mut origin_w = vec![[Dual::default(); 3]; nj];
        for b in &self.bodies {
            let (pr, po) = match b.parent {
                Some(p) => (rot[p], org[p]),
                None => (cm(&Matrix3::identity()), [Dual::default(); 3]),
            };
            let r0 = mm(&pr, &cm(&b.rotation));
            let o = add(&po, &mv(&pr, &cv(&b.origin)));
            let r = match b.joint {
                Some(j) => {
                    axis_w[j] = mv(&r0, &cv(&self.joints[j].axis));
                    origin_w[j] = o;
                    mm(&r0, &axis_angle(&self.joints[j].axis, q[j]))
                }
                None => r0,
            };
            rot.push(r);
            org.push(o);
        }
        out.fill(Dual::default());
        for (bi, b) in self.bodies.iter().enumerate() {
            let com = add(&org[bi], &mv(&rot[bi], &cv(&b.com)));
            let rp = mm(&rot[bi], &cm(&b.principal_axes));
            // The joints between this body and the world.
            let mut at = Some(bi);
            while let Some(k) = at {
                if let Some(j) = self.bodies[k].joint {
                    let v = cross(&axis_w[j], &sub(&com, &origin_w[j]));
                    let w = mtv(&rp, &axis_w[j]);
                    for c in 0..3 {
                        out[self.entry(bi, c, j)] = v[c];
                        out[self.entry(bi, 3 + c, j)] = w[c];
                    }
                }
                at = self.bodies[k].parent;
            }
        }
    }
}
