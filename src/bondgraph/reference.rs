//! Reference models with closed-form answers, kept together so every
//! integrator is checked on all of them by one harness (see
//! `tests/bondgraph_reference.rs`). Each builds a graph with the engine's
//! public API and knows its exact solution where one exists.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::compile::Model;
use super::graph::{BondGraph, Kind, Law, Modulus, Signal, Source, Variable};
use super::trace::Sym;

/// A reference problem.
pub struct Reference {
    /// Short name.
    pub name: &'static str,
    /// The compiled model.
    pub model: Model,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Inputs (held constant).
    pub u: Vec<f64>,
    /// Length of the run, s.
    pub t_end: f64,
    /// The exact state at time t, when known in closed form.
    pub exact: Option<Box<dyn Fn(f64) -> Vec<f64> + Send + Sync>>,
}

fn lin(v: f64) -> Law {
    Law::Linear(v)
}

/// Exact solution of a linear model `x' = A x + g` from `x0`: the matrix
/// exponential of the augmented system (closed form for constant inputs).
pub fn linear_exact(
    a: DMatrix<f64>,
    g: DVector<f64>,
    x0: Vec<f64>,
) -> impl Fn(f64) -> Vec<f64> + Send + Sync {
    let n = a.nrows();
    let mut aug = DMatrix::zeros(n + 1, n + 1);
    aug.view_mut((0, 0), (n, n)).copy_from(&a);
    aug.view_mut((0, n), (n, 1)).copy_from(&g);
    let mut z0 = DVector::from_vec(x0);
    z0 = z0.push(1.0);
    move |t| {
        let z = (&aug * t).exp() * &z0;
        z.iter().take(n).copied().collect()
    }
}

/// Series RC charged from a constant source: `q(t) = C V (1 - exp(-t / RC))`.
pub fn rc() -> Reference {
    let (v, r, c) = (5.0, 2.0, 0.5);
    let mut g = BondGraph::new();
    let se = g.add("V", Kind::Se(Source::Constant(v))).unwrap();
    let j = g.add("J", Kind::One).unwrap();
    let rr = g.add("R", Kind::R(lin(r))).unwrap();
    let cc = g.add("C", Kind::C(lin(c))).unwrap();
    g.bond("b1", se.port(), j.port()).unwrap();
    g.bond("b2", j.port(), rr.port()).unwrap();
    g.bond("b3", j.port(), cc.port()).unwrap();
    Reference {
        name: "RC",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0],
        u: vec![],
        t_end: 3.0,
        exact: Some(Box::new(move |t| {
            vec![c * v * (1.0 - (-t / (r * c)).exp())]
        })),
    }
}

/// Series RLC driven by a step: natural frequency `1/sqrt(LC)`, damping ratio
/// `R/2 sqrt(C/L)` (underdamped here: zeta = 0.25).
pub fn rlc() -> Reference {
    let (v, r, l, c) = (1.0, 0.5, 1.0, 1.0);
    let mut g = BondGraph::new();
    let se = g.add("V", Kind::Se(Source::Constant(v))).unwrap();
    let j = g.add("J", Kind::One).unwrap();
    let ll = g.add("L", Kind::I(lin(l))).unwrap();
    let rr = g.add("R", Kind::R(lin(r))).unwrap();
    let cc = g.add("C", Kind::C(lin(c))).unwrap();
    g.bond("b1", se.port(), j.port()).unwrap();
    g.bond("b2", j.port(), ll.port()).unwrap();
    g.bond("b3", j.port(), rr.port()).unwrap();
    g.bond("b4", j.port(), cc.port()).unwrap();
    let wn = 1.0 / (l * c).sqrt();
    let zeta = r / 2.0 * (c / l).sqrt();
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    Reference {
        name: "RLC",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0, 0.0],
        u: vec![],
        t_end: 10.0,
        exact: Some(Box::new(move |t| {
            let e = (-zeta * wn * t).exp();
            let s = zeta / (1.0 - zeta * zeta).sqrt();
            let q = c * v * (1.0 - e * ((wd * t).cos() + s * (wd * t).sin()));
            // i = dq/dt = C V e wn / sqrt(1 - zeta^2) sin(wd t)
            let i = c * v * e * wn / (1.0 - zeta * zeta).sqrt() * (wd * t).sin();
            vec![l * i, q]
        })),
    }
}

/// The DC motor's parameters used by [`dc_motor`] and [`motor_gearbox`]:
/// (V, R, L, K, J, b).
pub const MOTOR: (f64, f64, f64, f64, f64, f64) = (12.0, 2.3, 5.4e-3, 0.39, 2.0e-3, 1.0e-3);

/// DC motor with rotor inertia and viscous friction driven by a voltage
/// input: steady speed `K V / (R b + K^2)`, two real time constants.
pub fn dc_motor() -> Reference {
    let (v, r, l, k, j, b) = MOTOR;
    let mut g = BondGraph::new();
    let u = g.add_input("V").unwrap();
    let se = g.add("Vs", Kind::Se(Source::Input(u))).unwrap();
    let ji = g.add("Ji", Kind::One).unwrap();
    let ll = g.add("L", Kind::I(lin(l))).unwrap();
    let rr = g.add("R", Kind::R(lin(r))).unwrap();
    let gy = g.add("K", Kind::Gy(Modulus::Constant(k))).unwrap();
    let jw = g.add("Jw", Kind::One).unwrap();
    let jj = g.add("J", Kind::I(lin(j))).unwrap();
    let bb = g.add("b", Kind::R(lin(b))).unwrap();
    g.bond("b1", se.port(), ji.port()).unwrap();
    g.bond("b2", ji.port(), ll.port()).unwrap();
    g.bond("b3", ji.port(), rr.port()).unwrap();
    g.bond("b4", ji.port(), gy.p1()).unwrap();
    g.bond("b5", gy.p2(), jw.port()).unwrap();
    g.bond("b6", jw.port(), jj.port()).unwrap();
    g.bond("b7", jw.port(), bb.port()).unwrap();
    let a = DMatrix::from_row_slice(2, 2, &[-r / l, -k / j, k / l, -b / j]);
    let gv = DVector::from_vec(vec![v, 0.0]);
    Reference {
        name: "DC motor",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0, 0.0],
        u: vec![v],
        // Within the transient (mechanical time constant J R / K^2 = 30 ms),
        // so integration errors have not decayed away.
        t_end: 0.05,
        exact: Some(Box::new(linear_exact(a, gv, vec![0.0, 0.0]))),
    }
}

/// Gear ratio of [`motor_gearbox`] and its load inertia and friction.
pub const GEARBOX: (f64, f64, f64) = (20.0, 0.3, 0.05);

/// Motor, gearbox (TF) and load: the load inertia takes integral causality,
/// the rotor inertia derivative causality, and the engine must find
/// `J_eq = J_L + N^2 J_m` at the load.
pub fn motor_gearbox() -> Reference {
    let (v, r, l, k, jm, _) = MOTOR;
    let (n, jl, bl) = GEARBOX;
    let mut g = BondGraph::new();
    let se = g.add("Vs", Kind::Se(Source::Constant(v))).unwrap();
    let ji = g.add("Ji", Kind::One).unwrap();
    let ll = g.add("L", Kind::I(lin(l))).unwrap();
    let rr = g.add("R", Kind::R(lin(r))).unwrap();
    let gy = g.add("K", Kind::Gy(Modulus::Constant(k))).unwrap();
    let jw = g.add("Jmotor", Kind::One).unwrap();
    let tf = g.add("N", Kind::Tf(Modulus::Constant(1.0 / n))).unwrap();
    let jload = g.add("Jload", Kind::One).unwrap();
    // The load inertia first: SCAP gives it integral causality.
    let il = g.add("JL", Kind::I(lin(jl))).unwrap();
    let im = g.add("Jm", Kind::I(lin(jm))).unwrap();
    let bb = g.add("bL", Kind::R(lin(bl))).unwrap();
    g.bond("b1", se.port(), ji.port()).unwrap();
    g.bond("b2", ji.port(), ll.port()).unwrap();
    g.bond("b3", ji.port(), rr.port()).unwrap();
    g.bond("b4", ji.port(), gy.p1()).unwrap();
    g.bond("b5", gy.p2(), jw.port()).unwrap();
    g.bond("b6", jw.port(), im.port()).unwrap();
    g.bond("b7", jw.port(), tf.p1()).unwrap();
    g.bond("b8", tf.p2(), jload.port()).unwrap();
    g.bond("b9", jload.port(), il.port()).unwrap();
    g.bond("b10", jload.port(), bb.port()).unwrap();
    // At the load: J_eq w' = N K i - bL w, L i' = V - R i - K N w.
    let jeq = jl + n * n * jm;
    // States in model order: p_L (I elements first: L then JL), i.e. [L i, JL w].
    let a = DMatrix::from_row_slice(
        2,
        2,
        &[-r / l, -k * n / jl, n * k * jl / (l * jeq), -bl / jeq],
    );
    // d(JL w)/dt = JL w' = JL/Jeq (N K i - bL w) with i = pL/L, w = pJL/JL.
    let gv = DVector::from_vec(vec![v, 0.0]);
    Reference {
        name: "motor + gearbox + load",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0, 0.0],
        u: vec![],
        // Within the transient (J_eq R / (N K)^2 = 42 ms).
        t_end: 0.1,
        exact: Some(Box::new(linear_exact(a, gv, vec![0.0, 0.0]))),
    }
}

/// Pendulum parameters: (m, l, I_c, g).
pub const PENDULUM: (f64, f64, f64, f64) = (0.8, 0.5, 0.02, 9.81);

/// A rigid pendulum: rotational inertia `I_c` at the pivot junction
/// (integral), the bob's mass on the horizontal and vertical centre-of-mass
/// velocities through MTFs `l cos(theta)` and `l sin(theta)` (derivative
/// causality), gravity as Se. Small-angle period
/// `2 pi sqrt((I_c + m l^2) / (m g l))`; energy is conserved.
pub fn pendulum(theta0: f64) -> Reference {
    let (m, l, ic, grav) = PENDULUM;
    let mut g = BondGraph::new();
    let jw = g.add("pivot", Kind::One).unwrap();
    let icz = g.add("Ic", Kind::I(lin(ic))).unwrap();
    let bw = g.bond("bw", jw.port(), icz.port()).unwrap();
    let theta = g.add_displacement("theta", bw).unwrap();
    let cos_mod = Modulus::Modulated {
        f: Arc::new(move |i| i.displacements[0].cos() * l),
        displacements: vec![theta],
        signals: vec![],
        traced: Some(Arc::new(move |i| i.displacements[0].cos() * Sym::from(l))),
    };
    let sin_mod = Modulus::Modulated {
        f: Arc::new(move |i| i.displacements[0].sin() * l),
        displacements: vec![theta],
        signals: vec![],
        traced: Some(Arc::new(move |i| i.displacements[0].sin() * Sym::from(l))),
    };
    let tx = g.add("Tx", Kind::Tf(cos_mod)).unwrap();
    let tz = g.add("Tz", Kind::Tf(sin_mod)).unwrap();
    let jx = g.add("vx", Kind::One).unwrap();
    let jz = g.add("vz", Kind::One).unwrap();
    let mx = g.add("mx", Kind::I(lin(m))).unwrap();
    let mz = g.add("mz", Kind::I(lin(m))).unwrap();
    let gr = g
        .add("gravity", Kind::Se(Source::Constant(-m * grav)))
        .unwrap();
    g.bond("b1", jw.port(), tx.p1()).unwrap();
    g.bond("b2", tx.p2(), jx.port()).unwrap();
    g.bond("b3", jx.port(), mx.port()).unwrap();
    g.bond("b4", jw.port(), tz.p1()).unwrap();
    g.bond("b5", tz.p2(), jz.port()).unwrap();
    g.bond("b6", jz.port(), mz.port()).unwrap();
    g.bond("b7", gr.port(), jz.port()).unwrap();
    Reference {
        name: "pendulum",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0, theta0],
        u: vec![],
        t_end: 3.0,
        exact: None,
    }
}

/// Principal inertias of [`free_body`].
pub const BODY: [f64; 3] = [1.0, 2.0, 3.0];

/// A torque-free rigid body: principal inertias on three 1-junctions, the
/// Euler junction structure as a ring of MGYs with moduli the angular
/// momentum components `h_k = I_k w_k`. Kinetic energy and `|h|` are conserved.
pub fn free_body() -> Reference {
    let mut g = BondGraph::new();
    let j: Vec<_> = (0..3)
        .map(|k| g.add(&format!("w{}", k + 1), Kind::One).unwrap())
        .collect();
    let i: Vec<_> = (0..3)
        .map(|k| {
            g.add(&format!("I{}", k + 1), Kind::I(lin(BODY[k])))
                .unwrap()
        })
        .collect();
    let bi: Vec<_> = (0..3)
        .map(|k| {
            g.bond(&format!("bI{}", k + 1), j[k].port(), i[k].port())
                .unwrap()
        })
        .collect();
    // MGY(h1): w2 -> w3, MGY(h2): w3 -> w1, MGY(h3): w1 -> w2.
    for k in 0..3 {
        let (a, b) = ((k + 1) % 3, (k + 2) % 3);
        let ik = BODY[k];
        let m = Modulus::Modulated {
            f: Arc::new(move |inp| super::dual::Dual::constant(ik * inp.signals[0])),
            displacements: vec![],
            signals: vec![Signal {
                bond: bi[k],
                var: Variable::Flow,
            }],
            traced: Some(Arc::new(move |inp| Sym::from(ik) * inp.signals[0])),
        };
        let gy = g.add(&format!("MGY{}", k + 1), Kind::Gy(m)).unwrap();
        g.bond(&format!("r{}a", k + 1), j[a].port(), gy.p1())
            .unwrap();
        g.bond(&format!("r{}b", k + 1), gy.p2(), j[b].port())
            .unwrap();
    }
    let w0 = [0.3, 1.0, 0.1];
    Reference {
        name: "free rigid body",
        model: Model::compile(g).unwrap(),
        x0: (0..3).map(|k| BODY[k] * w0[k]).collect(),
        u: vec![],
        t_end: 10.0,
        exact: None,
    }
}

/// Resistances and capacitance of [`algebraic_loop`]: (V, R1, R2, R3, C).
pub const LOOP: (f64, f64, f64, f64, f64) = (10.0, 1.0, 2.0, 3.0, 0.1);

/// A resistive network with an algebraic loop: V -- R1 -- node, node -- R2 --
/// ground, node -- R3 -- C. SCAP's arbitrary resistor causality closes a loop
/// through R1, R2 and R3 that the engine must tear and solve. Exact: C charges
/// to `V R2/(R1+R2)` with time constant `(R1 R2/(R1+R2) + R3) C`.
pub fn algebraic_loop() -> Reference {
    let (v, r1, r2, r3, c) = LOOP;
    let mut g = BondGraph::new();
    let se = g.add("V", Kind::Se(Source::Constant(v))).unwrap();
    let ja = g.add("Ja", Kind::One).unwrap();
    let rr1 = g.add("R1", Kind::R(lin(r1))).unwrap();
    let node = g.add("node", Kind::Zero).unwrap();
    let rr2 = g.add("R2", Kind::R(lin(r2))).unwrap();
    let jb = g.add("Jb", Kind::One).unwrap();
    let rr3 = g.add("R3", Kind::R(lin(r3))).unwrap();
    let cc = g.add("C", Kind::C(lin(c))).unwrap();
    g.bond("b1", se.port(), ja.port()).unwrap();
    g.bond("b2", ja.port(), rr1.port()).unwrap();
    g.bond("b3", ja.port(), node.port()).unwrap();
    g.bond("b4", node.port(), rr2.port()).unwrap();
    g.bond("b5", node.port(), jb.port()).unwrap();
    g.bond("b6", jb.port(), rr3.port()).unwrap();
    g.bond("b7", jb.port(), cc.port()).unwrap();
    let vth = v * r2 / (r1 + r2);
    let tau = (r1 * r2 / (r1 + r2) + r3) * c;
    Reference {
        name: "algebraic loop",
        model: Model::compile(g).unwrap(),
        x0: vec![0.0],
        u: vec![],
        t_end: 2.0,
        exact: Some(Box::new(move |t| vec![c * vth * (1.0 - (-t / tau).exp())])),
    }
}

/// All reference problems.
pub fn all() -> Vec<Reference> {
    vec![
        rc(),
        rlc(),
        dc_motor(),
        motor_gearbox(),
        pendulum(0.5),
        free_body(),
        algebraic_loop(),
    ]
}
