//! The drive file: per joint, an optional drive train (a DC motor with its
//! winding, rotor and gearbox, and the supply limit) that URDF cannot carry.
//! A joint without a drive is driven by a torque (or force) source.
//!
//! ```toml
//! [joint.elbow]
//! inductance = { value = 5.4e-3, unit = "H", source = "datasheet" }
//! resistance = { value = 2.3, unit = "ohm", source = "datasheet" }
//! torque_constant = { value = 0.39, unit = "N m/A", source = "datasheet" }
//! back_emf_constant = { value = 0.39, unit = "V s/rad", source = "equal to Kt in SI" }
//! rotor_inertia = { value = 7.2e-7, unit = "kg m^2", source = "datasheet" }
//! gear_ratio = { value = 20, unit = "1", source = "gearbox" }
//! supply_voltage = { value = 24, unit = "V", source = "supply" }
//! ```
//!
//! Every value is `{ value, unit, source }`; the unit must be exactly the
//! one shown, every value finite and positive.
//!
//! The smoothing speeds of the Coulomb friction law `-F tanh(qd / v_s)`
//! (a URDF gives `F` only) may be set for the whole robot, in place of the
//! default [`super::FRICTION_SMOOTHING_SPEED`]:
//!
//! ```toml
//! [friction]
//! smoothing_speed = { value = 0.05, unit = "rad/s", source = "fitted to the stall test" }
//! linear_smoothing_speed = { value = 0.01, unit = "m/s", source = "assumption" }
//! ```
//!
//! `smoothing_speed` applies to revolute and continuous joints,
//! `linear_smoothing_speed` to prismatic ones; either may be left out.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{Robot, RobotError};
use crate::mujoco::dc_motor::DcMotor;

/// A value as written in a file, with its unit and source.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quantity<T> {
    /// The number (or vector of numbers).
    pub value: T,
    /// The unit string, checked against the field's unit.
    pub unit: String,
    /// Where the value comes from: a datasheet, a paper's table, or an assumption.
    pub source: String,
}

/// One joint's drive train.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// The motor's electrical and electromechanical constants.
    pub motor: DcMotor,
    /// Rotor inertia, kg m^2 (reflected to the joint as `Je N^2`).
    pub rotor_inertia: f64,
    /// Gear ratio N (motor speed / joint speed).
    pub gear_ratio: f64,
    /// Supply voltage: the command is clamped to +- this, V.
    pub voltage_limit: f64,
}

impl Drive {
    /// The electromechanical natural frequency of the drive on a joint of
    /// inertia `j` (kg m^2, rotor included): `N sqrt(Kt Ke / (L j))`, rad/s.
    pub fn electromechanical_frequency(&self, j: f64) -> f64 {
        let m = &self.motor;
        self.gear_ratio * (m.torque_constant * m.back_emf_constant / (m.inductance * j)).sqrt()
    }

    /// The winding's electrical rate `R / L`, 1/s.
    pub fn electrical_rate(&self) -> f64 {
        self.motor.resistance / self.motor.inductance
    }

    /// The first quantity the simulation derives from the constants that
    /// overflows or underflows (each constant can be finite and positive
    /// while a product or ratio of them is not): what it is, its value and
    /// the constants it is made of; `None` when all are finite and
    /// positive. Checked where the file is read, so the error names the
    /// joint and the fields rather than a singular system later.
    pub fn overflow(&self) -> Option<(&'static str, f64, String)> {
        let n_ = crate::output::number;
        let m = &self.motor;
        let (l, r, kt, ke) = (
            m.inductance,
            m.resistance,
            m.torque_constant,
            m.back_emf_constant,
        );
        let (j, n, v) = (self.rotor_inertia, self.gear_ratio, self.voltage_limit);
        let derived = [
            (
                "electrical rate resistance / inductance (1/s)",
                r / l,
                format!("resistance {} ohm, inductance {} H", n_(r), n_(l)),
            ),
            (
                "reflected rotor inertia rotor_inertia x gear_ratio^2 (kg m^2)",
                j * n * n,
                format!("rotor_inertia {} kg m^2, gear_ratio {}", n_(j), n_(n)),
            ),
            (
                "joint torque per ampere torque_constant x gear_ratio (N m/A)",
                kt * n,
                format!("torque_constant {} N m/A, gear_ratio {}", n_(kt), n_(n)),
            ),
            (
                "back EMF per joint speed back_emf_constant x gear_ratio (V s/rad)",
                ke * n,
                format!("back_emf_constant {} V s/rad, gear_ratio {}", n_(ke), n_(n)),
            ),
            (
                "stall torque gear_ratio x torque_constant x supply_voltage / resistance (N m)",
                n * kt * v / r,
                format!(
                    "gear_ratio {}, torque_constant {} N m/A, supply_voltage {} V, resistance {} ohm",
                    n_(n),
                    n_(kt),
                    n_(v),
                    n_(r)
                ),
            ),
            (
                "electromechanical coupling torque_constant x back_emf_constant x gear_ratio^2 / inductance",
                kt * ke * n * n / l,
                format!(
                    "torque_constant {} N m/A, back_emf_constant {} V s/rad, gear_ratio {}, inductance {} H",
                    n_(kt),
                    n_(ke),
                    n_(n),
                    n_(l)
                ),
            ),
        ];
        derived
            .into_iter()
            .find(|(_, x, _)| !(x.is_finite() && *x > 0.0))
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    joint: BTreeMap<String, RawDrive>,
    friction: Option<RawFriction>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFriction {
    smoothing_speed: Option<Quantity<f64>>,
    linear_smoothing_speed: Option<Quantity<f64>>,
}

/// The smoothing speeds of Coulomb friction a drive file sets.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrictionSpeeds {
    /// On revolute and continuous joints, rad/s.
    pub angular: Option<f64>,
    /// On prismatic joints, m/s.
    pub linear: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrive {
    inductance: Quantity<f64>,
    resistance: Quantity<f64>,
    torque_constant: Quantity<f64>,
    back_emf_constant: Quantity<f64>,
    rotor_inertia: Quantity<f64>,
    gear_ratio: Quantity<f64>,
    supply_voltage: Quantity<f64>,
}

/// Drive trains by joint name, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveFile {
    /// The file (for messages).
    pub path: PathBuf,
    /// Per joint name.
    pub joints: BTreeMap<String, Drive>,
    /// The `[friction]` table's smoothing speeds.
    pub friction: FrictionSpeeds,
}

/// Largest drive file read, bytes.
pub const MAX_DRIVE_BYTES: u64 = 1 << 20;

impl DriveFile {
    /// Reads and validates a drive file.
    pub fn load(path: &Path) -> Result<DriveFile, RobotError> {
        let text = crate::input::Source::read(path, MAX_DRIVE_BYTES)?.text;
        Self::from_toml_str(&text, path)
    }

    /// Parses drive-file text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<DriveFile, RobotError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| RobotError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        // A value checked: its unit as shown, finite and positive, with a
        // source; errors name the file and `element`.
        let checked = |element: String, q: &Quantity<f64>, unit: &str| -> Result<f64, RobotError> {
            let err = |message: String| RobotError::Element {
                path: path.to_owned(),
                element: element.clone(),
                message,
            };
            if q.unit != unit {
                return Err(err(format!("unit must be \"{unit}\", got \"{}\"", q.unit)));
            }
            if !(q.value.is_finite() && q.value > 0.0) {
                return Err(err(format!("must be finite and > 0, got {}", q.value)));
            }
            if q.source.trim().is_empty() {
                return Err(err("say where the value comes from (`source`)".into()));
            }
            Ok(q.value)
        };
        let mut friction = FrictionSpeeds::default();
        if let Some(f) = &raw.friction {
            if let Some(q) = &f.smoothing_speed {
                friction.angular = Some(checked("friction.smoothing_speed".into(), q, "rad/s")?);
            }
            if let Some(q) = &f.linear_smoothing_speed {
                friction.linear =
                    Some(checked("friction.linear_smoothing_speed".into(), q, "m/s")?);
            }
        }
        let mut joints = BTreeMap::new();
        for (name, d) in raw.joint {
            let get = |field: &str, q: &Quantity<f64>, unit: &str| {
                checked(format!("joint.{name}.{field}"), q, unit)
            };
            let drive = Drive {
                motor: DcMotor {
                    inductance: get("inductance", &d.inductance, "H")?,
                    resistance: get("resistance", &d.resistance, "ohm")?,
                    back_emf_constant: get("back_emf_constant", &d.back_emf_constant, "V s/rad")?,
                    torque_constant: get("torque_constant", &d.torque_constant, "N m/A")?,
                },
                rotor_inertia: get("rotor_inertia", &d.rotor_inertia, "kg m^2")?,
                gear_ratio: get("gear_ratio", &d.gear_ratio, "1")?,
                voltage_limit: get("supply_voltage", &d.supply_voltage, "V")?,
            };
            if let Some((what, x, fields)) = drive.overflow() {
                return Err(RobotError::Element {
                    path: path.to_owned(),
                    element: format!("joint.{name}"),
                    message: format!(
                        "the {what} comes to {}, not a finite positive number ({fields}): a value is far outside any drive's (check its unit)",
                        crate::output::number(x)
                    ),
                });
            }
            joints.insert(name, drive);
        }
        Ok(DriveFile {
            path: path.to_owned(),
            joints,
            friction,
        })
    }

    /// Puts the drives on the robot's joints; a drive for a joint the robot
    /// does not have (or that is fixed) is an error naming it.
    pub fn attach(&self, robot: &mut Robot) -> Result<(), RobotError> {
        for (name, drive) in &self.joints {
            let k = robot.joint_index(name).ok_or_else(|| RobotError::Element {
                path: self.path.clone(),
                element: format!("joint.{name}"),
                message: match robot.followers.iter().find(|f| f.joint.name == *name) {
                    Some(f) => format!(
                        "joint `{name}` of {} mimics `{}`: it has no drive of its own (the leader's moves it)",
                        robot.source.display(),
                        robot.joints[f.leader].name
                    ),
                    None => format!(
                        "{} has no moving joint of this name (its moving joints: {})",
                        robot.source.display(),
                        robot.joint_names().join(", ")
                    ),
                },
            })?;
            robot.joints[k].drive = Some(*drive);
        }
        // The smoothing speeds, on every joint with friction (followers
        // too: their friction is booked to the leader's).
        let speeds = self.friction;
        let set = |j: &mut super::Joint| {
            let speed = match j.kind {
                super::JointKind::Prismatic => speeds.linear,
                _ => speeds.angular,
            };
            if let (Some(f), Some(v)) = (j.friction.as_mut(), speed) {
                f.speed = v;
            }
        };
        robot.joints.iter_mut().for_each(set);
        robot
            .followers
            .iter_mut()
            .map(|f| &mut f.joint)
            .for_each(set);
        Ok(())
    }

    /// The file's text, with `source` for every value (for generated files).
    pub fn to_toml(&self, header: &str, source: &dyn Fn(&str, &str) -> String) -> String {
        let mut s = String::new();
        for line in header.lines() {
            let _ = writeln!(s, "# {line}");
        }
        let f = self.friction;
        if f.angular.is_some() || f.linear.is_some() {
            let _ = writeln!(s, "\n[friction]");
            for (field, v, unit) in [
                ("smoothing_speed", f.angular, "rad/s"),
                ("linear_smoothing_speed", f.linear, "m/s"),
            ] {
                if let Some(v) = v {
                    let src = source("friction", field)
                        .replace('\\', "\\\\")
                        .replace('"', "\\\"");
                    let _ = writeln!(
                        s,
                        "{field} = {{ value = {v:?}, unit = \"{unit}\", source = \"{src}\" }}"
                    );
                }
            }
        }
        for (name, d) in &self.joints {
            let _ = writeln!(s, "\n[joint.{name}]");
            let m = &d.motor;
            for (field, v, unit) in [
                ("inductance", m.inductance, "H"),
                ("resistance", m.resistance, "ohm"),
                ("torque_constant", m.torque_constant, "N m/A"),
                ("back_emf_constant", m.back_emf_constant, "V s/rad"),
                ("rotor_inertia", d.rotor_inertia, "kg m^2"),
                ("gear_ratio", d.gear_ratio, "1"),
                ("supply_voltage", d.voltage_limit, "V"),
            ] {
                let src = source(name, field)
                    .replace('\\', "\\\\")
                    .replace('"', "\\\"");
                let _ = writeln!(
                    s,
                    "{field} = {{ value = {v:?}, unit = \"{unit}\", source = \"{src}\" }}"
                );
            }
        }
        s
    }
}
