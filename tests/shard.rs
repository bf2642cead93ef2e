//! A verify split into shards (`--shard i/n`) and joined (`armbond merge`):
//! every case runs exactly once, the merged report is the one-machine
//! report byte for byte, and shards that do not belong together are
//! refused by name.

use std::path::Path;

use armbond::harness::shard::{Shard, merge};

mod common;
use common::{armbond, temp_dir};

#[test]
fn a_partition_puts_every_case_in_exactly_one_shard() {
    for n in [1, 2, 3, 7, 100] {
        let shards: Vec<Shard> = (0..n)
            .map(|i| Shard::parse(&format!("{i}/{n}")).unwrap())
            .collect();
        for k in 0..500 {
            assert_eq!(shards.iter().filter(|s| s.takes(k)).count(), 1);
        }
    }
    for bad in ["", "3", "a/2", "2/2", "0/0", "-1/3", "0/100001", "1/2/3"] {
        let e = Shard::parse(bad).unwrap_err().to_string();
        assert!(e.contains(&format!("`{bad}`")), "{bad}: {e}");
    }
    assert_eq!(Shard::parse(" 1/ 4").unwrap(), Shard { index: 1, count: 4 });
}

fn run_ok(args: &[&str], dir: &Path) -> String {
    let out = armbond(args, dir);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{args:?}: {stderr}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn shards_merge_into_the_one_machine_report() {
    let dir = temp_dir("shards");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let urdf = root.join("tests/robots/tree.urdf");
    let urdf = urdf.to_str().unwrap();
    let tolerances = root.join("tolerances.toml");
    let tolerances = tolerances.to_str().unwrap();
    let base = [
        "verify",
        "--urdf",
        urdf,
        "--tolerances",
        tolerances,
        "--no-rrd",
        "--no-plots",
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|s| s.to_string()).collect()
    };
    fn args(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    run_ok(&args(&with(&["--out", "whole"])), &dir);
    let whole = std::fs::read_to_string(dir.join("whole/report.json")).unwrap();
    let cases = serde_json::from_str::<serde_json::Value>(&whole).unwrap()["cases"]
        .as_array()
        .unwrap()
        .len();
    assert!(cases >= 6, "{cases}");
    for i in 0..3 {
        let out = format!("s{i}");
        run_ok(
            &args(&with(&["--shard", &format!("{i}/3"), "--out", &out])),
            &dir,
        );
        let r: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(&out).join("report.json")).unwrap(),
        )
        .unwrap();
        // Round robin: shard i holds cases i, i + 3, ...
        assert_eq!(r["cases"].as_array().unwrap().len(), (cases + 2 - i) / 3);
        assert_eq!(r["shard"]["cases"].as_array().unwrap().len(), cases);
    }
    // In any order, into the report one machine wrote.
    run_ok(
        &[
            "merge",
            "s2",
            "s0",
            "s1",
            "--json",
            "merged.json",
            "--out",
            "m",
        ],
        &dir,
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("merged.json")).unwrap(),
        whole
    );
    let manifest = std::fs::read_to_string(dir.join("m/run.json")).unwrap();
    assert!(manifest.contains("shard report"), "{manifest}");

    let refused = |runs: &[&str], what: &str| {
        let mut a = vec!["merge"];
        a.extend_from_slice(runs);
        a.extend(["--out", "refused"]);
        let out = armbond(&a, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{runs:?}: {stderr}");
        assert!(stderr.contains(what), "{runs:?}: {stderr}");
        assert!(
            !dir.join("refused").exists(),
            "a refused merge writes nothing"
        );
    };
    refused(&["s0", "s1"], "shard 2/3 is missing");
    refused(&["s0", "s1", "s1", "s2"], "shard 1/3 is given twice");
    refused(&["whole", "s1"], "not a shard's report");
    // Another tolerance file (one comment more): another SHA-256.
    let other = dir.join("other_tolerances.toml");
    std::fs::write(
        &other,
        std::fs::read_to_string(tolerances).unwrap() + "# changed\n",
    )
    .unwrap();
    let mut v = with(&["--shard", "2/3", "--out", "t2"]);
    v[4] = other.to_str().unwrap().to_owned();
    run_ok(&args(&v), &dir);
    refused(&["s0", "s1", "t2"], "differ in the provenance");
    // A run killed before it published: no run.json.
    std::fs::create_dir_all(dir.join("killed")).unwrap();
    std::fs::copy(dir.join("s2/report.json"), dir.join("killed/report.json")).unwrap();
    refused(&["s0", "s1", "killed"], "no run.json");
    // A run interrupted after some of its cases publishes them in a report
    // marked incomplete (tests/bad_inputs.rs interrupts one): refused.
    std::fs::create_dir_all(dir.join("cut")).unwrap();
    std::fs::copy(dir.join("s2/run.json"), dir.join("cut/run.json")).unwrap();
    let mut r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s2/report.json")).unwrap())
            .unwrap();
    r["incomplete"] = serde_json::json!({"reason": "interrupted by a signal", "finished": 1, "cases": 2, "not_finished": ["x"]});
    std::fs::write(dir.join("cut/report.json"), r.to_string()).unwrap();
    refused(&["s0", "s1", "cut"], "interrupted after 1 of its 2 cases");
}

#[test]
fn merge_checks_every_case_is_where_the_partition_puts_it() {
    let shard = |index: usize, cases: &[&str]| {
        serde_json::json!({
            "pass": true, "provenance": {"armbond": "0", "mujoco": "2.2.2", "inputs": []},
            "timestep": 0.001, "integrator": "RK4", "models": [], "tolerances": {},
            "shard": {"index": index, "count": 2, "cases": ["a", "b", "c"]},
            "cases": cases.iter().map(|c| serde_json::json!({"name": c, "pass": *c != "c"})).collect::<Vec<_>>(),
        })
    };
    let ok = merge(&[
        ("x".into(), shard(1, &["b"])),
        ("y".into(), shard(0, &["a", "c"])),
    ])
    .unwrap();
    let names: Vec<&str> = ok["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["a", "b", "c"]);
    assert_eq!(ok["pass"], false, "case c failed");
    assert!(ok.get("shard").is_none());
    let err = |a: serde_json::Value, b: serde_json::Value| {
        merge(&[("x".into(), a), ("y".into(), b)])
            .unwrap_err()
            .to_string()
    };
    assert!(err(shard(0, &["a", "b"]), shard(1, &["b"])).contains("belongs to shard 1/2"));
    assert!(err(shard(0, &["a"]), shard(1, &["b"])).contains("case `c` of its shard did not run"));
    assert!(err(shard(0, &["a", "c", "a"]), shard(1, &["b"])).contains("appears twice"));
    assert!(err(shard(0, &["a", "c", "z"]), shard(1, &["b"])).contains("not in the matrix"));
    let mut other = shard(1, &["b"]);
    other["timestep"] = serde_json::json!(0.002);
    assert!(err(shard(0, &["a", "c"]), other).contains("differ in timestep"));
    // With --mujoco all, each shard carries the versions' comparison: the
    // same in every shard, and a failed one fails the merged report as it
    // fails one machine's.
    let with_versions = |index: usize, cases: &[&str], pass: bool| {
        let mut r = shard(index, cases);
        r["mujoco_versions"] = serde_json::json!([{"versions": "2.2.2 / 4.1.0", "pass": pass}]);
        r
    };
    // Every case passing: the versions decide.
    let all_pass = |pass: bool| {
        let mut a = with_versions(0, &["a", "c"], pass);
        a["cases"][1]["pass"] = serde_json::json!(true);
        let b = with_versions(1, &["b"], pass);
        merge(&[("x".into(), a), ("y".into(), b)]).unwrap()["pass"].clone()
    };
    assert_eq!(all_pass(true), true);
    assert_eq!(all_pass(false), false, "a failed versions comparison");
    assert!(
        err(
            with_versions(0, &["a", "c"], true),
            with_versions(1, &["b"], false)
        )
        .contains("differ in mujoco_versions")
    );
    assert!(err(with_versions(0, &["a", "c"], true), shard(1, &["b"])).contains("mujoco_versions"));
}
