//! The checked-in URDF and MJCF files are exactly what the commands generate
//! from the parameter file, urdf-rs reads them back, and MuJoCo loads the MJCF
//! with one stateful DC motor per joint.

use std::path::Path;

use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self, urdf};
use armbond::mujoco::{Integrator, Model};

fn repo(path: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

#[test]
fn checked_in_urdf_matches_the_generator() {
    let p = ArmParams::builtin();
    for mode in LoadMode::ALL {
        let path = repo(&format!("urdf/{}", urdf::file_name(&p, mode)));
        let on_disk =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            on_disk == urdf::generate(&p, mode),
            "{} is stale: run `armbond urdf`",
            path.display()
        );
        let robot = urdf_rs::read_file(&path).expect("urdf-rs parses the URDF");
        let expected_links = 3 + p.loads(mode).len();
        assert_eq!(robot.links.len(), expected_links);
        assert_eq!(robot.joints.len(), expected_links - 1);
    }
}

#[test]
fn checked_in_drive_file_matches_the_generator_and_reads_back() {
    let p = ArmParams::builtin();
    let path = repo(&format!("urdf/{}", arm::drives_file_name(&p)));
    let on_disk =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        on_disk == arm::drives_toml(&p),
        "{} is stale: run `armbond urdf`",
        path.display()
    );
    let d = armbond::robot::DriveFile::from_toml_str(&on_disk, &path).unwrap();
    assert_eq!(
        d,
        armbond::robot::DriveFile {
            path: path.clone(),
            ..arm::drives(&p)
        }
    );
}

#[test]
fn checked_in_mjcf_matches_the_converter_and_loads_in_mujoco() {
    let p = ArmParams::builtin();
    for mode in LoadMode::ALL {
        let path = repo(&format!("mjcf/{}", arm::mjcf_file_name(&p, mode)));
        let on_disk =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            on_disk == arm::mjcf_for_mode(&p, mode).unwrap(),
            "{} is stale: run `armbond mjcf`",
            path.display()
        );
        let m = Model::from_file(&path).expect("MuJoCo loads the MJCF");
        assert_eq!(
            (m.nq(), m.nv(), m.nu(), m.na()),
            (2, 2, 2, 2),
            "mode {mode}"
        );
        for (k, (joint, j)) in p.joints().iter().enumerate() {
            let a = m
                .actuator_id(&armbond::robot::actuator_name(joint))
                .unwrap();
            assert!(m.actuator_user_dynamics(a));
            assert_eq!(m.actuator_act_adr(a), Some(k));
            assert_eq!(m.actuator_gear()[6 * a], j.gear_ratio);
            let dof = m.joint_dof_adr(m.joint_id(joint).unwrap());
            let armature = p.motor.rotor_inertia * j.gear_ratio * j.gear_ratio;
            assert!((m.dof_armature()[dof] - armature).abs() <= 1e-15 * armature);
        }
        assert_eq!(m.gravity(), [0.0, 0.0, -p.gravity]);
        assert_eq!(m.timestep(), p.simulation.timestep);
        assert_eq!(m.integrator(), Integrator::Rk4);
    }
}
