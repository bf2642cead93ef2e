//! The URDF to MJCF converter agrees with MuJoCo's own URDF importer
//! (`mj_loadXML` on the .urdf): body masses, inertias, frames, joint axes and
//! anchors, to 1e-12, at the reference pose and at random poses.

use std::path::Path;

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self, urdf};
use armbond::mujoco::{BodyField, Data, Model};
use nalgebra::{Matrix3, Vector3};

const TOL: f64 = 1e-12;

fn mat(v: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(&v[..9])
}

/// World inertia tensor of body `b` about its centre of mass.
fn world_inertia(m: &Model, d: &Data, b: usize) -> Matrix3<f64> {
    let r = mat(&d.ximat()[9 * b..]);
    let i = &m.body_array(BodyField::Inertia)[3 * b..3 * b + 3];
    r * Matrix3::from_diagonal(&Vector3::new(i[0], i[1], i[2])) * r.transpose()
}

fn close(a: &[f64], b: &[f64], what: &str) {
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= TOL, "{what}: {a:?} vs {b:?}");
    }
}

#[test]
fn converter_matches_mujoco_urdf_import() {
    let p = ArmParams::builtin();
    let mut rng_state = 0x2545F4914F6CDD1Du64;
    let mut rand = move || {
        // xorshift64*: deterministic poses, no dependency.
        rng_state ^= rng_state >> 12;
        rng_state ^= rng_state << 25;
        rng_state ^= rng_state >> 27;
        (rng_state.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    for mode in LoadMode::ALL {
        let urdf_path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("urdf")
            .join(urdf::file_name(&p, mode));
        let theirs = Model::from_file(&urdf_path).expect("MuJoCo imports the URDF");
        let ours = Model::from_xml_str(&arm::mjcf_for_mode(&p, mode).unwrap(), "ours.xml").unwrap();
        let mut dt = Data::new(&theirs);
        let mut d_o = Data::new(&ours);
        let joints = ["joint5", "joint6"];
        let mut compared = 0;
        for trial in 0..20 {
            for j in joints {
                let q = if trial == 0 {
                    0.0
                } else {
                    (rand() - 0.5) * 4.0 * std::f64::consts::PI
                };
                let (jt, jo) = (theirs.joint_id(j).unwrap(), ours.joint_id(j).unwrap());
                dt.qpos_mut()[theirs.joint_qpos_adr(jt)] = q;
                d_o.qpos_mut()[ours.joint_qpos_adr(jo)] = q;
            }
            dt.forward().unwrap();
            d_o.forward().unwrap();
            for b in 1..ours.nbody() {
                let name = ours.body_name(b).unwrap();
                let bt = theirs
                    .body_id(&name)
                    .unwrap_or_else(|_| panic!("URDF import lacks body {name}"));
                let what = |f: &str| format!("mode {mode}, body {name}, {f}");
                close(
                    &ours.body_array(BodyField::Mass)[b..=b],
                    &theirs.body_array(BodyField::Mass)[bt..=bt],
                    &what("mass"),
                );
                close(
                    &d_o.xpos()[3 * b..3 * b + 3],
                    &dt.xpos()[3 * bt..3 * bt + 3],
                    &what("frame origin"),
                );
                close(
                    &d_o.xmat()[9 * b..9 * b + 9],
                    &dt.xmat()[9 * bt..9 * bt + 9],
                    &what("frame orientation"),
                );
                close(
                    &d_o.xipos()[3 * b..3 * b + 3],
                    &dt.xipos()[3 * bt..3 * bt + 3],
                    &what("centre of mass"),
                );
                let (io, it) = (
                    world_inertia(&ours, &d_o, b),
                    world_inertia(&theirs, &dt, bt),
                );
                close(io.as_slice(), it.as_slice(), &what("inertia tensor"));
                compared += 1;
            }
            for j in joints {
                let (jo, jt) = (ours.joint_id(j).unwrap(), theirs.joint_id(j).unwrap());
                close(
                    &d_o.xaxis()[3 * jo..3 * jo + 3],
                    &dt.xaxis()[3 * jt..3 * jt + 3],
                    &format!("{j} axis"),
                );
                close(
                    &d_o.xanchor()[3 * jo..3 * jo + 3],
                    &dt.xanchor()[3 * jt..3 * jt + 3],
                    &format!("{j} anchor"),
                );
            }
        }
        assert_eq!(compared, 20 * (2 + p.loads(mode).len()));
    }
}
