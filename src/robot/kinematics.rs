//! Forward kinematics of a [`Robot`], one code path generic over the scalar:
//! `f64` for poses (the recorder, checks) and [`Dual`] for the bond graph's
//! moduli, whose rates along the motion then come out exact.
//!
//! The Jacobian entries are, for each body, the world-frame velocity of its
//! centre of mass and its angular velocity in its principal axes, as linear
//! maps of the joint speeds: `v_c = sum_j Jv_j qdot_j`, `w = sum_j Jw_j qdot_j`.
//! A revolute joint with world axis `a` at world point `o` contributes
//! `Jv = a x (c - o)`, `Jw = R_p^T a`; a prismatic one `Jv = a`, `Jw = 0`.

use std::ops::{Add, Mul, Neg, Sub};

use nalgebra::{Matrix3, Vector3};

use super::{JointKind, Robot};
use crate::bondgraph::Dual;

/// What the kinematics needs of a number.
pub trait Scalar:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self> + From<f64>
{
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
}

impl Scalar for f64 {
    fn sin(self) -> f64 {
        f64::sin(self)
    }
    fn cos(self) -> f64 {
        f64::cos(self)
    }
}

impl Scalar for Dual {
    fn sin(self) -> Dual {
        Dual::sin(self)
    }
    fn cos(self) -> Dual {
        Dual::cos(self)
    }
}

type V3<S> = [S; 3];
type M3<S> = [[S; 3]; 3];

fn cm<S: Scalar>(m: &Matrix3<f64>) -> M3<S> {
    std::array::from_fn(|i| std::array::from_fn(|j| S::from(m[(i, j)])))
}
fn cv<S: Scalar>(v: &Vector3<f64>) -> V3<S> {
    [S::from(v[0]), S::from(v[1]), S::from(v[2])]
}
/// `a b` with `b` constant.
fn mm_c<S: Scalar>(a: &M3<S>, b: &Matrix3<f64>) -> M3<S> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            a[i][0] * b[(0, j)].into() + a[i][1] * b[(1, j)].into() + a[i][2] * b[(2, j)].into()
        })
    })
}
fn mm<S: Scalar>(a: &M3<S>, b: &M3<S>) -> M3<S> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
    })
}
fn mv<S: Scalar>(a: &M3<S>, v: &V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}
fn mtv<S: Scalar>(a: &M3<S>, v: &V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[0][i] * v[0] + a[1][i] * v[1] + a[2][i] * v[2])
}
fn add<S: Scalar>(a: &V3<S>, b: &V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[i] + b[i])
}
fn sub<S: Scalar>(a: &V3<S>, b: &V3<S>) -> V3<S> {
    std::array::from_fn(|i| a[i] - b[i])
}
fn scale<S: Scalar>(a: &V3<S>, s: S) -> V3<S> {
    std::array::from_fn(|i| a[i] * s)
}
fn cross<S: Scalar>(a: &V3<S>, b: &V3<S>) -> V3<S> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Rotation by angle `q` about the unit axis `a` (Rodrigues).
fn axis_angle<S: Scalar>(a: &Vector3<f64>, q: S) -> M3<S> {
    let (s, c) = (q.sin(), q.cos());
    let one_c = S::from(1.0) - c;
    let k = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]];
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let id = if i == j { c } else { S::from(0.0) };
            id + s * S::from(k[i][j]) + one_c * S::from(a[i] * a[j])
        })
    })
}

/// World pose of a body frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<S> {
    /// Origin, m.
    pub origin: V3<S>,
    /// Orientation (columns: the body axes in the world).
    pub rotation: M3<S>,
}

/// World frames of every body, and world axis and anchor of every joint.
pub struct Poses<S> {
    /// Per body.
    pub bodies: Vec<Frame<S>>,
    /// Per joint: world axis.
    pub axes: Vec<V3<S>>,
    /// Per joint: world anchor (the joint frame's origin before its motion).
    pub anchors: Vec<V3<S>>,
}

impl Robot {
    /// Forward kinematics at joint coordinates `q`.
    pub fn poses<S: Scalar>(&self, q: &[S]) -> Poses<S> {
        let zero = S::from(0.0);
        let mut p = Poses {
            bodies: Vec::with_capacity(self.bodies.len()),
            axes: vec![[zero; 3]; self.joints.len()],
            anchors: vec![[zero; 3]; self.joints.len()],
        };
        for b in &self.bodies {
            let (pr, po) = match b.parent {
                Some(k) => (p.bodies[k].rotation, p.bodies[k].origin),
                None => (cm(&Matrix3::identity()), [zero; 3]),
            };
            let r0 = mm_c(&pr, &b.rotation);
            let mut o = add(&po, &mv(&pr, &cv(&b.origin)));
            let r = match b.joint {
                Some(j) => {
                    let joint = &self.joints[j];
                    let axis = mv(&r0, &cv(&joint.axis));
                    p.axes[j] = axis;
                    p.anchors[j] = o;
                    match joint.kind {
                        JointKind::Prismatic => {
                            o = add(&o, &scale(&axis, q[j]));
                            r0
                        }
                        _ => mm(&r0, &axis_angle(&joint.axis, q[j])),
                    }
                }
                None => r0,
            };
            p.bodies.push(Frame {
                origin: o,
                rotation: r,
            });
        }
        p
    }

    /// Number of Jacobian entries: `6 x n_joints` per body.
    pub fn n_jacobian_entries(&self) -> usize {
        self.bodies.len() * 6 * self.joints.len()
    }

    /// Index of entry (body, component, joint); components 0..3 are the
    /// world-frame centre-of-mass velocity, 3..6 the angular velocity in
    /// the body's principal axes.
    pub fn jacobian_entry(&self, body: usize, component: usize, joint: usize) -> usize {
        (body * 6 + component) * self.joints.len() + joint
    }

    /// All Jacobian entries at joint coordinates `q` into `out`.
    pub fn jacobians<S: Scalar>(&self, q: &[S], out: &mut [S]) {
        let p = self.poses(q);
        let zero = S::from(0.0);
        out.fill(zero);
        for (bi, b) in self.bodies.iter().enumerate() {
            let f = &p.bodies[bi];
            let com = add(&f.origin, &mv(&f.rotation, &cv(&b.com)));
            let rp = mm_c(&f.rotation, &b.principal_axes);
            // The joints between this body and the world.
            let mut at = Some(bi);
            while let Some(k) = at {
                if let Some(j) = self.bodies[k].joint {
                    let axis = &p.axes[j];
                    let (v, w) = match self.joints[j].kind {
                        JointKind::Prismatic => (*axis, [zero; 3]),
                        _ => (cross(axis, &sub(&com, &p.anchors[j])), mtv(&rp, axis)),
                    };
                    for c in 0..3 {
                        out[self.jacobian_entry(bi, c, j)] = v[c];
                        out[self.jacobian_entry(bi, 3 + c, j)] = w[c];
                    }
                }
                at = self.bodies[k].parent;
            }
        }
    }

    /// World pose of every body frame at `q`, as nalgebra values.
    pub fn body_frames(&self, q: &[f64]) -> Vec<(Vector3<f64>, Matrix3<f64>)> {
        self.poses(q)
            .bodies
            .iter()
            .map(|f| {
                (
                    Vector3::from(f.origin),
                    Matrix3::from_fn(|i, j| f.rotation[i][j]),
                )
            })
            .collect()
    }

    /// The joint-space mass matrix at `q` from the Jacobians (rotor inertias
    /// `Je N^2` included on the diagonal), kg m^2.
    pub fn mass_matrix(&self, q: &[f64]) -> nalgebra::DMatrix<f64> {
        let n = self.joints.len();
        let mut jac = vec![0.0; self.n_jacobian_entries()];
        self.jacobians(q, &mut jac);
        let mut m = nalgebra::DMatrix::zeros(n, n);
        for (bi, b) in self.bodies.iter().enumerate() {
            for c in 0..6 {
                let inertia = if c < 3 { b.mass } else { b.principal[c - 3] };
                for r in 0..n {
                    let jr = jac[self.jacobian_entry(bi, c, r)];
                    for s in 0..n {
                        m[(r, s)] += inertia * jr * jac[self.jacobian_entry(bi, c, s)];
                    }
                }
            }
        }
        for k in 0..n {
            m[(k, k)] += self.reflected_rotor_inertia(k);
        }
        m
    }
}
