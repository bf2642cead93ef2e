//! Time per step of the arm (harvest mode, both DC motors) in MuJoCo and in
//! the bond graph, with each integrator, in one run so the ratio is
//! meaningful on a shared machine: a bare step, and what the harness pays
//! per step (evaluate to log the sample, then step). Run: `cargo bench --bench step`.

use criterion::{Criterion, criterion_group, criterion_main};

use armbond::arm::params::{ArmParams, Integrator, LoadMode};
use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme};
use armbond::harness::engine::Engine;
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::mujoco::{Data, Model};

fn bench(c: &mut Criterion) {
    for integrator in [Integrator::Euler, Integrator::Rk4] {
        let mut p = ArmParams::builtin();
        p.simulation.integrator = integrator;
        let xml =
            armbond::arm::mjcf_for_mode(&p, LoadMode::Harvest).expect("built-in arm converts");
        let model = Model::from_xml_str(&xml, "bench.xml").expect("MuJoCo loads the arm");
        let mut data = Data::new(&model);
        data.ctrl_mut().copy_from_slice(&[6.0, 12.0]);
        c.bench_function(&format!("mujoco step {integrator}"), |b| {
            b.iter(|| data.step().expect("no MuJoCo warning"))
        });

        let arm =
            armbond::arm::bondgraph::for_mode(&p, LoadMode::Harvest).expect("built-in arm builds");
        let mut bg = BondGraphEngine::new(&arm, Scheme::Fixed(integrator), p.simulation.timestep)
            .expect("valid step");
        bg.reset(&[p.joint5.start, p.joint6.start]).expect("reset");
        c.bench_function(&format!("bondgraph step {integrator}"), |b| {
            b.iter(|| bg.step(&[6.0, 12.0]).expect("step"))
        });

        // What the harness does each step: evaluate (log the sample), then step.
        let robot = armbond::arm::robot(&p, LoadMode::Harvest).expect("built-in arm reads");
        let mut mj = MujocoEngine::new(&model, &robot).expect("the arm's MJCF has the motors");
        mj.reset(&[p.joint5.start, p.joint6.start]).expect("reset");
        c.bench_function(&format!("mujoco evaluate+step {integrator}"), |b| {
            b.iter(|| {
                mj.evaluate(&[6.0, 12.0]).expect("evaluate");
                mj.step(&[6.0, 12.0]).expect("step")
            })
        });
        c.bench_function(&format!("bondgraph evaluate+step {integrator}"), |b| {
            b.iter(|| {
                bg.evaluate(&[6.0, 12.0]).expect("evaluate");
                bg.step(&[6.0, 12.0]).expect("step")
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
