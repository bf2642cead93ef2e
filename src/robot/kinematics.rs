//! Forward kinematics of a [`Robot`], one code path generic over the scalar:
//! `f64` for poses (the recorder, checks), [`Dual`](crate::bondgraph::Dual)
//! for the bond graph's moduli, whose rates along the motion then come out
//! exact, and [`Term`](crate::bondgraph::symbolic::Term) for the
//! expressions `graph --export` writes.
//!
//! The Jacobian entries are, for each body, the world-frame velocity of its
//! centre of mass and its angular velocity in its principal axes, as linear
//! maps of the joint speeds: `v_c = sum_j Jv_j qdot_j`, `w = sum_j Jw_j qdot_j`.
//! A revolute joint with world axis `a` at world point `o` contributes
//! `Jv = a x (c - o)`, `Jw = R_p^T a`; a prismatic one `Jv = a`, `Jw = 0`.

use nalgebra::{Matrix3, Vector3};

use super::{Body, Joint, JointKind, Robot};

/// What the kinematics needs of a number: the engine's traceable
/// operations (arithmetic, sine, cosine), so the same code runs over `f64`,
/// [`Dual`](crate::bondgraph::Dual), the compiler's traced numbers and
/// symbolic terms.
pub use crate::bondgraph::expr::Traceable as Scalar;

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
    /// Per follower (mimic joint): world axis.
    pub follower_axes: Vec<V3<S>>,
    /// Per follower: world anchor.
    pub follower_anchors: Vec<V3<S>>,
}

impl Robot {
    /// The joint that moves body `b`: its own, or the mimic joint that moves
    /// it; `None` for a welded body.
    pub fn joint_of(&self, b: &Body) -> Option<&Joint> {
        match (b.joint, b.follower) {
            (Some(j), _) => Some(&self.joints[j]),
            (None, Some(f)) => Some(&self.followers[f].joint),
            (None, None) => None,
        }
    }

    /// The joint that moves body `b` and its coordinate at `q` (one per
    /// independent joint): its own joint's, or a follower's, from its
    /// leader's. `None` for a welded body.
    pub fn moving_joint<S: Scalar>(&self, b: &Body, q: &[S]) -> Option<(&Joint, S)> {
        match (b.joint, b.follower) {
            (Some(j), _) => Some((&self.joints[j], q[j])),
            (None, Some(f)) => {
                let x = &self.followers[f];
                Some((&x.joint, x.coordinate(q[x.leader])))
            }
            (None, None) => None,
        }
    }

    /// Forward kinematics at joint coordinates `q`.
    pub fn poses<S: Scalar>(&self, q: &[S]) -> Poses<S> {
        let zero = S::from(0.0);
        let mut p = Poses {
            bodies: Vec::with_capacity(self.bodies.len()),
            axes: vec![[zero; 3]; self.joints.len()],
            anchors: vec![[zero; 3]; self.joints.len()],
            follower_axes: vec![[zero; 3]; self.followers.len()],
            follower_anchors: vec![[zero; 3]; self.followers.len()],
        };
        for b in &self.bodies {
            let (pr, po) = match b.parent {
                Some(k) => (p.bodies[k].rotation, p.bodies[k].origin),
                None => (cm(&Matrix3::identity()), [zero; 3]),
            };
            let r0 = mm_c(&pr, &b.rotation);
            let mut o = add(&po, &mv(&pr, &cv(&b.origin)));
            let r = match self.moving_joint(b, q) {
                Some((joint, qj)) => {
                    let axis = mv(&r0, &cv(&joint.axis));
                    match (b.joint, b.follower) {
                        (Some(j), _) => {
                            p.axes[j] = axis;
                            p.anchors[j] = o;
                        }
                        (None, Some(f)) => {
                            p.follower_axes[f] = axis;
                            p.follower_anchors[f] = o;
                        }
                        (None, None) => {}
                    }
                    match joint.kind {
                        JointKind::Prismatic => {
                            o = add(&o, &scale(&axis, qj));
                            r0
                        }
                        _ => mm(&r0, &axis_angle(&joint.axis, qj)),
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

    /// The joint column body `b` contributes to at poses `p`: the
    /// independent joint it adds to (its own, or its follower's leader),
    /// the joint that moves it, that joint's world axis and anchor, and a
    /// follower's multiplier (`None` for an own joint); `None` for a welded
    /// body.
    #[allow(clippy::type_complexity)]
    fn column<'r, S: Scalar>(
        &'r self,
        b: &Body,
        p: &Poses<S>,
    ) -> Option<(usize, &'r Joint, V3<S>, V3<S>, Option<f64>)> {
        match (b.joint, b.follower) {
            (Some(j), _) => Some((j, &self.joints[j], p.axes[j], p.anchors[j], None)),
            (None, Some(f)) => {
                let x = &self.followers[f];
                Some((
                    x.leader,
                    &x.joint,
                    p.follower_axes[f],
                    p.follower_anchors[f],
                    Some(x.multiplier),
                ))
            }
            (None, None) => None,
        }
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
            // The joints between this body and the world. A follower's
            // column, times its multiplier, adds to its leader's (which may
            // be on the path too, so with followers every column
            // accumulates; without, each entry is written once, as before).
            let mut at = Some(bi);
            while let Some(k) = at {
                let body = &self.bodies[k];
                if let Some((j, joint, axis, anchor, times)) = self.column(body, &p) {
                    let times = times.map(S::from);
                    let (v, w) = match joint.kind {
                        JointKind::Prismatic => (axis, [zero; 3]),
                        _ => (cross(&axis, &sub(&com, &anchor)), mtv(&rp, &axis)),
                    };
                    let (v, w) = match times {
                        Some(m) => (scale(&v, m), scale(&w, m)),
                        None => (v, w),
                    };
                    let mimics = !self.followers.is_empty();
                    for c in 0..3 {
                        let (ev, ew) = (
                            self.jacobian_entry(bi, c, j),
                            self.jacobian_entry(bi, 3 + c, j),
                        );
                        if mimics {
                            out[ev] = out[ev] + v[c];
                            out[ew] = out[ew] + w[c];
                        } else {
                            out[ev] = v[c];
                            out[ew] = w[c];
                        }
                    }
                }
                at = body.parent;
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

    /// The torque (force) on each joint that balances gravity `gravity`
    /// (m/s^2 along world -z) at `q`: `sum over bodies of m g dz_c/dq`.
    ///
    /// Without the Jacobians: a body's centre-of-mass Jacobian column for a
    /// revolute joint is `a x (c - o)` (world axis `a`, anchor `o`), the
    /// same for every body the joint moves, so the joint's share is
    /// `g (a x (S - M o))_z` with `M` and `S` the mass and first moment
    /// `sum m c` of the subtree below the joint; a prismatic joint's is
    /// `g M a_z`; a mimic follower's, times its multiplier, goes to its
    /// leader. One forward-kinematics pass and one pass from the leaves:
    /// `O(bodies)`, where the Jacobians cost `O(bodies x joints)` (the
    /// controller asks this at every step of a closed loop). The sums are
    /// in another order than the Jacobians' `sum over bodies of m g Jz`, so
    /// the two agree to rounding, not to the bit.
    pub fn gravity_torques(&self, q: &[f64], gravity: f64, out: &mut [f64]) {
        let p = self.poses(q);
        let n = self.bodies.len();
        let mut mass = Vec::with_capacity(n);
        let mut moment = Vec::with_capacity(n);
        for (b, f) in self.bodies.iter().zip(&p.bodies) {
            let c = add(&f.origin, &mv(&f.rotation, &cv(&b.com)));
            mass.push(b.mass);
            moment.push(scale(&c, b.mass));
        }
        // Every body comes after its parent (as `poses` needs), so one
        // backward pass gathers each subtree into its root.
        for b in (0..n).rev() {
            if let Some(k) = self.bodies[b].parent {
                mass[k] += mass[b];
                moment[k] = add(&moment[k], &moment[b]);
            }
        }
        out.fill(0.0);
        for (b, body) in self.bodies.iter().enumerate() {
            let Some((j, joint, axis, anchor, times)) = self.column(body, &p) else {
                continue;
            };
            let share = match joint.kind {
                JointKind::Prismatic => mass[b] * axis[2],
                _ => cross(&axis, &sub(&moment[b], &scale(&anchor, mass[b])))[2],
            };
            out[j] += gravity * times.unwrap_or(1.0) * share;
        }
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

    /// Each joint's own dissipation at `q`: the slope at rest of its
    /// viscous and Coulomb friction plus `extra[k]` (a controller's
    /// derivative gain), `c_k = damping + F / v_s + extra` (N m s/rad or
    /// N s/m), and the inertia it moves with every other joint free,
    /// `1 / (M^-1)_kk` (kg m^2 or kg). `c_k (M^-1)_kk` is the rate of the
    /// joint's decay when the others are slow: the fastest bounds an
    /// explicit scheme's step (RK4's limit is 2.785 over it). `None` when
    /// the mass matrix is singular. Independent joints only: a mimic
    /// follower's own damping and friction, which act on its leader times
    /// the multiplier squared, are not counted (the estimate is then low,
    /// and names no cause rather than a wrong one).
    /// `O(bodies x joints^2 + joints^3)`.
    pub fn dissipation_at(&self, q: &[f64], extra: &[f64]) -> Option<Vec<(f64, f64)>> {
        let inv = self.mass_matrix(q).try_inverse()?;
        Some(
            self.dissipation_slopes(extra)
                .into_iter()
                .enumerate()
                .map(|(k, slope)| (slope, 1.0 / inv[(k, k)]))
                .collect(),
        )
    }

    /// Each joint's own dissipation's slope at rest, `damping + F / v_s +
    /// extra[k]` (N m s/rad or N s/m; see [`Robot::dissipation_at`]).
    pub fn dissipation_slopes(&self, extra: &[f64]) -> Vec<f64> {
        self.joints
            .iter()
            .enumerate()
            .map(|(k, j)| {
                let friction = j.friction.map_or(0.0, |f| f.force / f.speed);
                j.damping + friction + extra.get(k).copied().unwrap_or(0.0)
            })
            .collect()
    }

    /// `M(q) v` (kg m^2 times `v`'s unit per joint) without forming `M`:
    /// each body's six velocity components under `v` (`J_b v`), then their
    /// momenta back through the same Jacobian (`J_b^T I_b J_b v`), plus the
    /// rotors' `Je N^2 v_k`. `O(bodies x joints)`, where the matrix is
    /// `O(bodies x joints^2)`: for a 101-joint robot that is what a
    /// plausibility check sampled 400 times per motion can afford. The sums
    /// are in another order than [`Robot::mass_matrix`]'s, so the two agree
    /// to rounding, not to the bit.
    pub fn mass_matrix_times(&self, q: &[f64], v: &[f64]) -> Vec<f64> {
        let n = self.joints.len();
        let mut jac = vec![0.0; self.n_jacobian_entries()];
        self.jacobians(q, &mut jac);
        let mut out: Vec<f64> = (0..n)
            .map(|k| self.reflected_rotor_inertia(k) * v[k])
            .collect();
        for (bi, b) in self.bodies.iter().enumerate() {
            for c in 0..6 {
                let inertia = if c < 3 { b.mass } else { b.principal[c - 3] };
                let row = &jac[self.jacobian_entry(bi, c, 0)..][..n];
                let speed: f64 = row.iter().zip(v).map(|(j, x)| j * x).sum();
                let momentum = inertia * speed;
                for (o, j) in out.iter_mut().zip(row) {
                    *o += j * momentum;
                }
            }
        }
        out
    }

    /// The diagonal of [`Robot::mass_matrix`] at `q` (each joint's
    /// effective inertia with every other joint held), without the rest:
    /// `O(bodies x joints)`, where the whole matrix is `O(bodies x
    /// joints^2)` (11 s for a 1,000-link chain, for a caller that reads the
    /// diagonal only).
    pub fn mass_matrix_diagonal(&self, q: &[f64]) -> Vec<f64> {
        let n = self.joints.len();
        let mut jac = vec![0.0; self.n_jacobian_entries()];
        self.jacobians(q, &mut jac);
        // The same sums in the same order as the whole matrix's, so the
        // two agree to the bit.
        let mut d = vec![0.0; n];
        for (bi, b) in self.bodies.iter().enumerate() {
            for c in 0..6 {
                let inertia = if c < 3 { b.mass } else { b.principal[c - 3] };
                for (r, dr) in d.iter_mut().enumerate() {
                    let jr = jac[self.jacobian_entry(bi, c, r)];
                    *dr += inertia * jr * jr;
                }
            }
        }
        for (k, dk) in d.iter_mut().enumerate() {
            *dk += self.reflected_rotor_inertia(k);
        }
        d
    }
}

/// Moduli per body in the recursive form: 6 rows (the centre-of-mass
/// velocity `C` and the angular velocity `W`, both in the body's principal
/// frame) by 7 columns (the parent's `W` and `C`, and the body's own joint
/// speed), then 3 for the world-z row of the principal frame (gravity).
pub const RECURSIVE_PER_BODY: usize = 6 * 7 + 3;

fn skew<S: Scalar>(v: &V3<S>) -> M3<S> {
    let z = S::from(0.0);
    [[z, -v[2], v[1]], [v[2], z, -v[0]], [-v[1], v[0], z]]
}
fn mtm<S: Scalar>(a: &M3<S>, b: &M3<S>) -> M3<S> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[0][i] * b[0][j] + a[1][i] * b[1][j] + a[2][i] * b[2][j])
    })
}
fn msub<S: Scalar>(a: &M3<S>, b: &M3<S>) -> M3<S> {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][j] - b[i][j]))
}
fn mneg<S: Scalar>(a: &M3<S>) -> M3<S> {
    std::array::from_fn(|i| std::array::from_fn(|j| -a[i][j]))
}

impl Robot {
    /// Index of a recursive modulus: body, row (0..3: `C`, 3..6: `W`),
    /// column (0..3: parent `W`, 3..6: parent `C`, 6: own joint speed).
    pub fn recursive_entry(&self, body: usize, row: usize, col: usize) -> usize {
        body * RECURSIVE_PER_BODY + row * 7 + col
    }

    /// Index of body `body`'s gravity modulus `k` (world z of its principal axis `k`).
    pub fn gravity_entry(&self, body: usize, k: usize) -> usize {
        body * RECURSIVE_PER_BODY + 42 + k
    }

    /// The moduli of the recursive (linear-size) form at `q`: for each body
    /// `i` with parent `p`, joint rotation `R` (child in parent), principal
    /// axes `A_i`, `A_p`, lever `d = r_i - c_p` from the parent's centre of
    /// mass to the joint, and `B = R^T A_p`:
    ///
    /// ```text
    /// W_i = A_i^T B W_p                                    + A_i^T s qdot   (hinge)
    /// C_i = A_i^T B C_p + A_i^T (-R^T [d]x A_p - [c_i]x B) W_p + A_i^T (s x c_i) qdot (hinge)
    ///                                                      + A_i^T s qdot   (slider)
    /// ```
    ///
    /// Each entry depends on the body's own joint coordinate only (a slider's
    /// lever arm on its own travel); the gravity row `z^T R_world A_i` on the
    /// ancestors', computed in the same pass.
    pub fn recursive_moduli<S: Scalar>(&self, q: &[S], out: &mut [S]) {
        let zero = S::from(0.0);
        out.fill(zero);
        let mut world: Vec<M3<S>> = Vec::with_capacity(self.bodies.len());
        for (i, b) in self.bodies.iter().enumerate() {
            let (r0, mut r_i) = (cm::<S>(&b.rotation), cv::<S>(&b.origin));
            let (rot, axis) = match self.moving_joint(b, q) {
                Some((joint, qj)) => match joint.kind {
                    JointKind::Prismatic => {
                        let s = mv(&r0, &cv(&joint.axis));
                        r_i = add(&r_i, &scale(&s, qj));
                        (r0, Some((cv::<S>(&joint.axis), true)))
                    }
                    _ => (
                        mm(&r0, &axis_angle(&joint.axis, qj)),
                        Some((cv::<S>(&joint.axis), false)),
                    ),
                },
                None => (r0, None),
            };
            let a_i = cm::<S>(&b.principal_axes);
            let c_i = cv::<S>(&b.com);
            let mut w = match b.parent {
                Some(p) => mm(&world[p], &rot),
                None => rot,
            };
            // Named when written out: each body's world rotation, which its
            // children and its gravity row read.
            for (r, row) in w.iter_mut().enumerate() {
                for (c, x) in row.iter_mut().enumerate() {
                    *x = x.label(|| format!("R_{}_{}{}", b.name, r + 1, c + 1));
                }
            }
            // Gravity row: z^T R_world A_i.
            let wa = mm(&w, &a_i);
            for k in 0..3 {
                out[self.gravity_entry(i, k)] = wa[2][k];
            }
            world.push(w);
            if let Some(p) = b.parent {
                let parent = &self.bodies[p];
                let a_p = cm::<S>(&parent.principal_axes);
                let d = sub(&r_i, &cv(&parent.com));
                let bm = mtm(&rot, &a_p); // R^T A_p
                let ww = mtm(&a_i, &bm); // A_i^T B
                let lever = msub(
                    &mneg(&mtm(&rot, &mm(&skew(&d), &a_p))),
                    &mm(&skew(&c_i), &bm),
                );
                let cw = mtm(&a_i, &lever);
                for r in 0..3 {
                    for c in 0..3 {
                        out[self.recursive_entry(i, r, c)] = cw[r][c];
                        out[self.recursive_entry(i, r, 3 + c)] = ww[r][c];
                        out[self.recursive_entry(i, 3 + r, c)] = ww[r][c];
                    }
                }
            }
            if let Some((s, slider)) = axis {
                let own_w = mtv(&a_i, &s);
                let own_c = if slider {
                    own_w
                } else {
                    mtv(&a_i, &cross(&s, &c_i))
                };
                for r in 0..3 {
                    out[self.recursive_entry(i, r, 6)] = own_c[r];
                    if !slider {
                        out[self.recursive_entry(i, 3 + r, 6)] = own_w[r];
                    }
                }
            }
        }
    }

    /// The body Jacobians in the recursive form's components: per body the
    /// centre-of-mass velocity in its principal frame (components 0..3) and
    /// its angular velocity there (3..6), indexed as [`Robot::jacobian_entry`].
    pub fn principal_jacobians(&self, q: &[f64], out: &mut [f64]) {
        self.jacobians(q, out);
        let frames = self.body_frames(q);
        let nj = self.joints.len();
        for (b, body) in self.bodies.iter().enumerate() {
            let ra = frames[b].1 * body.principal_axes;
            for j in 0..nj {
                let v = Vector3::from_fn(|c, _| out[self.jacobian_entry(b, c, j)]);
                let local = ra.transpose() * v;
                for c in 0..3 {
                    out[self.jacobian_entry(b, c, j)] = local[c];
                }
            }
        }
    }
}
