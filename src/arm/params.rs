//! The arm's one parameter file: loading, unit checking and validation.
//!
//! Every quantity in the file is `{ value, unit, source }`. The loader accepts
//! exactly the SI unit a field must have (angles also in degrees, converted to
//! radians here), checks signs, finiteness and the triangle inequality of
//! every inertia, and collects warnings for values that load but look
//! physically implausible. Nothing outside this module reads the file.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// An error in the parameter file, naming the file and the field.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// The file could not be read.
    #[error("cannot read parameter file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not have the expected shape.
    #[error("parameter file {path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A field has a wrong unit, sign or value.
    #[error("parameter file {path}: field `{field}`: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The dotted name of the field, e.g. `rod5.mass`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

pub use crate::robot::Integrator;
pub use crate::robot::drives::Quantity;

type Scalar = Quantity<f64>;
type Vector = Quantity<[f64; 3]>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    model: RawModel,
    environment: RawEnvironment,
    rod5: RawRod,
    rod6: RawRod,
    joint5: RawJoint,
    joint6: RawJoint,
    motor: RawMotor,
    end_effector: RawLoad,
    citrus: RawLoad,
    motion: RawMotion,
    controller: RawController,
    simulation: RawSimulation,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    name: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnvironment {
    gravity: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRod {
    mass: Scalar,
    length: Scalar,
    com_distance: Scalar,
    ixx: Scalar,
    iyy: Scalar,
    izz: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    origin_xyz: Vector,
    origin_rpy: Vector,
    axis: Vector,
    gear_ratio: Scalar,
    damping: Scalar,
    start: Scalar,
    stroke: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotor {
    inductance: Scalar,
    resistance: Scalar,
    rotor_inertia: Scalar,
    torque_constant: Scalar,
    back_emf_constant: Scalar,
    supply_voltage: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoad {
    mass: Scalar,
    com_xyz: Vector,
    com_rpy: Vector,
    ixx: Scalar,
    iyy: Scalar,
    izz: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    duration: Scalar,
    ramp: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawController {
    kp: Scalar,
    kd: Scalar,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSimulation {
    timestep: Scalar,
    integrator: String,
}

/// Principal moments of inertia about the centre of mass, kg m^2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalInertia {
    /// About the body's principal x axis.
    pub ixx: f64,
    /// About the body's principal y axis.
    pub iyy: f64,
    /// About the body's principal z axis.
    pub izz: f64,
}

impl PrincipalInertia {
    /// The three moments as an array `[ixx, iyy, izz]`.
    pub fn to_array(self) -> [f64; 3] {
        [self.ixx, self.iyy, self.izz]
    }
}

/// A link of the arm: rod 5 or rod 6 (Table 2).
#[derive(Debug, Clone, PartialEq)]
pub struct Rod {
    /// Mass, kg.
    pub mass: f64,
    /// Length from its joint axis to the next joint (or flange), m.
    pub length: f64,
    /// Distance from its joint axis to its centre of mass along the rod, m.
    pub com_distance: f64,
    /// Principal inertia about the centre of mass, axes parallel to the link frame.
    pub inertia: PrincipalInertia,
}

/// A revolute joint of the arm, driven by a DC motor through a gearbox.
#[derive(Debug, Clone, PartialEq)]
pub struct JointParams {
    /// Position of the joint frame in the parent's frame, m.
    pub origin_xyz: [f64; 3],
    /// Orientation of the joint frame in the parent's frame (URDF roll, pitch, yaw), rad.
    pub origin_rpy: [f64; 3],
    /// Unit joint axis in the joint frame.
    pub axis: [f64; 3],
    /// Gearbox reduction N: motor speed = N * joint speed.
    pub gear_ratio: f64,
    /// Viscous friction at the joint (link side), N m s/rad.
    pub damping: f64,
    /// Joint angle at the start of the motion, rad.
    pub start: f64,
    /// Signed angle the joint turns during the motion, rad.
    pub stroke: f64,
}

/// The DC motor of Table 3 (both joints use the same type).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorParams {
    /// Winding inductance Le, H.
    pub inductance: f64,
    /// Winding resistance Re, ohm.
    pub resistance: f64,
    /// Rotor inertia Je, kg m^2 (motor side of the gearbox).
    pub rotor_inertia: f64,
    /// Torque constant Kt, N m/A.
    pub torque_constant: f64,
    /// Back-EMF constant Ke, V s/rad.
    pub back_emf_constant: f64,
    /// Supply voltage; the drive saturates at +- this value, V.
    pub supply_voltage: f64,
}

/// A rigid load carried at the tool flange (end-effector or citrus).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadParams {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the flange frame, m.
    pub com_xyz: [f64; 3],
    /// Orientation of the principal axes in the flange frame (roll, pitch, yaw), rad.
    pub com_rpy: [f64; 3],
    /// Principal inertia about the centre of mass.
    pub inertia: PrincipalInertia,
}

/// The motion's timing.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionParams {
    /// Duration of the motion, s.
    pub duration: f64,
    /// Length of the raised-cosine velocity ramp at each end, s.
    pub ramp: f64,
}

/// Gains of the shared voltage controller.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerParams {
    /// Proportional gain on the joint angle error, V/rad.
    pub kp: f64,
    /// Derivative gain on the joint speed error, V s/rad.
    pub kd: f64,
}

/// Simulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationParams {
    /// Fixed time step, s.
    pub timestep: f64,
    /// Integrator used by both engines.
    pub integrator: Integrator,
}

/// The three load modes of the paper (Section 3.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum LoadMode {
    /// No end-effector: only the links.
    Idle,
    /// The 1.05 kg end-effector, empty.
    Unload,
    /// The end-effector holding a 0.285 kg citrus.
    Harvest,
}

impl LoadMode {
    /// All modes, in the paper's order.
    pub const ALL: [LoadMode; 3] = [LoadMode::Idle, LoadMode::Unload, LoadMode::Harvest];

    /// Lower-case name, as used in file names and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            LoadMode::Idle => "idle",
            LoadMode::Unload => "unload",
            LoadMode::Harvest => "harvest",
        }
    }
}

impl serde::Serialize for LoadMode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl fmt::Display for LoadMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// All parameters of joints V and VI, validated, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// Model name, used for file names.
    pub name: String,
    /// Magnitude of gravity (acting along world -z), m/s^2.
    pub gravity: f64,
    /// Rod 5, moved by joint V.
    pub rod5: Rod,
    /// Rod 6, moved by joint VI.
    pub rod6: Rod,
    /// Joint V.
    pub joint5: JointParams,
    /// Joint VI.
    pub joint6: JointParams,
    /// The motor type driving both joints.
    pub motor: MotorParams,
    /// End-effector (unload and harvest modes).
    pub end_effector: LoadParams,
    /// Citrus (harvest mode).
    pub citrus: LoadParams,
    /// Motion timing.
    pub motion: MotionParams,
    /// Controller gains.
    pub controller: ControllerParams,
    /// Simulation settings.
    pub simulation: SimulationParams,
    /// Warnings about values that load but look implausible.
    pub warnings: Vec<String>,
}

/// The built-in parameter file (`urdf/picking_arm.toml`), compiled in.
pub const BUILTIN_TOML: &str = include_str!("../../urdf/picking_arm.toml");

/// The path the built-in parameter file has in the repository.
pub const BUILTIN_PATH: &str = "urdf/picking_arm.toml";

impl ArmParams {
    /// Loads and validates a parameter file.
    pub fn load(path: &Path) -> Result<Self, ParamError> {
        Self::from_raw(read_toml(path)?, path)
    }

    /// The parameter file a command reads when none is given: `urdf/picking_arm.toml`
    /// in the working directory if there is one (so editing it changes the
    /// results), else the copy built into the binary. Returns where it came
    /// from: the file's path, or `None` for the built-in copy.
    pub fn load_default() -> Result<(Self, Option<PathBuf>), ParamError> {
        let path = Path::new(BUILTIN_PATH);
        if path.is_file() {
            Ok((Self::load(path)?, Some(path.to_owned())))
        } else {
            Ok((Self::builtin(), None))
        }
    }

    /// The built-in arm of the paper.
    pub fn builtin() -> Self {
        Self::from_toml_str(BUILTIN_TOML, Path::new(BUILTIN_PATH))
            .expect("the built-in parameter file is validated by the test suite")
    }

    /// Parses and validates parameter text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ParamError> {
        Self::from_raw(parse_toml(text, path)?, path)
    }

    fn from_raw(raw: RawFile, path: &Path) -> Result<Self, ParamError> {
        let mut v = Validator::new(path);
        let params = v.build(raw)?;
        Ok(ArmParams {
            warnings: v.warnings,
            ..params
        })
    }

    /// The loads carried in a mode: `(link name, load)`, outermost last.
    pub fn loads(&self, mode: LoadMode) -> Vec<(&'static str, &LoadParams)> {
        match mode {
            LoadMode::Idle => vec![],
            LoadMode::Unload => vec![("end_effector", &self.end_effector)],
            LoadMode::Harvest => vec![
                ("end_effector", &self.end_effector),
                ("citrus", &self.citrus),
            ],
        }
    }

    /// The two joints with their names, in chain order.
    pub fn joints(&self) -> [(&'static str, &JointParams); 2] {
        [("joint5", &self.joint5), ("joint6", &self.joint6)]
    }

    /// Rotor inertia reflected to the joint, `Je N^2`, kg m^2, for a joint.
    pub fn reflected_rotor_inertia(&self, joint: &JointParams) -> f64 {
        self.motor.rotor_inertia * joint.gear_ratio * joint.gear_ratio
    }
}

/// Reads a parameter file and parses its TOML into `T`, with errors that
/// name the file (shared by the arm's and the 6-DOF arm's files).
pub(crate) fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ParamError> {
    let text =
        crate::input::read_limited(path, crate::input::MAX_TOML_BYTES).map_err(|source| {
            ParamError::Io {
                path: path.to_owned(),
                source,
            }
        })?;
    parse_toml(&text, path)
}

/// A parameter file's `model.name`, trimmed: it names the generated files,
/// so it must be a non-empty word of letters, digits, `_` and `-`; else an
/// error of `v`'s file naming the field.
pub(crate) fn model_name(v: &Validator<'_>, raw: &str) -> Result<String, ParamError> {
    let name = raw.trim().to_owned();
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(v.err(
            "model.name",
            format!(
                "must be a non-empty file-name-safe word (letters, digits, _ and -), got {name:?}"
            ),
        ));
    }
    Ok(name)
}

/// Parses parameter-file TOML into `T`; `path` names it in errors.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, ParamError> {
    toml::from_str(text).map_err(|e| ParamError::Syntax {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Checks `{ value, unit, source }` fields of a parameter file, naming the
/// file and the field in every error.
pub(crate) struct Validator<'a> {
    path: &'a Path,
    warnings: Vec<String>,
}

impl<'a> Validator<'a> {
    /// A validator for the file at `path`.
    pub(crate) fn new(path: &'a Path) -> Validator<'a> {
        Validator {
            path,
            warnings: Vec::new(),
        }
    }
}

impl Validator<'_> {
    pub(crate) fn err(&self, field: &str, message: impl Into<String>) -> ParamError {
        ParamError::Field {
            path: self.path.to_owned(),
            field: field.to_owned(),
            message: message.into(),
        }
    }

    fn warn(&mut self, field: &str, message: impl fmt::Display) {
        self.warnings.push(format!(
            "{}: field `{field}`: {message}",
            self.path.display()
        ));
    }

    pub(crate) fn check_unit(
        &self,
        field: &str,
        q_unit: &str,
        unit: &str,
    ) -> Result<(), ParamError> {
        if q_unit.trim() == unit {
            Ok(())
        } else {
            Err(self.err(
                field,
                format!("unit must be \"{unit}\", the file says \"{q_unit}\""),
            ))
        }
    }

    pub(crate) fn check_source(&self, field: &str, source: &str) -> Result<(), ParamError> {
        if source.trim().is_empty() {
            Err(self.err(
                field,
                "`source` is empty: name the paper's table or section, or write \"assumption: <reason>\"",
            ))
        } else {
            Ok(())
        }
    }

    pub(crate) fn finite(&self, field: &str, x: f64) -> Result<f64, ParamError> {
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, format!("value {x} is not a finite number")))
        }
    }

    /// Any finite value in the given unit.
    pub(crate) fn any(&self, field: &str, q: &Scalar, unit: &str) -> Result<f64, ParamError> {
        self.check_unit(field, &q.unit, unit)?;
        self.check_source(field, &q.source)?;
        self.finite(field, q.value)
    }

    /// A strictly positive value in the given unit.
    pub(crate) fn positive(&self, field: &str, q: &Scalar, unit: &str) -> Result<f64, ParamError> {
        let x = self.any(field, q, unit)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be positive, got {x} {unit}")))
        }
    }

    /// A value that is zero or positive.
    fn non_negative(&self, field: &str, q: &Scalar, unit: &str) -> Result<f64, ParamError> {
        let x = self.any(field, q, unit)?;
        if x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must not be negative, got {x} {unit}")))
        }
    }

    /// An angle in "rad" or "deg", returned in radians.
    pub(crate) fn angle(&self, field: &str, q: &Scalar) -> Result<f64, ParamError> {
        self.check_source(field, &q.source)?;
        let x = self.finite(field, q.value)?;
        match q.unit.trim() {
            "rad" => Ok(x),
            "deg" => Ok(x.to_radians()),
            other => Err(self.err(
                field,
                format!("unit must be \"rad\" or \"deg\", the file says \"{other}\""),
            )),
        }
    }

    pub(crate) fn vector(
        &self,
        field: &str,
        q: &Vector,
        unit: &str,
    ) -> Result<[f64; 3], ParamError> {
        self.check_unit(field, &q.unit, unit)?;
        self.check_source(field, &q.source)?;
        for (k, x) in q.value.iter().enumerate() {
            self.finite(&format!("{field}[{k}]"), *x)?;
        }
        Ok(q.value)
    }

    fn inertia(
        &mut self,
        section: &str,
        ixx: &Scalar,
        iyy: &Scalar,
        izz: &Scalar,
    ) -> Result<PrincipalInertia, ParamError> {
        let u = "kg m^2";
        let i = PrincipalInertia {
            ixx: self.positive(&format!("{section}.ixx"), ixx, u)?,
            iyy: self.positive(&format!("{section}.iyy"), iyy, u)?,
            izz: self.positive(&format!("{section}.izz"), izz, u)?,
        };
        // Principal moments of a real body satisfy A + B >= C for every
        // permutation (MuJoCo rejects inertias that do not).
        let names = ["ixx", "iyy", "izz"];
        let a = i.to_array();
        for k in 0..3 {
            let (p, q) = ((k + 1) % 3, (k + 2) % 3);
            if a[p] + a[q] < a[k] {
                return Err(self.err(
                    &format!("{section}.{}", names[k]),
                    format!(
                        "violates the triangle inequality of principal inertias: {} + {} = {:e} < {:e}",
                        names[p],
                        names[q],
                        a[p] + a[q],
                        a[k]
                    ),
                ));
            }
        }
        Ok(i)
    }

    fn rod(&mut self, section: &str, r: &RawRod) -> Result<Rod, ParamError> {
        let mass = self.positive(&format!("{section}.mass"), &r.mass, "kg")?;
        let length = self.positive(&format!("{section}.length"), &r.length, "m")?;
        let com_distance =
            self.non_negative(&format!("{section}.com_distance"), &r.com_distance, "m")?;
        if com_distance > length {
            self.warn(
                &format!("{section}.com_distance"),
                format!("{com_distance} m lies beyond the rod's length {length} m"),
            );
        }
        let inertia = self.inertia(section, &r.ixx, &r.iyy, &r.izz)?;
        // A link whose radius of gyration exceeds its length is implausible:
        // even a point mass at the far end of the link gives k = L.
        let implausible: Vec<String> = ["ixx", "iyy", "izz"]
            .iter()
            .zip(inertia.to_array())
            .filter_map(|(name, moment)| {
                let k = (moment / mass).sqrt();
                (k > length).then(|| {
                    format!(
                        "{name} = {moment:e} kg m^2 (k = {k:.3} m, {:.1} L)",
                        k / length
                    )
                })
            })
            .collect();
        if !implausible.is_empty() {
            self.warn(
                &format!("{section}.inertia"),
                format!(
                    "radius of gyration about the centre of mass longer than the link ({length} m): \
                     {}; physically implausible for a {mass} kg link, kept as given",
                    implausible.join(", ")
                ),
            );
        }
        Ok(Rod {
            mass,
            length,
            com_distance,
            inertia,
        })
    }

    fn joint(&mut self, section: &str, j: &RawJoint) -> Result<JointParams, ParamError> {
        let origin_xyz = self.vector(&format!("{section}.origin_xyz"), &j.origin_xyz, "m")?;
        let origin_rpy = self.vector(&format!("{section}.origin_rpy"), &j.origin_rpy, "rad")?;
        let axis_field = format!("{section}.axis");
        let axis = self.vector(&axis_field, &j.axis, "1")?;
        let norm = axis.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(self.err(&axis_field, "the joint axis must not be the zero vector"));
        }
        if (norm - 1.0).abs() > 1e-9 {
            self.warn(
                &axis_field,
                format!("axis has length {norm}, normalised to 1"),
            );
        }
        let axis = axis.map(|x| x / norm);
        let gear_ratio = self.positive(&format!("{section}.gear_ratio"), &j.gear_ratio, "1")?;
        let damping = self.non_negative(&format!("{section}.damping"), &j.damping, "N m s/rad")?;
        let start = self.angle(&format!("{section}.start"), &j.start)?;
        let stroke = self.angle(&format!("{section}.stroke"), &j.stroke)?;
        Ok(JointParams {
            origin_xyz,
            origin_rpy,
            axis,
            gear_ratio,
            damping,
            start,
            stroke,
        })
    }

    fn load(&mut self, section: &str, l: &RawLoad) -> Result<LoadParams, ParamError> {
        Ok(LoadParams {
            mass: self.positive(&format!("{section}.mass"), &l.mass, "kg")?,
            com_xyz: self.vector(&format!("{section}.com_xyz"), &l.com_xyz, "m")?,
            com_rpy: self.vector(&format!("{section}.com_rpy"), &l.com_rpy, "rad")?,
            inertia: self.inertia(section, &l.ixx, &l.iyy, &l.izz)?,
        })
    }

    fn build(&mut self, raw: RawFile) -> Result<ArmParams, ParamError> {
        let name = model_name(self, &raw.model.name)?;
        let gravity =
            self.non_negative("environment.gravity", &raw.environment.gravity, "m/s^2")?;
        let rod5 = self.rod("rod5", &raw.rod5)?;
        let rod6 = self.rod("rod6", &raw.rod6)?;
        let joint5 = self.joint("joint5", &raw.joint5)?;
        let joint6 = self.joint("joint6", &raw.joint6)?;
        let m = &raw.motor;
        let motor = MotorParams {
            inductance: self.positive("motor.inductance", &m.inductance, "H")?,
            resistance: self.positive("motor.resistance", &m.resistance, "ohm")?,
            rotor_inertia: self.positive("motor.rotor_inertia", &m.rotor_inertia, "kg m^2")?,
            torque_constant: self.positive("motor.torque_constant", &m.torque_constant, "N m/A")?,
            back_emf_constant: self.positive(
                "motor.back_emf_constant",
                &m.back_emf_constant,
                "V s/rad",
            )?,
            supply_voltage: self.positive("motor.supply_voltage", &m.supply_voltage, "V")?,
        };
        if (motor.torque_constant - motor.back_emf_constant).abs() > 1e-12 * motor.torque_constant {
            self.warn(
                "motor.back_emf_constant",
                format!(
                    "differs from the torque constant ({} vs {}): the motor's gyrator then does not \
                     conserve power, and the energy ledger will show the difference",
                    motor.back_emf_constant, motor.torque_constant
                ),
            );
        }
        let end_effector = self.load("end_effector", &raw.end_effector)?;
        let citrus = self.load("citrus", &raw.citrus)?;
        let duration = self.positive("motion.duration", &raw.motion.duration, "s")?;
        let ramp = self.non_negative("motion.ramp", &raw.motion.ramp, "s")?;
        if 2.0 * ramp > duration {
            return Err(self.err(
                "motion.ramp",
                format!("two ramps of {ramp} s do not fit in the motion's {duration} s"),
            ));
        }
        let controller = ControllerParams {
            kp: self.non_negative("controller.kp", &raw.controller.kp, "V/rad")?,
            kd: self.non_negative("controller.kd", &raw.controller.kd, "V s/rad")?,
        };
        let timestep = self.positive("simulation.timestep", &raw.simulation.timestep, "s")?;
        if timestep > duration {
            return Err(self.err(
                "simulation.timestep",
                format!("{timestep} s is longer than the motion's {duration} s"),
            ));
        }
        let integrator = match raw.simulation.integrator.trim() {
            "Euler" => Integrator::Euler,
            "RK4" => Integrator::Rk4,
            other => {
                return Err(self.err(
                    "simulation.integrator",
                    format!("must be \"Euler\" or \"RK4\", got {other:?}"),
                ));
            }
        };
        if integrator == Integrator::Euler && (joint5.damping > 0.0 || joint6.damping > 0.0) {
            self.warn(
                "simulation.integrator",
                "Euler with joint damping: MuJoCo 2.2's Euler integrates damping implicitly, the bond graph's \
                 semi-implicit Euler explicitly, so matched verification will differ at O(dt); use RK4",
            );
        }
        let tau_e = motor.inductance / motor.resistance;
        if integrator == Integrator::Euler && timestep >= 2.0 * tau_e {
            self.warn(
                "simulation.timestep",
                format!(
                    "{timestep} s is at least twice the electrical time constant Le/Re = {tau_e:e} s: \
                     explicit Euler on the winding current is unstable"
                ),
            );
        }
        Ok(ArmParams {
            name,
            gravity,
            rod5,
            rod6,
            joint5,
            joint6,
            motor,
            end_effector,
            citrus,
            motion: MotionParams { duration, ramp },
            controller,
            simulation: SimulationParams {
                timestep,
                integrator,
            },
            warnings: Vec::new(),
        })
    }
}
