//! The arm's cases of `armbond bench`: the two-joint arm and the whole
//! 6-DOF arm beside any URDF given, the arm's verify matrix and its sweep's
//! throughput. The timing itself is the harness's ([`crate::harness::bench`]).

use std::time::Instant;

use super::params::{ArmParams, LoadMode};
use super::six_dof::SixDofParams;
use crate::harness::bench::{BenchError, Subject, SweepTiming};
use crate::harness::scenario::{Scenario, ScenarioError, UrdfSettings};
use crate::harness::verify::VerifyError;
use crate::input::Source;
use crate::run::RunContext;

/// The robots `armbond bench` times: the two-joint arm and the whole 6-DOF
/// arm in harvest mode, then each URDF given (e.g. a published arm), each
/// with the step and options its verification uses.
pub fn standard_subjects(
    params: &ArmParams,
    six: &SixDofParams,
    urdfs: &[Source],
    ctx: &RunContext,
) -> Result<(Vec<Subject>, Scenario), BenchError> {
    let build = |model: &str, e: ScenarioError| BenchError::Build {
        model: model.to_owned(),
        source: e.into(),
    };
    let arm =
        super::scenario(params, params, LoadMode::Harvest, ctx).map_err(|e| build("arm", e))?;
    let whole = super::six_dof::scenario(params, six, LoadMode::Harvest, ctx)
        .map_err(|e| build("6-DOF arm", e))?;
    let subject = |name: String, s: &Scenario| Subject {
        name,
        robot: s.trusted().clone(),
        options: s.options().clone(),
        mujoco: s.setup().mujoco,
    };
    let mut subjects = vec![
        subject("arm (joints V, VI)".into(), &arm),
        subject("6-DOF arm".into(), &whole),
    ];
    for u in urdfs {
        let s = Scenario::from_sources(u, None, None, &UrdfSettings::default(), ctx)
            .map_err(|e| build(&u.path().display().to_string(), e))?;
        subjects.push(subject(s.name().to_owned(), &s));
    }
    Ok((subjects, arm))
}

/// Times `configurations` points of the sweep over the end-effector mass.
pub fn time_sweep(
    params: &ArmParams,
    configurations: usize,
    ctx: &RunContext,
) -> Result<SweepTiming, BenchError> {
    use rayon::prelude::*;
    let fail = |e: VerifyError| BenchError::Build {
        model: "sweep".into(),
        source: e.into(),
    };
    let axis = &super::sweep::axes()[0];
    let values: Vec<f64> = (0..configurations)
        .map(|i| axis.from + (axis.to - axis.from) * i as f64 / (configurations.max(2) - 1) as f64)
        .collect();
    let t0 = Instant::now();
    for &v in &values {
        super::sweep::point(params, axis, v, ctx).map_err(fail)?;
    }
    let serial = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    values
        .par_iter()
        .map(|&v| super::sweep::point(params, axis, v, ctx).map(|_| ()))
        .collect::<Result<Vec<()>, _>>()
        .map_err(fail)?;
    let parallel = t0.elapsed().as_secs_f64();
    // Batched as `armbond sweep` runs them: up to LANES configurations of
    // one structure stepped side by side.
    let lanes = super::sweep::LANES;
    let jobs: Vec<(&super::sweep::Axis, f64)> = values.iter().map(|&v| (axis, v)).collect();
    let batched = || super::sweep::points(params, &jobs, ctx, &|| ()).map_err(|f| fail(f.1));
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let t0 = Instant::now();
    one.install(batched)?;
    let batched_serial = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    batched()?;
    let batched_parallel = t0.elapsed().as_secs_f64();
    let n = values.len() as f64;
    Ok(SweepTiming {
        configurations: values.len(),
        serial_per_s: n / serial,
        parallel_per_s: n / parallel,
        threads: rayon::current_num_threads(),
        speedup: serial / parallel,
        lanes,
        batched_serial_per_s: n / batched_serial,
        batched_parallel_per_s: n / batched_parallel,
        batched_gain: serial / batched_serial,
    })
}

/// The scenarios `bench` verifies: the arm in each load mode (`quick`:
/// harvest only).
pub fn verify_scenarios(
    params: &ArmParams,
    quick: bool,
    ctx: &RunContext,
) -> Result<Vec<Scenario>, BenchError> {
    let modes: &[LoadMode] = if quick {
        &[LoadMode::Harvest]
    } else {
        &LoadMode::ALL
    };
    modes
        .iter()
        .map(|&m| {
            super::scenario(params, params, m, ctx).map_err(|e| BenchError::Build {
                model: m.name().into(),
                source: e.into(),
            })
        })
        .collect()
}
