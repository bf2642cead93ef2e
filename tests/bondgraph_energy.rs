//! Property test: for random passive linear graphs (a ladder of 1- and
//! 0-junctions carrying random R, C and I elements, driven by one source),
//! the energy ledger balances to 1e-9 of the energy supplied.

use armbond::bondgraph::Model;
use armbond::bondgraph::graph::{BondGraph, Kind, Law, Source};
use armbond::bondgraph::integrate::Dopri5;
use armbond::bondgraph::simulate::{System, sample};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Part {
    R(f64),
    C(f64),
    I(f64),
}

fn part() -> impl Strategy<Value = Part> {
    prop_oneof![
        (0.1f64..10.0).prop_map(Part::R),
        (0.05f64..2.0).prop_map(Part::C),
        (0.05f64..2.0).prop_map(Part::I),
    ]
}

/// Junction k alternates 1, 0, 1, ...; each carries its parts; junction k
/// bonds to junction k + 1. The last junction always has a resistor so the
/// network is dissipative, and junction 0 is driven by the source.
fn build(effort_source: bool, value: f64, stages: &[Vec<Part>]) -> Model {
    let mut g = BondGraph::new();
    let src = if effort_source {
        Kind::Se(Source::Constant(value))
    } else {
        Kind::Sf(Source::Constant(value))
    };
    let s = g.add("src", src).unwrap();
    let mut prev = None;
    for (k, parts) in stages.iter().enumerate() {
        let j = g
            .add(
                &format!("j{k}"),
                if k % 2 == 0 { Kind::One } else { Kind::Zero },
            )
            .unwrap();
        match prev {
            None => g.bond("bs", s.port(), j.port()).unwrap(),
            Some(p) => g.bond(&format!("l{k}"), p, j.port()).unwrap(),
        };
        for (n, part) in parts.iter().enumerate() {
            let (name, kind) = match part {
                Part::R(v) => (format!("R{k}_{n}"), Kind::R(Law::Linear(*v))),
                Part::C(v) => (format!("C{k}_{n}"), Kind::C(Law::Linear(*v))),
                Part::I(v) => (format!("I{k}_{n}"), Kind::I(Law::Linear(*v))),
            };
            let e = g.add(&name, kind).unwrap();
            g.bond(&format!("b{name}"), j.port(), e.port()).unwrap();
        }
        prev = Some(j.port());
    }
    let last = prev.unwrap();
    let r = g.add("Rend", Kind::R(Law::Linear(1.0))).unwrap();
    g.bond("bend", last, r.port()).unwrap();
    Model::compile(g).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]
    #[test]
    fn energy_balances_on_random_passive_graphs(
        effort_source in any::<bool>(),
        value in 0.5f64..5.0,
        stages in prop::collection::vec(prop::collection::vec(part(), 1..4), 1..5),
    ) {
        let model = build(effort_source, value, &stages);
        let mut sys = System::new(&model);
        let x0 = vec![0.0; model.n_states()];
        let out = sample(&mut sys, &mut Dopri5::new(1e-12, 1e-14).unwrap(), 0.0, &x0, &[0.0, 2.0]).unwrap();
        let ledger = sys.ledger(0.0, &out[0], 2.0, &out[1]).unwrap();
        let supplied = ledger.total_supplied().abs();
        prop_assume!(supplied > 1e-6);
        prop_assert!(ledger.residual().abs() <= 1e-9 * supplied, "{}", ledger);
    }
}
