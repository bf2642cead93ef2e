//! Tolerances that scale with the problem: an absolute floor plus a part
//! relative to the trusted signal, checked sample by sample; a sweep of
//! the arm's gear ratio, masses and time step through `verify` (closed and
//! open loop) with no false failure; and a 1 % model error that still
//! fails, said to be beyond what round-off can explain.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use armbond::harness::compare::{SignalSpec, Tolerance, Tolerances, compare};
use armbond::harness::engine::{JointState, Sample};
use common::{armbond, set_value, temp_dir};

fn sample(t: f64, q: f64) -> Sample {
    Sample::new(
        JointState {
            t,
            q: vec![q],
            qd: vec![0.0],
            i: vec![0.0],
        },
        vec![0.0],
        &[0.0],
        vec![0.0],
    )
}

#[test]
fn the_allowed_difference_is_the_floor_plus_the_relative_part_of_the_trusted_value() {
    let spec = SignalSpec {
        name: "q.j".into(),
        kind: "q",
        joint: Some(0),
        unit: "rad",
    };
    // Trusted 1 then 100 rad; the candidate 1.5e-9 off at the first sample
    // and 5e-8 off at the second. Allowed: 1e-9 + 1e-9 * 1 = 2e-9, then
    // 1e-9 + 1e-9 * 100 = 1.01e-7: both within.
    let a = [sample(0.0, 1.0), sample(1.0, 100.0)];
    let b = [sample(0.0, 1.0 + 1.5e-9), sample(1.0, 100.0 + 5e-8)];
    let table = |rel: f64| {
        BTreeMap::from([(
            "q".to_owned(),
            Tolerance {
                abs: 1e-9,
                rel,
                why: "test".into(),
            },
        )])
    };
    let r = &compare(&a, &b, std::slice::from_ref(&spec), &table(1e-9))[0];
    assert!(r.pass, "{r:?}");
    assert_eq!(r.tolerance_max, 1e-9 + 1e-9 * 100.0);
    // Without the relative part the first sample already breaches.
    let r = &compare(&a, &b, std::slice::from_ref(&spec), &table(0.0))[0];
    assert_eq!(r.first_exceeded, Some(0.0));
    // The relative part is judged at each sample, not against the range:
    // 5e-8 at a trusted 1 rad breaches though the signal reaches 100 rad.
    let b = [sample(0.0, 1.0 + 5e-8), sample(1.0, 100.0)];
    let r = &compare(&a, &b, std::slice::from_ref(&spec), &table(1e-9))[0];
    assert_eq!(r.first_exceeded, Some(0.0));
}

#[test]
fn a_relative_part_must_be_in_zero_to_one_and_defaults_to_zero() {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tolerances.toml"))
            .unwrap();
    let t = Tolerances::from_toml_str(&text, Path::new("tolerances.toml")).unwrap();
    assert!(t.matched.values().all(|x| x.rel == 1e-9));
    let no_rel = text.replace("rel = 1e-9, ", "");
    let t = Tolerances::from_toml_str(&no_rel, Path::new("t.toml")).unwrap();
    assert!(t.matched.values().all(|x| x.rel == 0.0));
    for bad in ["rel = 1.0, ", "rel = -1e-9, ", "rel = nan, "] {
        let e =
            Tolerances::from_toml_str(&text.replacen("rel = 1e-9, ", bad, 1), Path::new("t.toml"))
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("t.toml") && e.contains("[matched].") && e.contains("rel must be"),
            "{bad}: {e}"
        );
    }
}

/// `verify --motion both` (closed and open loop, matched, three load
/// modes) on the parameter file with `edits` applied: exit code and output.
fn verify_edited(
    dir: &Path,
    name: &str,
    edits: &[(&str, &str, &str)],
    bondgraph: bool,
) -> (i32, String) {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    let edited = edits.iter().fold(text.clone(), |t, (section, key, value)| {
        set_value(&t, key, section, value)
    });
    let file = format!("{name}.toml");
    std::fs::write(dir.join(&file), edited).unwrap();
    std::fs::write(dir.join("base.toml"), text).unwrap();
    let mut args = vec![
        "verify",
        "--motion",
        "both",
        "--no-rrd",
        "--no-plots",
        "--quiet",
    ];
    if bondgraph {
        args.extend(["--params", "base.toml", "--bondgraph-params", &file]);
    } else {
        args.extend(["--params", &file]);
    }
    let out = armbond(&args, dir);
    (
        out.status.code().unwrap_or(-1),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn a_sweep_of_gear_ratio_masses_and_step_gives_no_false_failure_and_a_one_percent_error_fails() {
    let dir = temp_dir("tolerance-sweep");
    // Gear ratio 5 in both joints failed its open-loop replays at 1e-8 rad
    // until the fixed-step integrators stepped by dt exactly.
    for (name, edits) in [
        (
            "gear5",
            vec![
                ("[joint5]", "gear_ratio", "5.0"),
                ("[joint6]", "gear_ratio", "5.0"),
            ],
        ),
        (
            "gear60",
            vec![
                ("[joint5]", "gear_ratio", "60.0"),
                ("[joint6]", "gear_ratio", "60.0"),
            ],
        ),
        ("ee-light", vec![("[end_effector]", "mass", "0.2")]),
        ("ee-heavy", vec![("[end_effector]", "mass", "5.0")]),
        ("citrus-1kg", vec![("[citrus]", "mass", "1.0")]),
        ("dt-fine", vec![("[simulation]", "timestep", "5.0e-5")]),
        ("dt-coarse", vec![("[simulation]", "timestep", "2.5e-4")]),
    ] {
        let (code, out) = verify_edited(&dir, name, &edits, false);
        assert_eq!(code, 0, "{name}: a false failure\n{out}");
        assert!(out.contains("6 of 6 cases pass"), "{name}\n{out}");
    }
    // The trusted model against the same arm with rod 6 1 % heavier.
    let (code, out) = verify_edited(&dir, "rod6-heavier", &[("[rod6]", "mass", "0.1111")], true);
    assert_eq!(code, 1, "{out}");
    for drive in ["closed", "open"] {
        assert!(
            out.lines().any(|l| l.starts_with("FAIL harvest-both-")
                && l.contains(&format!("-{drive}-matched:"))
                && l.contains("beyond what round-off can explain")),
            "{drive}\n{out}"
        );
    }
}
