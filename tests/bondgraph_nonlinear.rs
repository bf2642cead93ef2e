//! Nonlinear constitutive laws: a hardening spring (C) with a linear mass
//! conserves its energy, read from the law's own energy function, and a
//! nonlinear damper (R) dissipates exactly what the ledger says.

use std::sync::Arc;

use armbond::bondgraph::Model;
use armbond::bondgraph::graph::{BondGraph, Kind, Law, NonlinearLaw, Source};
use armbond::bondgraph::integrate::Dopri5;
use armbond::bondgraph::simulate::{System, sample};

/// Spring `e = k q + a q^3`, energy `k q^2 / 2 + a q^4 / 4`.
struct Hardening {
    k: f64,
    a: f64,
}
impl NonlinearLaw for Hardening {
    fn value(&self, q: f64) -> f64 {
        self.k * q + self.a * q.powi(3)
    }
    fn derivative(&self, q: f64) -> f64 {
        self.k + 3.0 * self.a * q * q
    }
    fn energy(&self, q: f64) -> f64 {
        self.k * q * q / 2.0 + self.a * q.powi(4) / 4.0
    }
}

/// Damper `e = c f |f|` (quadratic drag).
struct Drag(f64);
impl NonlinearLaw for Drag {
    fn value(&self, f: f64) -> f64 {
        self.0 * f * f.abs()
    }
    fn derivative(&self, f: f64) -> f64 {
        2.0 * self.0 * f.abs()
    }
    fn energy(&self, _: f64) -> f64 {
        0.0
    }
}

fn oscillator(drag: Option<f64>) -> Model {
    let mut g = BondGraph::new();
    let j = g.add("J", Kind::One).unwrap();
    let m = g.add("m", Kind::I(Law::Linear(0.5))).unwrap();
    let c = g
        .add(
            "spring",
            Kind::C(Law::Nonlinear(Arc::new(Hardening { k: 4.0, a: 10.0 }))),
        )
        .unwrap();
    g.bond("bm", j.port(), m.port()).unwrap();
    g.bond("bc", j.port(), c.port()).unwrap();
    if let Some(cd) = drag {
        let r = g
            .add("drag", Kind::R(Law::Nonlinear(Arc::new(Drag(cd)))))
            .unwrap();
        g.bond("br", j.port(), r.port()).unwrap();
    } else {
        let f = g.add("force", Kind::Se(Source::Constant(0.0))).unwrap();
        g.bond("bf", f.port(), j.port()).unwrap();
    }
    Model::compile(g).unwrap()
}

#[test]
fn hardening_spring_conserves_energy_from_its_law() {
    let model = oscillator(None);
    let mut sys = System::new(&model);
    let x0 = vec![0.0, 0.8]; // p, q
    let out = sample(
        &mut sys,
        &mut Dopri5::new(1e-12, 1e-14).unwrap(),
        0.0,
        &x0,
        &[0.0, 5.0],
    )
    .unwrap();
    let l = sys.ledger(0.0, &out[0], 5.0, &out[1]).unwrap();
    let e0: f64 = l.stored_start.iter().map(|x| x.1).sum();
    let e1: f64 = l.stored_end.iter().map(|x| x.1).sum();
    assert!((e0 - (4.0 * 0.64 / 2.0 + 10.0 * 0.8f64.powi(4) / 4.0)).abs() < 1e-15);
    assert!(((e1 - e0) / e0).abs() < 1e-10, "{e0} -> {e1}");
    // Energy moved between mass and spring: the motion is not trivial.
    assert!(l.stored_end[0].1 > 0.01 * e0 || l.stored_end[1].1 < 0.99 * e0);
}

#[test]
fn nonlinear_damper_dissipates_what_the_ledger_counts() {
    let model = oscillator(Some(0.3));
    let mut sys = System::new(&model);
    let out = sample(
        &mut sys,
        &mut Dopri5::new(1e-12, 1e-14).unwrap(),
        0.0,
        &[0.0, 0.8],
        &[0.0, 5.0],
    )
    .unwrap();
    let l = sys.ledger(0.0, &out[0], 5.0, &out[1]).unwrap();
    assert!(l.total_dissipated() > 0.1 * l.stored_start.iter().map(|x| x.1).sum::<f64>());
    assert!(l.residual().abs() < 1e-9 * l.total_dissipated(), "{l}");
}
