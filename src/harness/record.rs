//! Rerun recordings (.rrd) of a verification case: both engines' signals as
//! time series under `/mujoco/<kind>.<joint>` and `/bondgraph/...`, their
//! differences under `/error/...`, and both robots in 3D under `/world/...`,
//! all on the `sim_time` timeline, decimated to a rate the user sets.

use std::path::Path;

use nalgebra::Vector3;

use super::compare::SignalSpec;
use super::engine::Sample;
use crate::robot::Robot;

/// An error writing a recording.
#[derive(Debug, thiserror::Error)]
#[error("cannot write recording {path}: {message}")]
pub struct RecordError {
    /// The file.
    pub path: std::path::PathBuf,
    /// Why.
    pub message: String,
}

/// Rotation (x, y, z, w) that takes +z onto the unit vector `d`.
fn quat_z_to(d: Vector3<f64>) -> [f32; 4] {
    let z = Vector3::z();
    let c = z.cross(&d);
    let w = 1.0 + z.dot(&d);
    if w < 1e-9 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let n = (c.norm_squared() + w * w).sqrt();
    [
        (c.x / n) as f32,
        (c.y / n) as f32,
        (c.z / n) as f32,
        (w / n) as f32,
    ]
}

fn capsules(
    segments: &[(Vector3<f64>, Vector3<f64>, f32)],
    color: rerun::Color,
) -> rerun::Capsules3D {
    let lengths: Vec<f32> = segments
        .iter()
        .map(|(a, b, _)| (b - a).norm() as f32)
        .collect();
    let radii: Vec<f32> = segments.iter().map(|s| s.2).collect();
    let translations: Vec<[f32; 3]> = segments
        .iter()
        .map(|(a, _, _)| [a.x as f32, a.y as f32, a.z as f32])
        .collect();
    let quats: Vec<rerun::Quaternion> = segments
        .iter()
        .map(|(a, b, _)| {
            let d = b - a;
            let n = d.norm();
            rerun::Quaternion::from_xyzw(if n > 0.0 {
                quat_z_to(d / n)
            } else {
                [0.0, 0.0, 0.0, 1.0]
            })
        })
        .collect();
    rerun::Capsules3D::from_lengths_and_radii(lengths, radii)
        .with_translations(translations)
        .with_quaternions(quats)
        .with_colors(vec![color; segments.len()])
}

/// A capsule from one point to another, with its radius.
type Segment = (Vector3<f64>, Vector3<f64>, f32);

/// What to draw of a robot: for each moving body a capsule from its joint
/// to its first moving child's joint (a leaf body: to twice its centre of
/// mass, the far end of a uniform link), and a sphere at the centre of mass
/// of every welded body (the loads).
pub struct RobotShape<'a> {
    /// The robot.
    pub robot: &'a Robot,
}

impl RobotShape<'_> {
    fn segments(&self, q: &[f64]) -> (Vec<Segment>, Vec<[f32; 3]>) {
        let frames = self.robot.body_frames(q);
        let mut segs = Vec::new();
        let mut loads = Vec::new();
        for (i, b) in self.robot.bodies.iter().enumerate() {
            if b.joint.is_some() {
                let child = self
                    .robot
                    .bodies
                    .iter()
                    .position(|c| c.parent == Some(i) && c.joint.is_some());
                let end = match child {
                    Some(c) => frames[c].0,
                    None => frames[i].0 + frames[i].1 * (2.0 * b.com),
                };
                segs.push((frames[i].0, end, 0.015));
            } else if b.mass > 0.0 {
                let c = frames[i].0 + frames[i].1 * b.com;
                loads.push([c.x as f32, c.y as f32, c.z as f32]);
            }
        }
        (segs, loads)
    }
}

/// Writes one case's recording: signals every `every` samples.
pub fn write_case(
    path: &Path,
    case_name: &str,
    shape: &RobotShape<'_>,
    signals: &[SignalSpec],
    mujoco: &[Sample],
    bondgraph: &[Sample],
    every: usize,
) -> Result<(), RecordError> {
    let fail = |message: String| RecordError {
        path: path.to_owned(),
        message,
    };
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
    }
    // Write beside, then rename: no half-written recording under the final name.
    let tmp = crate::output::temp_path(path);
    let _guard = crate::output::TempGuard::new(&tmp);
    let rec = rerun::RecordingStreamBuilder::new("armbond")
        .recording_name(case_name)
        .save(&tmp)
        .map_err(|e| fail(e.to_string()))?;
    let result = (|| -> Result<(), Box<dyn std::error::Error>> {
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        rec.log_static(
            "world/mujoco",
            &rerun::Transform3D::from_translation([0.0, -0.35, 0.0]),
        )?;
        rec.log_static(
            "world/bondgraph",
            &rerun::Transform3D::from_translation([0.0, 0.35, 0.0]),
        )?;
        for (engine, color) in [("mujoco", [230, 120, 30]), ("bondgraph", [40, 120, 230])] {
            for sig in signals {
                rec.log_static(
                    format!("{engine}/{}", sig.name),
                    &rerun::SeriesLines::new()
                        .with_colors([color])
                        .with_names([format!("{engine} {} ({})", sig.name, sig.unit)]),
                )?;
            }
        }
        for (k, (a, b)) in mujoco.iter().zip(bondgraph).enumerate() {
            if k % every != 0 && k + 1 != mujoco.len() {
                continue;
            }
            rec.set_duration_secs("sim_time", a.t);
            for sig in signals {
                let (va, vb) = (sig.value(a), sig.value(b));
                rec.log(format!("mujoco/{}", sig.name), &rerun::Scalars::new([va]))?;
                rec.log(
                    format!("bondgraph/{}", sig.name),
                    &rerun::Scalars::new([vb]),
                )?;
                rec.log(
                    format!("error/{}", sig.name),
                    &rerun::Scalars::new([vb - va]),
                )?;
            }
            for (engine, s, color) in [
                ("mujoco", a, rerun::Color::from_rgb(230, 120, 30)),
                ("bondgraph", b, rerun::Color::from_rgb(40, 120, 230)),
            ] {
                let (segs, loads) = shape.segments(&s.q);
                rec.log(format!("world/{engine}/links"), &capsules(&segs, color))?;
                if !loads.is_empty() {
                    rec.log(
                        format!("world/{engine}/loads"),
                        &rerun::Points3D::new(loads)
                            .with_radii([0.03])
                            .with_colors([color]),
                    )?;
                }
            }
        }
        rec.flush_blocking()?;
        Ok(())
    })();
    drop(rec);
    match result {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| fail(e.to_string())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(fail(e.to_string()))
        }
    }
}
