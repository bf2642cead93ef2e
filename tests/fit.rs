//! Fitting a user's model to the rigid-body truth: wrong parameters are
//! recovered, parameters that act only together are reported as such, the
//! fitted file keeps its comments and verifies, and bad requests are named.

mod common;

use std::path::{Path, PathBuf};

use common::{armbond_in_process, temp_dir};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// The two-link model with `edit`, in a fresh directory: (dir, file).
fn model(name: &str, edit: impl Fn(&str) -> String) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(models().join("two_link_arm.toml")).unwrap();
    let dir = temp_dir(&format!("fit-{name}"));
    let p = dir.join(format!("{name}.toml"));
    let new = edit(&text);
    assert_ne!(new, text);
    std::fs::write(&p, new).unwrap();
    (dir, p)
}

/// `armbond fit` on the two-link arm: exit code, stdout, stderr.
fn fit(dir: &Path, model: &Path, free: &str, extra: &[&str]) -> (u8, String, String) {
    let urdf = models().join("two_link_arm.urdf");
    let out = dir.join("run");
    let fitted = dir.join("fitted.toml");
    let mut args = vec![
        "fit",
        "--urdf",
        urdf.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--free",
        free,
        "--out",
        out.to_str().unwrap(),
        "--fitted",
        fitted.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (code, c) = armbond_in_process(&args);
    (code, c.stdout(), c.stderr())
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("run/fit.json")).unwrap()).unwrap()
}

#[test]
fn a_ten_percent_mass_error_is_recovered_and_the_fitted_file_keeps_its_comments_and_verifies() {
    let (dir, m) = model("mass", |t| t.replacen("m2 = 0.8 ", "m2 = 0.88 ", 1));
    let (code, stdout, stderr) = fit(&dir, &m, "m2", &[]);
    assert_eq!(code, 0, "{stderr}");
    let r = report(&dir);
    let p = &r["parameters"][0];
    let after = p["after"].as_f64().unwrap();
    assert!((after - 0.8).abs() < 1e-6 * 0.8, "{after}");
    assert!(p["standard_error"].as_f64().unwrap() < 1e-6, "{p}");
    assert!(r["rms_before"].as_f64().unwrap() > 1e-2, "{r}");
    assert!(r["rms_after"].as_f64().unwrap() < 1e-9, "{r}");
    assert!(stdout.contains("m2"), "{stdout}");
    // The fitted file: the same text but the fitted line, its comment kept.
    let fitted = std::fs::read_to_string(dir.join("fitted.toml")).unwrap();
    let original = std::fs::read_to_string(&m).unwrap();
    let changed: Vec<(&str, &str)> = original
        .lines()
        .zip(fitted.lines())
        .filter(|(a, b)| a != b)
        .collect();
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert!(
        changed[0].1.starts_with("m2 = 0.8")
            && changed[0].1.contains("fitted by armbond (was 0.88")
            && changed[0].1.ends_with("kg"),
        "{changed:?}"
    );
    // And it verifies against MuJoCo to round-off.
    let urdf = models().join("two_link_arm.urdf");
    let out = dir.join("verify");
    let (code, c) = armbond_in_process(&[
        "verify",
        "--urdf",
        urdf.to_str().unwrap(),
        "--model",
        dir.join("fitted.toml").to_str().unwrap(),
        "--motion",
        "all_joints",
        "--no-rrd",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{}", c.stderr());
}

#[test]
fn three_parameters_of_one_link_each_ten_percent_off_are_recovered_together() {
    let (dir, m) = model("link2", |t| {
        t.replacen("m2 = 0.8 ", "m2 = 0.88 ", 1)
            .replacen("c2 = 0.1 ", "c2 = 0.09 ", 1)
            .replacen("I2 = 0.003 ", "I2 = 0.0033 ", 1)
    });
    let (code, _, stderr) = fit(&dir, &m, "m2,c2,I2", &[]);
    assert_eq!(code, 0, "{stderr}");
    let r = report(&dir);
    for (k, want) in [0.8, 0.1, 0.003].iter().enumerate() {
        let got = r["parameters"][k]["after"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-6 * want, "{k}: {got}");
    }
    assert!(r["indistinguishable"].as_array().unwrap().is_empty(), "{r}");
}

#[test]
fn two_parameters_that_act_only_as_a_sum_are_reported_as_indistinguishable() {
    // A hub inertia beside link 1's on the shoulder's junction: only
    // I1 + I1_hub reaches any torque.
    let (dir, m) = model("sum", |t| {
        t.replacen(
            "I1 = 0.0095     # kg m^2, link 1 about its centre of mass (the URDF's iyy)",
            "I1 = 0.0065     # kg m^2, link 1 less the hub\nI1_hub = 0.003",
            1,
        )
        .replacen(
            "[[element]]\nname = \"link1.I\"\nkind = \"I\"\nvalue = \"I1\"\n",
            "[[element]]\nname = \"link1.I\"\nkind = \"I\"\nvalue = \"I1\"\n\n[[element]]\nname = \"hub\"\nkind = \"I\"\nvalue = \"I1_hub\"\n",
            1,
        )
        .replacen(
            "[[bond]]\nname = \"b_I1\"\n",
            "[[bond]]\nname = \"b_hub\"\nfrom = \"J1\"\nto = \"hub\"\n\n[[bond]]\nname = \"b_I1\"\n",
            1,
        )
    });
    let (code, stdout, stderr) = fit(&dir, &m, "I1,I1_hub", &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("cannot tell `I1` and `I1_hub` apart"),
        "{stdout}"
    );
    let r = report(&dir);
    assert_eq!(r["indistinguishable"][0][0], "I1");
    assert_eq!(r["indistinguishable"][0][1], "I1_hub");
    assert!(r["parameters"][0]["standard_error"].is_null(), "{r}");
    // Their sum is what the data fix, and it is right.
    let sum = r["parameters"][0]["after"].as_f64().unwrap()
        + r["parameters"][1]["after"].as_f64().unwrap();
    assert!((sum - 0.0095).abs() < 1e-9, "{sum}");
}

#[test]
fn a_measured_csv_in_the_columns_inverse_writes_is_fitted_too() {
    let (dir, m) = model("csv", |t| t.replacen("m2 = 0.8 ", "m2 = 0.72 ", 1));
    let csv = dir.join("measured.csv");
    let urdf = models().join("two_link_arm.urdf");
    let (code, c) = armbond_in_process(&[
        "inverse",
        "--urdf",
        urdf.to_str().unwrap(),
        "--every",
        "20",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{}", c.stderr());
    let (code, _, stderr) = fit(&dir, &m, "m2", &["--data", csv.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let after = report(&dir)["parameters"][0]["after"].as_f64().unwrap();
    assert!((after - 0.8).abs() < 1e-6, "{after}");
}

#[test]
fn bad_fit_requests_are_refused_naming_the_parameter_or_the_column() {
    let (dir, m) = model("bad", |t| {
        t.replacen("m2 = 0.8 ", "m2 = 0.88 ", 1)
            .replacen("c2 = 0.1 ", "c2 = \"l1 / 3\" ", 1)
    });
    for (free, expect) in [
        ("nope", "cannot free `nope`: no parameter of that name"),
        ("g", "cannot free `g`: it is gravity"),
        (
            "c2",
            "cannot free `c2`: it is an expression of other parameters",
        ),
        ("m2,m2", "--free names `m2` twice"),
    ] {
        let (code, _, stderr) = fit(&dir, &m, free, &[]);
        assert_eq!(code, 2, "{free}: {stderr}");
        assert!(stderr.contains(expect), "{free}: {stderr}");
    }
    let csv = dir.join("short.csv");
    std::fs::write(&csv, "t,q.shoulder,qd.shoulder\n0,0,0\n").unwrap();
    let (code, _, stderr) = fit(&dir, &m, "m2", &["--data", csv.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("short.csv") && stderr.contains("has no column `qdd.shoulder`"),
        "{stderr}"
    );
}
