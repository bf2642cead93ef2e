//! `armbond converge`: MuJoCo's error against the bond graph's adaptive
//! reference at dt, dt/2, dt/4, ..., with the observed order; passes when
//! the median order is within the tolerance file's `[converge]` bound of
//! the scheme's.

use std::path::PathBuf;

use anyhow::bail;

use super::Outcome;
use super::common::{FixedArg, params, tolerances};
use crate::arm::motions::Motion;
use crate::arm::params::LoadMode;
use crate::robot::mjcf::MotorForm;
use crate::run::RunContext;

/// The arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Parameter file (default: urdf/picking_arm.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Tolerance file, for the pass criterion (default: tolerances.toml in the working directory, else the built-in copy).
    #[arg(long)]
    pub tolerances: Option<PathBuf>,
    /// Load mode.
    #[arg(long, value_enum, default_value_t = LoadMode::Harvest)]
    pub mode: LoadMode,
    /// Which joints move.
    #[arg(long, value_enum, default_value_t = Motion::Both)]
    pub motion: Motion,
    /// MuJoCo's integrator (default: the parameter file's).
    #[arg(long, value_enum)]
    pub integrator: Option<FixedArg>,
    /// The largest step, s (default: 1.6e-3 for RK4, where dt*w_n = 1.9 is
    /// inside RK4's stability region and the finest level's error stays
    /// above round-off; 1e-4 for Euler, inside its stability limit of 3.2e-4 s).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Number of halvings.
    #[arg(long, default_value_t = 3)]
    pub levels: usize,
    /// Relative tolerance of the reference solution.
    #[arg(long, default_value_t = 1e-12)]
    pub rtol: f64,
    /// The MuJoCo version: 2.2 (2.2.2, Debian's, the default) or 4.1
    /// (4.1.0, PyPI's mujoco-core).
    #[arg(long, default_value = "2.2", value_name = "2.2|4.1", value_parser = super::common::parse_mujoco_version)]
    pub mujoco: crate::mujoco::Version,
    /// How MuJoCo's DC motors are built: `user` (armbond's user dynamics,
    /// the current integrated by MuJoCo's integrator) or `dcmotor`
    /// (MuJoCo's own actuator, 4.1; its current advanced by its own
    /// scheme, so the expected order is 1 whatever the integrator).
    #[arg(long, value_enum, default_value_t = MotorArg::User)]
    pub motor: MotorArg,
}

/// `--motor`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MotorArg {
    /// armbond's user-dynamics actuator.
    User,
    /// MuJoCo's own `dcmotor` (4.1).
    Dcmotor,
}

impl MotorArg {
    /// The MJCF form.
    pub fn form(self) -> MotorForm {
        match self {
            MotorArg::User => MotorForm::UserDynamics,
            MotorArg::Dcmotor => MotorForm::DcMotor,
        }
    }
}

/// The options: the arguments, checked.
pub type Options = Args;

impl Args {
    /// The validated options.
    pub fn options(&self) -> anyhow::Result<&Options> {
        if let Some(dt) = self.dt
            && !(dt.is_finite() && dt > 0.0)
        {
            bail!("--dt must be positive and --levels at least 1");
        }
        if self.levels == 0 {
            bail!("--dt must be positive and --levels at least 1");
        }
        if self.motor == MotorArg::Dcmotor && self.mujoco < crate::mujoco::Version::V4_1 {
            bail!("--motor dcmotor is MuJoCo's own DC motor, added in 3.7: give --mujoco 4.1 too");
        }
        Ok(self)
    }
}

/// The study and its verdict.
pub fn exec(o: &Options, ctx: &RunContext) -> anyhow::Result<Outcome> {
    let mut p = params(ctx, o.params.as_deref())?;
    let criterion = tolerances(ctx, o.tolerances.as_deref())?.converge;
    if let Some(i) = o.integrator {
        p.simulation.integrator = i.integrator();
    }
    // MuJoCo's dcmotor advances its current by a first-order scheme of its
    // own (an exact filter with the back-EMF held over the step), whatever
    // the integrator: the order it should show is 1.
    let expected = match (o.motor, p.simulation.integrator) {
        (MotorArg::Dcmotor, _) => 1.0,
        (_, integrator) => integrator.order(),
    };
    let dt = o.dt.unwrap_or(if expected == 4.0 { 1.6e-3 } else { 1e-4 });
    super::common::use_mujoco(ctx, o.mujoco)?;
    let motors = o.motor.form();
    let scenario = crate::arm::scenario(&p, &p, o.mode, ctx)?;
    let scenario = if (o.mujoco, motors) == (Default::default(), Default::default()) {
        scenario
    } else {
        scenario.with_mujoco_motors(o.mujoco, motors, false, ctx)?
    };
    let work = ctx.begin("converge", None);
    let rows = crate::harness::analysis::convergence(
        &scenario,
        o.motion.name(),
        dt,
        o.levels,
        o.rtol,
        ctx,
    )?;
    drop(work);
    ctx.out(&format!(
        "MuJoCo {} {}{} against the bond graph's DOPRI5 reference (rtol {:e}), {} {}, same piecewise-constant voltages:",
        o.mujoco,
        p.simulation.integrator,
        if o.motor == MotorArg::Dcmotor { " with its dcmotor actuators" } else { "" },
        o.rtol,
        o.mode,
        o.motion
    ));
    ctx.out(&format!(
        "{:>10}  {:>12} {:>8}  {:>12} {:>8}",
        "dt (s)", "max|dq| rad", "order", "max|di| A", "order"
    ));
    for r in &rows {
        let f = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.2}"));
        ctx.out(&format!(
            "{:>10.3e}  {:>12.3e} {:>8}  {:>12.3e} {:>8}",
            r.dt,
            r.error_q,
            f(r.order_q),
            r.error_i,
            f(r.order_i)
        ));
    }
    // The median over every halving, of q and i, so one level touched by
    // round-off (errors near 1e-12 rad after 60 000 steps) does not decide.
    let mut orders: Vec<f64> = rows
        .iter()
        .flat_map(|r| [r.order_q, r.order_i])
        .flatten()
        .collect();
    orders.sort_by(f64::total_cmp);
    let median = orders.get(orders.len() / 2).copied().unwrap_or(f64::NAN);
    let ok = (median - expected).abs() <= criterion.order.max;
    ctx.out(&format!(
        "median observed order {median:.2}; {}{} expects {expected} (within {}): {}",
        p.simulation.integrator,
        if o.motor == MotorArg::Dcmotor {
            " with dcmotor"
        } else {
            ""
        },
        criterion.order.max,
        if ok { "agrees" } else { "DISAGREES" }
    ));
    Ok(Outcome::of(ok))
}
