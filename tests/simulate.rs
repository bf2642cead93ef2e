//! The paper's motions run in MuJoCo under the shared controller, and the CLI
//! writes the 3 modes x 3 motions CSVs.

use std::process::Command;

use armbond::arm::motions::Motion;
use armbond::arm::params::{ArmParams, LoadMode};
use armbond::arm::{self};
use armbond::harness::engine::{self, csv_header};
use armbond::harness::mujoco_engine::MujocoEngine;
use armbond::mujoco::Model;

#[test]
fn every_motion_reaches_its_stroke_in_every_mode() {
    let p = ArmParams::builtin();
    let c = arm::controller(&p);
    // Static tracking error of the PD loop: gravity torque / (kp N Kt / Re).
    // The largest gravity torque here, harvest mode with the arm stretched
    // out, is below (0.73*0.03 + 0.11*0.16 + 1.05*0.31 + 0.285*0.4) * 9.81 = 4.7 N m,
    // and kp N Kt / Re = 848 N m/rad, so the error stays below 6 mrad.
    let stiffness =
        p.controller.kp * p.joint5.gear_ratio * p.motor.torque_constant / p.motor.resistance;
    let bound = 4.7 / stiffness;
    for mode in LoadMode::ALL {
        let model = Model::from_xml_str(&arm::mjcf_for_mode(&p, mode).unwrap(), "arm.xml").unwrap();
        for motion in Motion::ALL {
            let mut eng = MujocoEngine::new(&model, &arm::robot(&p, mode).unwrap()).unwrap();
            let traj = motion.trajectory(&p);
            let run = engine::run(&mut eng, &traj, &c, 100, &Default::default()).unwrap();
            let last = run.last().unwrap();
            assert!((last.t - p.motion.duration).abs() < 1e-12);
            let target = [
                p.joint5.start
                    + if motion.moves(0) {
                        p.joint5.stroke
                    } else {
                        0.0
                    },
                p.joint6.start
                    + if motion.moves(1) {
                        p.joint6.stroke
                    } else {
                        0.0
                    },
            ];
            for (k, (q, target)) in last.q.iter().zip(target).enumerate() {
                let err = (q - target).abs();
                assert!(
                    err < bound,
                    "{mode} {motion} joint {k}: error {err} rad > {bound}"
                );
            }
            // Mid-motion the joints cruise at the reference speed.
            let mid = &run[run.len() / 2];
            for k in 0..2 {
                let v = traj.joints[k].cruise_speed();
                assert!(
                    (mid.qd[k] - v).abs() < 1e-2 * v.abs().max(0.1),
                    "{mode} {motion} joint {k}: {} vs {v}",
                    mid.qd[k]
                );
            }
        }
    }
}

#[test]
fn simulate_writes_nine_csvs_with_the_documented_columns() {
    let dir = std::env::temp_dir().join(format!("armbond-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_armbond"))
        .args(["simulate", "--engine", "mujoco", "--out-dir"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let p = ArmParams::builtin();
    let rows = (p.motion.duration / p.simulation.timestep / 10.0).round() as usize + 1;
    for mode in ["idle", "unload", "harvest"] {
        for motion in ["v", "vi", "both"] {
            let path = dir.join(format!("sim_mujoco_{mode}_{motion}.csv"));
            let text = std::fs::read_to_string(&path).unwrap();
            let mut lines = text.lines();
            let joints = ["joint5".to_owned(), "joint6".to_owned()];
            assert_eq!(lines.next(), Some(csv_header(&joints).as_str()));
            let body: Vec<&str> = lines.collect();
            assert_eq!(body.len(), rows, "{}", path.display());
            for line in &body {
                let values: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
                assert_eq!(values.len(), 16);
                assert!(values.iter().all(|v| v.is_finite()));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
