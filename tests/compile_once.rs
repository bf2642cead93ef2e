//! A scenario compiles its models once and hands out engines: a `verify`
//! matrix compiles each distinct model once, whatever the number of cases.

mod common;

use common::{armbond_in_process, temp_dir};

#[test]
fn a_verify_matrix_compiles_each_distinct_model_once() {
    // Before, every case rewrote and recompiled the MJCF and rebuilt the
    // bond graph (and the step check built the graph once more): 18 cases
    // of the arm compiled 36 models and built 21 graphs for the check.
    let dir = temp_dir("compile-once");
    let out = dir.join("run");
    let (code, capture) = armbond_in_process(&[
        "verify",
        "--no-rrd",
        "--no-plots",
        "--motion",
        "v",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{}", capture.stderr());
    // Three load modes, closed and open loop: six cases.
    assert!(
        capture.stdout().contains("6 of 6 cases pass"),
        "{}",
        capture.stdout()
    );
    let mut compiled = capture.compiled.lock().unwrap().clone();
    compiled.sort();
    assert_eq!(
        compiled,
        [
            "MuJoCo model harvest",
            "MuJoCo model idle",
            "MuJoCo model unload",
            "bond graph harvest",
            "bond graph idle",
            "bond graph unload",
        ]
    );
}

#[test]
fn a_modified_bond_graph_compiles_its_own_graph_and_the_trusted_one_for_the_step_check() {
    // With --bondgraph-params the two robots differ: MuJoCo's model, the
    // candidate's graph, and the trusted robot's graph for the step check,
    // each once.
    let dir = temp_dir("compile-once-candidate");
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/picking_arm.toml"),
    )
    .unwrap();
    let edited = dir.join("edited.toml");
    std::fs::write(
        &edited,
        common::set_value(&text, "mass", "[rod6]", "0.1111"),
    )
    .unwrap();
    let out = dir.join("run");
    let (code, capture) = armbond_in_process(&[
        "verify",
        "--no-rrd",
        "--no-plots",
        "--mode",
        "idle",
        "--motion",
        "vi",
        "--bondgraph-params",
        edited.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    // A 1 % mass error of rod 6: the check fails.
    assert_eq!(code, 1, "{}", capture.stderr());
    let compiled = capture.compiled.lock().unwrap().clone();
    assert_eq!(compiled.len(), 3, "{compiled:?}");
    assert!(
        compiled.iter().any(|c| c.contains("step check")),
        "{compiled:?}"
    );
}
