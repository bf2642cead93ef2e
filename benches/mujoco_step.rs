//! Time per `mj_step` of the arm (harvest mode, both DC motors), with
//! MuJoCo's Euler and RK4 integrators. Run: `cargo bench --bench mujoco_step`.

use criterion::{Criterion, criterion_group, criterion_main};

use armbond::arm::params::{ArmParams, Integrator, LoadMode};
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
        c.bench_function(&format!("mj_step arm harvest {integrator}"), |b| {
            b.iter(|| data.step().expect("no MuJoCo warning"))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
