//! What several commands share: the run-directory arguments, the value
//! enums of the flags, reading the arm's parameter and tolerance files
//! through the run context, the robot a command works on ([`Target`]),
//! checking output paths before any work, and publishing a run.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use clap::ValueEnum;

use crate::arm::params::{ArmParams, LoadMode};
use crate::arm::{self, six_dof};
use crate::harness::compare::Tolerances;
use crate::harness::scenario::{Scenario, UrdfSettings};
use crate::input::MAX_TOML_BYTES;
use crate::output::Staging;
use crate::robot::Integrator;
use crate::run::RunContext;
use crate::run::run_dir::RunDir;

/// Where a run's results go.
#[derive(clap::Args, Debug, Clone)]
pub struct RunOut {
    /// The run directory (default: a new `results/<command>-<UTC time>/`).
    #[arg(
        long,
        help = "The run directory: report, plots, recordings and run.json (what made them: command line, versions, git revision, input files with SHA-256, machine). Default: a new results/<command>-<UTC time>/, and results/latest points at it"
    )]
    pub out: Option<PathBuf>,
    /// Write into an --out directory that already holds files.
    #[arg(long)]
    pub force: bool,
}

impl RunOut {
    /// The run directory of `command`, made now.
    pub fn create(&self, command: &str, ctx: &RunContext) -> anyhow::Result<RunDir> {
        use crate::run::run_dir::RunDirError;
        RunDir::create(self.out.as_deref(), command, self.force, &ctx.cleanup).map_err(|e| match e {
            RunDirError::NotEmpty(d) => anyhow::anyhow!(
                "run directory {} already holds files: give another --out, or --force to write into it",
                d.display()
            ),
            other => other.into(),
        })
    }
}

/// A fixed-step integrator on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FixedArg {
    /// Classic RK4.
    Rk4,
    /// MuJoCo's semi-implicit Euler.
    Euler,
    /// Semi-implicit Euler, linearly implicit in the damping and friction
    /// of the joints whose own dissipation is stiff at the step (both
    /// engines; armbond steps MuJoCo's forward dynamics).
    LinearlyImplicitEuler,
}

impl FixedArg {
    /// The scheme.
    pub fn integrator(self) -> Integrator {
        match self {
            FixedArg::Rk4 => Integrator::Rk4,
            FixedArg::Euler => Integrator::Euler,
            FixedArg::LinearlyImplicitEuler => Integrator::LinearlyImplicitEuler,
        }
    }
}

/// `--mujoco`: the MuJoCo versions a command runs, oldest first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MujocoArg {
    /// The versions.
    pub versions: Vec<crate::mujoco::Version>,
    /// `all`: every version that loads (one that does not is left out with
    /// a warning); otherwise the one named, which must load.
    pub all: bool,
}

/// Reads `--mujoco 2.2|4.1|all` (also `2.2.2`, `4`, `4.1.0`).
pub fn parse_mujoco(s: &str) -> Result<MujocoArg, String> {
    use crate::mujoco::Version;
    if s == "all" {
        return Ok(MujocoArg {
            versions: Version::ALL.to_vec(),
            all: true,
        });
    }
    Version::parse(s)
        .map(|v| MujocoArg {
            versions: vec![v],
            all: false,
        })
        .ok_or_else(|| format!("`{s}` is not a MuJoCo version armbond runs: 2.2, 4.1 or all"))
}

impl MujocoArg {
    /// The versions to run: for `all`, those that load (a warning for each
    /// that does not, an error when none does); otherwise the one named, an
    /// error when it does not load. Recorded in the run's provenance.
    pub fn resolve(&self, ctx: &RunContext) -> anyhow::Result<Vec<crate::mujoco::Version>> {
        let mut out = Vec::new();
        for &v in &self.versions {
            match v.available() {
                Ok(()) => out.push(v),
                Err(e) if self.all => ctx.warn(&format!("--mujoco all: left out: {e}")),
                Err(e) => return Err(anyhow::Error::new(e).context(format!("--mujoco {v}"))),
            }
        }
        if out.is_empty() {
            anyhow::bail!("--mujoco all: no MuJoCo version loads");
        }
        for &v in &out {
            ctx.used_mujoco(v);
        }
        Ok(out)
    }
}

/// `--mujoco VERSION` of a command that runs one version: an error naming
/// the flag when it does not load; recorded in the run's provenance.
pub fn use_mujoco(ctx: &RunContext, version: crate::mujoco::Version) -> anyhow::Result<()> {
    version
        .available()
        .with_context(|| format!("--mujoco {version}"))?;
    ctx.used_mujoco(version);
    Ok(())
}

/// Reads `--mujoco 2.2|4.1` for a command that runs one version.
pub fn parse_mujoco_version(s: &str) -> Result<crate::mujoco::Version, String> {
    if s == "all" {
        return Err("only verify runs every version (--mujoco all): name one, 2.2 or 4.1".into());
    }
    crate::mujoco::Version::parse(s)
        .ok_or_else(|| format!("`{s}` is not a MuJoCo version armbond runs: 2.2 or 4.1"))
}

impl Target {
    /// [`Target::scenarios`] with the trusted robot in MuJoCo `version`,
    /// which must load (recorded in the run's provenance).
    pub fn scenarios_in(
        &self,
        ctx: &RunContext,
        version: crate::mujoco::Version,
    ) -> anyhow::Result<Vec<Scenario>> {
        use_mujoco(ctx, version)?;
        in_versions(self.scenarios(ctx)?, &[version], ctx)
    }
}

/// The scenarios in each of `versions`: unchanged for the default version
/// alone; otherwise each compiled again in each version (version-major
/// order), renamed `NAME-mujoco-RELEASE` when there are several.
pub fn in_versions(
    base: Vec<Scenario>,
    versions: &[crate::mujoco::Version],
    ctx: &RunContext,
) -> anyhow::Result<Vec<Scenario>> {
    in_versions_with(base, versions, Default::default(), ctx)
}

/// [`in_versions`] with the drives' motors written as `motors` says, each
/// scenario's MuJoCo models compiled once for its version and form.
pub fn in_versions_with(
    base: Vec<Scenario>,
    versions: &[crate::mujoco::Version],
    motors: crate::robot::mjcf::MotorForm,
    ctx: &RunContext,
) -> anyhow::Result<Vec<Scenario>> {
    if versions == [crate::mujoco::Version::default()] && motors == Default::default() {
        return Ok(base);
    }
    let rename = versions.len() > 1;
    let mut out = Vec::with_capacity(base.len() * versions.len());
    for &v in versions {
        for sc in &base {
            out.push(sc.with_mujoco_motors(v, motors, rename, ctx)?);
        }
    }
    Ok(out)
}

/// A `--lock JOINT[=POSITION]` argument: the joint's name and where to
/// weld it (rad or m; none: its rest, 0 or the middle of its limits).
pub fn parse_lock(s: &str) -> Result<(String, Option<f64>), String> {
    let (name, at) = match s.split_once('=') {
        Some((n, v)) => {
            let q: f64 = v.trim().parse().map_err(|_| {
                format!("--lock {s}: the position after `=` must be a number (rad or m), got {v:?}")
            })?;
            if !q.is_finite() {
                return Err(format!("--lock {s}: the position must be finite"));
            }
            (n, Some(q))
        }
        None => (s, None),
    };
    if name.trim().is_empty() {
        return Err("--lock needs a joint name: --lock JOINT or --lock JOINT=POSITION".into());
    }
    Ok((name.trim().to_owned(), at))
}

/// Gravity on the command line: a finite number, m/s^2.
pub fn parse_gravity(s: &str) -> Result<f64, String> {
    let g: f64 = s.trim().parse().map_err(|e| format!("{e}"))?;
    if !g.is_finite() {
        return Err(format!("gravity must be a finite number of m/s^2, got {g}"));
    }
    Ok(g)
}

/// One load mode or all three.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ModeArg {
    /// No load.
    Idle,
    /// The end-effector.
    Unload,
    /// The end-effector and a citrus.
    Harvest,
    /// All three.
    All,
}

impl ModeArg {
    /// The modes selected.
    pub fn modes(self) -> Vec<LoadMode> {
        match self {
            ModeArg::Idle => vec![LoadMode::Idle],
            ModeArg::Unload => vec![LoadMode::Unload],
            ModeArg::Harvest => vec![LoadMode::Harvest],
            ModeArg::All => LoadMode::ALL.to_vec(),
        }
    }
}

/// Reads the arm's parameter file once: `given`, else
/// `urdf/picking_arm.toml` in the working directory, else the built-in copy
/// (with a note); its warnings are given once.
pub fn params(ctx: &RunContext, given: Option<&Path>) -> anyhow::Result<ArmParams> {
    params_as(ctx, "parameters", given)
}

/// [`params`] under another role (the bond graph's parameter file).
pub fn params_as(ctx: &RunContext, role: &str, given: Option<&Path>) -> anyhow::Result<ArmParams> {
    use crate::arm::params::{BUILTIN_PATH, BUILTIN_TOML};
    let s = ctx.input(role, given, BUILTIN_PATH, BUILTIN_TOML, MAX_TOML_BYTES)?;
    let p = ArmParams::from_toml_str(&s.text, s.path())?;
    for w in &p.warnings {
        ctx.warn(w);
    }
    Ok(p)
}

/// Reads the 6-DOF arm's joints I to IV once (`given`, else the working
/// directory's `urdf/picking_arm_6dof.toml`, else the built-in copy).
pub fn six_dof_params(
    ctx: &RunContext,
    given: Option<&Path>,
) -> anyhow::Result<six_dof::SixDofParams> {
    let s = ctx.input(
        "6-DOF parameters",
        given,
        six_dof::BUILTIN_PATH,
        six_dof::BUILTIN_TOML,
        MAX_TOML_BYTES,
    )?;
    Ok(six_dof::SixDofParams::from_toml_str(&s.text, s.path())?)
}

/// Reads the tolerance file once (`given`, else the working directory's
/// `tolerances.toml`, else the built-in copy).
pub fn tolerances(ctx: &RunContext, given: Option<&Path>) -> anyhow::Result<Tolerances> {
    let s = ctx.input(
        "tolerances",
        given,
        "tolerances.toml",
        crate::harness::compare::BUILTIN_TOLERANCES,
        MAX_TOML_BYTES,
    )?;
    Ok(Tolerances::from_toml_str(&s.text, s.path())?)
}

/// The robot a command works on: any URDF (with an optional drive file),
/// or the built-in arm from its parameter file, or the whole 6-DOF arm.
#[derive(Debug, Clone)]
pub enum Target {
    /// A URDF.
    Urdf {
        /// The URDF.
        urdf: PathBuf,
        /// Its drive file.
        drives: Option<PathBuf>,
        /// Its motions.
        trajectory: Option<PathBuf>,
        /// The user's bond-graph model of the robot, in place of the
        /// generated graph.
        model: Option<PathBuf>,
        /// Step, scheme, gravity.
        settings: UrdfSettings,
    },
    /// The two-joint arm.
    Arm {
        /// Its parameter file (MuJoCo, the motions and the controller).
        params: Option<PathBuf>,
        /// The bond graph's parameter file (default: the same).
        bondgraph_params: Option<PathBuf>,
        /// The load modes.
        modes: Vec<LoadMode>,
    },
    /// The whole 6-DOF arm.
    SixDof {
        /// The parameter file of joints V and VI.
        params: Option<PathBuf>,
        /// Joints I to IV (default: the built-in file).
        six_dof: Option<PathBuf>,
        /// The load modes.
        modes: Vec<LoadMode>,
    },
}

impl Target {
    /// The motion a command takes when none is named.
    pub fn default_motion(&self) -> &'static str {
        match self {
            Target::Urdf { .. } => "all_joints",
            Target::Arm { .. } => "both",
            Target::SixDof { .. } => "all",
        }
    }

    /// The scenarios, each compiled once, their inputs read once through
    /// `ctx` (for the provenance), with a warning for each that cannot
    /// follow its motions.
    pub fn scenarios(&self, ctx: &RunContext) -> anyhow::Result<Vec<Scenario>> {
        let s = self.build(ctx)?;
        for sc in &s {
            describe(sc, ctx);
        }
        Ok(s)
    }

    fn build(&self, ctx: &RunContext) -> anyhow::Result<Vec<Scenario>> {
        use crate::robot::{MAX_URDF_BYTES, drives::MAX_DRIVE_BYTES};
        Ok(match self {
            Target::Urdf {
                urdf,
                drives,
                trajectory,
                model,
                settings,
            } => {
                let mut settings = settings.clone();
                let urdf = if settings.mjcf {
                    mjcf_robot(ctx, urdf, &mut settings)?
                } else {
                    ctx.read("urdf", urdf, MAX_URDF_BYTES)?
                };
                let settings = &settings;
                let drives = drives
                    .as_deref()
                    .map(|d| ctx.read("drives", d, MAX_DRIVE_BYTES))
                    .transpose()?;
                let trajectory = trajectory
                    .as_deref()
                    .map(|t| {
                        ctx.read(
                            "trajectory",
                            t,
                            crate::harness::trajectory::MAX_TRAJECTORY_BYTES,
                        )
                    })
                    .transpose()?;
                let s = Scenario::from_sources(
                    &urdf,
                    drives.as_deref(),
                    trajectory.as_deref(),
                    settings,
                    ctx,
                )?;
                vec![match model {
                    Some(m) => {
                        let m = ctx.read("model", m, crate::bondgraph::file::MAX_FILE_BYTES)?;
                        let s = s.with_model(&m, ctx)?;
                        if let Some(u) = s.user_model() {
                            for line in u.describe().lines() {
                                ctx.note(line);
                            }
                        }
                        s
                    }
                    None => s,
                }]
            }
            Target::Arm {
                params,
                bondgraph_params,
                modes,
            } => {
                let trusted = self::params(ctx, params.as_deref())?;
                let candidate = match bondgraph_params {
                    Some(p) => params_as(ctx, "bond-graph parameters", Some(p))?,
                    None => trusted.clone(),
                };
                modes
                    .iter()
                    .map(|&m| arm::scenario(&trusted, &candidate, m, ctx))
                    .collect::<Result<_, _>>()?
            }
            Target::SixDof {
                params,
                six_dof,
                modes,
            } => {
                let p = self::params(ctx, params.as_deref())?;
                let six = six_dof_params(ctx, six_dof.as_deref())?;
                modes
                    .iter()
                    .map(|&m| six_dof::scenario(&p, &six, m, ctx))
                    .collect::<Result<_, _>>()?
            }
        })
    }
}

/// An MJCF robot as the URDF text [`crate::harness::mjcf_input::urdf_of`]
/// writes, named by the MJCF's path: the file compiled by the newest MuJoCo
/// that loads it (4.1, else 2.2), its notes said. With
/// `settings.file_gravity` the file's own gravity is simulated (it must be
/// along -z); otherwise a note says when the file's differs.
fn mjcf_robot(
    ctx: &RunContext,
    path: &Path,
    settings: &mut UrdfSettings,
) -> anyhow::Result<std::sync::Arc<crate::input::Source>> {
    use crate::mujoco::{Model, Version};
    // Recorded for the provenance (and its size checked) before MuJoCo reads it.
    ctx.read("mjcf", path, crate::harness::mjcf_input::MAX_MJCF_BYTES)?;
    let mut errors = Vec::new();
    let mut model = None;
    for v in Version::ALL.iter().rev() {
        match v.available().and_then(|()| Model::from_file_with(path, *v)) {
            Ok(m) => {
                model = Some(m);
                break;
            }
            Err(e) => errors.push(e.to_string()),
        }
    }
    let Some(model) = model else {
        bail!(
            "no MuJoCo version loads {}: {}",
            path.display(),
            errors.join("; ")
        );
    };
    let (urdf, notes) = crate::harness::mjcf_input::urdf_of(&model, path)?;
    ctx.note(&format!(
        "{}: read through MuJoCo {}'s compiled model",
        path.display(),
        model.version()
    ));
    for n in notes {
        ctx.note(&format!("{}: {n}", path.display()));
    }
    let g = model.gravity();
    if settings.file_gravity {
        if g[0] != 0.0 || g[1] != 0.0 || g[2] > 0.0 || !g[2].is_finite() {
            bail!(
                "MJCF {}: <option gravity=\"{} {} {}\">: armbond simulates gravity along -z; give --gravity to choose its magnitude",
                path.display(),
                g[0],
                g[1],
                g[2]
            );
        }
        settings.gravity = 0.0 - g[2];
        ctx.note(&format!(
            "{}: the file's gravity, {} m/s^2 along -z (--gravity overrides it)",
            path.display(),
            settings.gravity
        ));
    } else if g != [0.0, 0.0, -settings.gravity] {
        let gravity = settings.gravity;
        ctx.note(&format!(
            "{}: the file's gravity ({} {} {}) m/s^2 is not used: armbond simulates {gravity} m/s^2 along -z (--gravity sets it)",
            path.display(),
            g[0],
            g[1],
            g[2]
        ));
    }
    Ok(std::sync::Arc::new(crate::input::Source::from_text(
        crate::input::Origin::File(path.to_owned()),
        urdf,
    )))
}

/// Says how a scenario is set up (when verbose) and warns where its model
/// cannot follow its motions ([`Scenario::implausibilities`]).
pub fn describe(sc: &Scenario, ctx: &RunContext) {
    ctx.verbose(&format!(
        "scenario `{}`: {} joints from {}, step {} s, {}, {} motion(s); the step passed the stability check",
        sc.name(),
        sc.trusted().joints.len(),
        sc.trusted().source.display(),
        sc.options().timestep,
        sc.options().integrator.name(),
        sc.motions().len()
    ));
    for w in sc.implausibilities() {
        ctx.warn(&w);
    }
}

/// The robot of `--urdf` with the drives of `--drives` when given, each
/// file read once through the run context; the reader's notes said with
/// the URDF's path.
pub fn read_robot(
    ctx: &RunContext,
    urdf: &Path,
    drives: Option<&Path>,
) -> anyhow::Result<crate::robot::Robot> {
    use crate::robot::{DriveFile, MAX_URDF_BYTES, Robot, drives::MAX_DRIVE_BYTES};
    let drives = drives
        .map(|d| -> anyhow::Result<DriveFile> {
            let s = ctx.read("drives", d, MAX_DRIVE_BYTES)?;
            Ok(DriveFile::from_toml_str(&s.text, s.path())?)
        })
        .transpose()?;
    let s = ctx.read("urdf", urdf, MAX_URDF_BYTES)?;
    let robot = Robot::from_urdf_str(&s.text, s.path(), drives.as_ref())?;
    for n in &robot.notes {
        ctx.note(&format!("{}: {n}", s.path().display()));
    }
    Ok(robot)
}

/// A text report's file: the path given, else `default`; `None` for `-`,
/// which sends the report to standard output (and the human text to
/// standard error, see [`RunContext::human`]).
pub fn report_file(given: Option<&Path>, default: impl FnOnce() -> PathBuf) -> Option<PathBuf> {
    (!is_stdout(given)).then(|| given.map_or_else(default, Path::to_owned))
}

/// Whether an output path is `-`, standard output.
pub fn is_stdout(given: Option<&Path>) -> bool {
    given == Some(Path::new("-"))
}

/// Refuses an output path for a writer that picks its format from a
/// fixed extension (`png` for plots, `rrd` for rerun recordings) when the
/// path ends otherwise, naming the flag: a `--png x.txt` fails before any
/// work instead of after it, in the plotting library's words.
pub fn check_extension(path: &Path, flag: &str, ext: &str) -> anyhow::Result<()> {
    let given = path.extension().map(|e| e.to_string_lossy().to_lowercase());
    if given.as_deref() != Some(ext) {
        bail!(
            "{flag} {}: the file name must end in .{ext}, the only format this output is written in",
            path.display()
        );
    }
    Ok(())
}

/// Fails early when an output file cannot be written where asked: the path
/// is a directory, or an ancestor that exists is not a directory.
pub fn check_output_path(path: &Path) -> anyhow::Result<()> {
    if path.starts_with("-") {
        bail!(
            "`{}`: `-` (standard output) is taken only for text reports (verify --json, paper --markdown and --json, sweep --csv, graph --csv); give a file name here",
            path.display()
        );
    }
    if path.is_dir() {
        bail!("{} is a directory, not a file", path.display());
    }
    let mut ancestor = path.parent();
    while let Some(a) = ancestor.filter(|a| !a.as_os_str().is_empty()) {
        if a.exists() {
            if !a.is_dir() {
                bail!(
                    "cannot write {}: {} is not a directory",
                    path.display(),
                    a.display()
                );
            }
            break;
        }
        ancestor = a.parent();
    }
    Ok(())
}

/// What a run's `run.json` says beyond its inputs and outputs.
#[derive(Default)]
pub struct Checks<'a> {
    /// The tolerances, for a command that compares.
    pub tolerances: Option<&'a Tolerances>,
    /// What the run simulated with, per scenario.
    pub settings: Option<serde_json::Value>,
    /// Whether its checks passed, for a command that checks.
    pub pass: Option<bool>,
}

/// The settings of scenarios for `run.json`: per scenario its time step,
/// integrator and gravity, and the model file under test where there is one.
pub fn settings(scenarios: &[Scenario]) -> serde_json::Value {
    serde_json::Value::Array(
        scenarios
            .iter()
            .map(|s| {
                serde_json::json!({
                    "scenario": s.name(),
                    "timestep": s.options().timestep,
                    "integrator": s.options().integrator.name(),
                    "gravity": s.options().gravity,
                    "model_file": s.user_model().map(|u| u.file.path.display().to_string()),
                })
            })
            .collect(),
    )
}

/// Publishes a run's staged files with its `run.json` (listing them, the
/// inputs the context read, and the tolerances of a command that compares)
/// and keeps its directory; returns the directory for the closing message.
pub fn publish_run(
    run: RunDir,
    mut out: Staging,
    ctx: &RunContext,
    checks: Checks<'_>,
) -> anyhow::Result<PathBuf> {
    let Checks {
        tolerances,
        settings,
        pass,
    } = checks;
    let mut written: Vec<PathBuf> = out.finals().map(Path::to_owned).collect();
    let manifest_path = run.join("run.json");
    written.push(manifest_path.clone());
    let provenance = ctx.provenance();
    let tolerances = tolerances
        .map(serde_json::to_value)
        .transpose()
        .context("the tolerances as JSON")?;
    let manifest = run.manifest(
        &ctx.command_line,
        &provenance,
        tolerances,
        settings,
        &written,
        pass,
    );
    out.write(
        &manifest_path,
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    out.publish()?;
    let dir = run.dir().to_owned();
    if let Some(note) = run.keep() {
        ctx.note(&note);
    }
    Ok(dir)
}

/// Publishes a set of files written outside a run directory and says
/// `wrote <path>` for each.
pub fn publish(out: Staging, ctx: &RunContext) -> anyhow::Result<()> {
    let written: Vec<PathBuf> = out.finals().map(Path::to_owned).collect();
    out.publish()?;
    for path in written {
        ctx.out(&format!("wrote {}", path.display()));
    }
    Ok(())
}
