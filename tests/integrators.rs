//! The fixed-step integrators step by their step exactly, as MuJoCo does,
//! however the caller's times round: a run advanced one step at a time
//! from `t = k dt` to `t + dt` takes steps of `dt` itself, not of the
//! rounded difference `(t + dt) - t`.

use armbond::bondgraph::integrate::{
    IntegrateError, Integrator, OdeSystem, Rk4, SemiImplicitEuler,
};

/// An oscillator, `x' = v`, `v' = -x`: position-like `x`, momentum-like `v`.
struct Oscillator;

impl OdeSystem for Oscillator {
    fn dim(&self) -> usize {
        2
    }
    fn is_position(&self, k: usize) -> bool {
        k == 0
    }
    fn rhs(&mut self, _t: f64, x: &[f64], dx: &mut [f64]) -> Result<(), IntegrateError> {
        dx[0] = x[1];
        dx[1] = -x[0];
        Ok(())
    }
}

#[test]
fn one_step_at_a_time_from_rounded_times_takes_steps_of_exactly_dt() {
    let dt = 1e-4;
    let steps = 30_000;
    let mut rk4 = Rk4::new(dt).unwrap();
    let mut euler = SemiImplicitEuler::new(dt).unwrap();
    // The reference: one step of exactly dt at a time, as MuJoCo steps.
    let mut exact_rk4 = [1.0, 0.0];
    let mut exact_euler = [1.0, 0.0];
    let mut x_rk4 = [1.0, 0.0];
    let mut x_euler = [1.0, 0.0];
    for k in 0..steps {
        // The run loop's times: from the step count, as both engines keep them.
        let t = k as f64 * dt;
        let t_end = t + dt;
        rk4.step(&mut Oscillator, t, &mut exact_rk4, dt).unwrap();
        euler
            .step(&mut Oscillator, t, &mut exact_euler, dt)
            .unwrap();
        let mut tt = t;
        rk4.advance(&mut Oscillator, &mut tt, &mut x_rk4, t_end)
            .unwrap();
        assert_eq!(tt, t_end);
        let mut tt = t;
        euler
            .advance(&mut Oscillator, &mut tt, &mut x_euler, t_end)
            .unwrap();
    }
    // Before the fix each step was (t + dt) - t, which at t = 2 to 3 s
    // misses dt by up to 4.4e-12 of it.
    assert_eq!(x_rk4, exact_rk4, "RK4");
    assert_eq!(x_euler, exact_euler, "semi-implicit Euler");
}

#[test]
fn a_span_that_is_not_whole_steps_is_covered_by_equal_shorter_steps() {
    let mut integ = Rk4::new(0.3).unwrap();
    let (mut t, mut x) = (0.0, [1.0, 0.0]);
    integ.advance(&mut Oscillator, &mut t, &mut x, 1.0).unwrap();
    // Four steps of 0.25 land on 1.0, on the circle to RK4's accuracy.
    assert_eq!(t, 1.0);
    assert!(
        (x[0] - 1f64.cos()).abs() < 1e-4 && (x[1] + 1f64.sin()).abs() < 1e-4,
        "{x:?}"
    );
}

/// A mass `m` driven by a force input `u`, with a damper `b` on its
/// junction: `m v' = u - b v`.
fn damped_mass(m: f64, b: f64) -> String {
    format!(
        r#"
[[input]]
name = "u"
[[element]]
name = "drive"
kind = "Se"
input = "u"
[[element]]
name = "j"
kind = "1"
[[element]]
name = "mass"
kind = "I"
value = {m:e}
[[element]]
name = "damper"
kind = "R"
value = {b:e}
[[bond]]
name = "a"
from = "drive"
to = "j"
[[bond]]
name = "b"
from = "j"
to = "mass"
[[bond]]
name = "c"
from = "j"
to = "damper"
"#
    )
}

/// On `m v' = u - b v` with the damper taken implicitly, one step is the
/// closed form `v1 = v0 + h (u - b v0) / (m + h b)`, stable and monotone at
/// `h b / m = 20` (where explicit Euler multiplies a departure by -19);
/// the damper's ledger account books what it dissipated over the step,
/// `h b v0 v1` (the implicit part included), and the drive's `h u v0`;
/// with no dissipator named the scheme is the semi-implicit Euler, bit for
/// bit.
#[test]
fn the_linearly_implicit_euler_on_a_stiff_damper_is_the_closed_form() {
    use armbond::bondgraph::integrate::LinearlyImplicitEuler;
    use armbond::bondgraph::simulate::{ImplicitDissipator, System};
    use armbond::bondgraph::stability::check_step;
    let (m, b, h, u, v0) = (2.0, 4e4, 1e-3, 3.0, 0.7);
    let mf = armbond::bondgraph::file::parse(&damped_mass(m, b), std::path::Path::new("d.toml"))
        .unwrap();
    let g = mf.model.graph();
    let dissipator = ImplicitDissipator {
        resistors: vec![g.element_id("damper").unwrap()],
        flow: vec![(0, 1.0 / m)],
        input: g.input_id("u").unwrap(),
    };
    let mut sys = System::new(&mf.model);
    sys.set_inputs(&[u]);
    let step = |sys: &mut System<'_>, integ: &mut dyn Integrator| {
        let mut x = sys.initial_state(&[m * v0]);
        let mut t = 0.0;
        integ.advance(sys, &mut t, &mut x, h).unwrap();
        x
    };
    let plain = step(&mut sys, &mut LinearlyImplicitEuler::new(h).unwrap());
    let euler = step(&mut sys, &mut SemiImplicitEuler::new(h).unwrap());
    assert_eq!(plain, euler, "no dissipator named: the semi-implicit Euler");
    sys.set_implicit(vec![dissipator.clone()]).unwrap();
    let x = step(&mut sys, &mut LinearlyImplicitEuler::new(h).unwrap());
    let v1 = v0 + h * (u - b * v0) / (m + h * b);
    // Round-off on the terms of the update (v1 is v0 less 95 % of it, so
    // relative to v1 the same round-off reads 20 times larger).
    let close = |a: f64, e: f64, scale: f64| (a - e).abs() <= 1e-14 * scale;
    assert!(close(x[0] / m, v1, v0), "v1 {} against {v1}", x[0] / m);
    assert!(v1 > u / b && v1 < v0, "monotone towards u / b: {v1}");
    // [p, supplied by the drive, dissipated by the damper].
    assert!(
        close(x[1], h * u * v0, h * u * v0),
        "supplied {} against {}",
        x[1],
        h * u * v0
    );
    assert!(
        close(x[2], h * b * v0 * v1, h * b * v0 * v0),
        "dissipated {} against {}",
        x[2],
        h * b * v0 * v1
    );
    // The step check linearises the scheme itself: stable here, where
    // the explicit one is not.
    let implicit = |h: f64| -> Result<Box<dyn Integrator>, IntegrateError> {
        Ok(Box::new(LinearlyImplicitEuler::new(h)?))
    };
    let explicit = |h: f64| -> Result<Box<dyn Integrator>, IntegrateError> {
        Ok(Box::new(SemiImplicitEuler::new(h)?))
    };
    let c = check_step(&mut sys, &implicit, 0.0, &mf.initial, h).unwrap();
    assert!(c.is_stable(), "{c:?}");
    let mut bare = System::new(&mf.model);
    let c = check_step(&mut bare, &explicit, 0.0, &mf.initial, h).unwrap();
    assert!(
        !c.is_stable() && (c.amplification - 19.0).abs() < 1e-6,
        "{c:?}"
    );
    // What does not fit the model is named.
    let mut wrong = dissipator;
    wrong.resistors = vec![g.element_id("mass").unwrap()];
    let err = sys.set_implicit(vec![wrong]).unwrap_err().to_string();
    assert!(err.contains("`mass` is not a resistor"), "{err}");
}

/// Where MuJoCo's own Euler and the linearly implicit Euler coincide (every
/// damped joint taken implicitly, no friction), armbond's step over
/// MuJoCo's forward dynamics is MuJoCo's `mj_step` to round-off: the same
/// `(M + h D)^-1` update, reached through `G = M^-1` on the damped joints.
#[test]
fn mujocos_euler_with_damping_is_the_linearly_implicit_euler_on_every_damped_joint() {
    use armbond::mujoco::{Data, Model};
    use armbond::robot::{Integrator as Scheme, Robot, SimOptions};
    let urdf = r#"<robot name="two"><link name="base"/>
<link name="upper"><inertial><origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="1.0"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="8e-3" iyz="0" izz="8e-3"/></inertial></link>
<link name="fore"><inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="0.05"/>
<inertia ixx="1e-6" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/></inertial></link>
<joint name="shoulder" type="continuous"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/><dynamics damping="0.5"/></joint>
<joint name="elbow" type="continuous"><parent link="upper"/><child link="fore"/>
<origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><dynamics damping="2"/></joint></robot>"#;
    let robot = Robot::from_urdf_str(urdf, std::path::Path::new("two.urdf"), None).unwrap();
    let options = SimOptions {
        model_name: "two".into(),
        timestep: 1e-3,
        integrator: Scheme::Euler,
        gravity: 9.80665,
        implicit: Vec::new(),
    };
    let xml = armbond::robot::mjcf::write(&robot, &options);
    let m = Model::from_xml_str(&xml, "two.xml").unwrap();
    let joints = [
        m.joint_id("shoulder").unwrap(),
        m.joint_id("elbow").unwrap(),
    ];
    let (mut a, mut b) = (Data::new(&m), Data::new(&m));
    for d in [&mut a, &mut b] {
        d.qpos_mut().copy_from_slice(&[0.3, -0.8]);
        d.ctrl_mut().copy_from_slice(&[1.5, -0.2]);
    }
    let mut worst: f64 = 0.0;
    for _ in 0..2000 {
        a.step().unwrap();
        b.step_linearly_implicit(&joints).unwrap();
        for (x, y) in a
            .qpos()
            .iter()
            .zip(b.qpos())
            .chain(a.qvel().iter().zip(b.qvel()))
        {
            worst = worst.max((x - y).abs() / x.abs().max(1.0));
        }
    }
    assert!(
        (a.time() - b.time()).abs() < 1e-12,
        "{} {}",
        a.time(),
        b.time()
    );
    assert!(worst < 1e-12, "largest relative difference {worst:e}");
    // It moved: the elbow swung under gravity and its command.
    assert!((a.qpos()[1] + 0.8).abs() > 0.1, "{:?}", a.qpos());
    // Taking only the shoulder leaves the elbow's damping explicit: not
    // MuJoCo's step any more (the elbow, 2 N m s/rad on at most 5.2e-4
    // kg m^2, decays at 3.8e3 1/s or faster: h times that is past
    // explicit Euler's limit of 2 at 1 ms).
    let mut c = Data::new(&m);
    c.qpos_mut().copy_from_slice(&[0.3, -0.8]);
    c.ctrl_mut().copy_from_slice(&[1.5, -0.2]);
    let diverged = (0..200).any(|_| {
        c.step_linearly_implicit(&joints[..1]).is_err()
            || !c.qvel()[1].is_finite()
            || c.qvel()[1].abs() > 1e6
    });
    assert!(
        diverged,
        "explicit elbow damping at 1 ms stayed bounded: {:?}",
        c.qvel()
    );
}

/// The bond-graph engine's step may start from the rates its `evaluate`
/// just computed (the harness samples every step, then steps): for the
/// linearly implicit Euler that skips its own first evaluation and reads
/// the input responses off the sampled one, and the run must be the same,
/// bit for bit, as one that evaluates afresh at each step, refreshes
/// included (1,000 steps: 100 refreshes).
#[test]
fn the_linearly_implicit_euler_from_evaluated_rates_changes_nothing() {
    use armbond::harness::bondgraph_engine::{BondGraphEngine, Scheme, robot_dissipators};
    use armbond::harness::engine::Engine;
    use armbond::robot::bondgraph::RobotGraph;
    use armbond::robot::{Integrator as Kind, Robot};
    let f = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/robots/damping.urdf");
    let robot = Robot::from_urdf_file(&f, None).unwrap();
    let n = robot.joints.len();
    let g = RobotGraph::build(robot, 9.80665).unwrap();
    let all: Vec<usize> = (0..n).collect();
    let engine = || {
        BondGraphEngine::new(&g, Scheme::Fixed(Kind::LinearlyImplicitEuler), 1e-3)
            .unwrap()
            .implicit(robot_dissipators(&g, &all).unwrap())
            .unwrap()
    };
    assert!(!robot_dissipators(&g, &all).unwrap().is_empty());
    let (mut a, mut b) = (engine(), engine());
    let q0 = vec![0.2; n];
    a.reset(&q0).unwrap();
    b.reset(&q0).unwrap();
    for k in 0..1000 {
        let u: Vec<f64> = (0..n).map(|j| (k as f64 * 0.01 + j as f64).sin()).collect();
        a.evaluate(&u).unwrap();
        a.step(&u).unwrap();
        b.step(&u).unwrap();
    }
    assert_eq!(a.state(), b.state());
}
