//! Names inside robot and model files are data, never paths: a joint, link
//! or motion named to climb out of the run directory writes nothing outside
//! it, and names that would make two cases one are refused.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use common::{armbond, temp_dir};

/// The hostile name: six levels up, then into a directory of its own.
const EVIL: &str = "x/../../../../../outside/evil";

/// A two-joint arm whose joints (and one link) carry `name`-based names.
fn urdf_with_joint_names(a: &str, b: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="hostile">
  <link name="base"/>
  <link name="{b}/link">
    <inertial><origin xyz="0.1 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
  </link>
  <joint name="{a}" type="continuous">
    <parent link="base"/><child link="{b}/link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="{b}" type="continuous">
    <parent link="{b}/link"/><child link="l2"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/>
  </joint>
</robot>
"#
    )
}

/// Every path under `root`, relative to it.
fn tree(root: &Path) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut todo = vec![root.to_owned()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            out.insert(p.strip_prefix(root).unwrap().to_owned());
            if p.is_dir() && !p.is_symlink() {
                todo.push(p);
            }
        }
    }
    out
}

#[test]
fn a_joint_named_to_climb_out_writes_nothing_outside_the_run_directory() {
    // Before: `evil-closed-matched.rrd` and `.png` (and their open-loop
    // twins) appeared in `outside/`, six levels above the run directory.
    // Deep enough that six levels up stays inside the sandbox.
    let sandbox = temp_dir("hostile-verify");
    let work = sandbox.join("a/b/c/d/e/f/g");
    std::fs::create_dir_all(&work).unwrap();
    std::fs::write(work.join("hostile.urdf"), urdf_with_joint_names("j1", EVIL)).unwrap();
    let traj = format!(
        "[[motion]]\nname = \"{EVIL}/motion\"\nduration = {{ value = 0.2, unit = \"s\" }}\nramp = {{ value = 0.05, unit = \"s\" }}\n[motion.joints.j1]\nfrom = {{ value = 0.0, unit = \"rad\" }}\nto = {{ value = 0.1, unit = \"rad\" }}\n"
    );
    std::fs::write(work.join("motions.toml"), traj).unwrap();
    let before = tree(&sandbox);
    let runs: [&[&str]; 3] = [
        &["verify", "--urdf", "hostile.urdf", "--out", "run1"],
        &[
            "verify",
            "--urdf",
            "hostile.urdf",
            "--trajectory",
            "motions.toml",
            "--out",
            "run2",
        ],
        &[
            "inverse",
            "--urdf",
            "hostile.urdf",
            "--motion",
            EVIL,
            "--every",
            "100",
        ],
    ];
    for args in runs {
        let out = armbond(args, &work);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let added: Vec<PathBuf> = tree(&sandbox).difference(&before).cloned().collect();
    let inside = |p: &PathBuf| {
        ["run1", "run2", "results"]
            .iter()
            .any(|r| p.starts_with(Path::new("a/b/c/d/e/f/g").join(r)))
    };
    let outside: Vec<&PathBuf> = added.iter().filter(|p| !inside(p)).collect();
    assert!(outside.is_empty(), "written outside the runs: {outside:?}");
    assert!(!sandbox.join("outside").exists());
    // The recordings are there, one per case, under readable names.
    let rrds: Vec<String> = std::fs::read_dir(work.join("run1/rrd"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    // j1, the hostile joint and all_joints, closed and open loop.
    assert_eq!(rrds.len(), 6, "{rrds:?}");
    assert!(
        rrds.iter()
            .any(|n| n.starts_with("hostile-x_.._.._.._.._.._outside_evil-")),
        "{rrds:?}"
    );
    let run2: Vec<String> = std::fs::read_dir(work.join("run2/plots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(run2.len(), 2, "{run2:?}");
}

#[test]
fn a_joint_named_all_joints_is_refused_not_merged_with_the_motion_of_all_joints() {
    // Before: the real all-joints motion was replaced by that joint's
    // sweep, rows were duplicated, and the run said "6 of 6 pass".
    let dir = temp_dir("hostile-all-joints");
    std::fs::write(
        dir.join("r.urdf"),
        urdf_with_joint_names("all_joints", "j2"),
    )
    .unwrap();
    let out = armbond(&["verify", "--urdf", "r.urdf", "--out", "run"], &dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("two motions are named `all_joints`"),
        "{stderr}"
    );
    assert!(!dir.join("run").exists());
}

#[test]
fn two_motions_of_one_name_are_refused_naming_the_file() {
    // Before: both rows reported the first motion's results; the second
    // never ran.
    let dir = temp_dir("hostile-two-motions");
    std::fs::write(dir.join("r.urdf"), urdf_with_joint_names("j1", "j2")).unwrap();
    let one = "[[motion]]\nname = \"m\"\nduration = { value = 0.2, unit = \"s\" }\nramp = { value = 0.05, unit = \"s\" }\n[motion.joints.j1]\nfrom = { value = 0.0, unit = \"rad\" }\nto = { value = 0.1, unit = \"rad\" }\n";
    std::fs::write(dir.join("m.toml"), format!("{one}{one}")).unwrap();
    let out = armbond(
        &[
            "verify",
            "--urdf",
            "r.urdf",
            "--trajectory",
            "m.toml",
            "--out",
            "run",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("m.toml") && stderr.contains("motion `m`: is the name of an earlier"),
        "{stderr}"
    );
    assert!(!dir.join("run").exists());
}

#[test]
fn a_motion_shorter_than_one_step_is_refused_not_passed_with_nothing_compared() {
    // Before: zero steps, every signal 0, "pass".
    let dir = temp_dir("hostile-short-motion");
    std::fs::write(dir.join("r.urdf"), urdf_with_joint_names("j1", "j2")).unwrap();
    std::fs::write(
        dir.join("m.toml"),
        "[[motion]]\nname = \"blink\"\nduration = { value = 1e-6, unit = \"s\" }\nramp = { value = 0.0, unit = \"s\" }\n[motion.joints]\n",
    )
    .unwrap();
    let out = armbond(
        &[
            "verify",
            "--urdf",
            "r.urdf",
            "--trajectory",
            "m.toml",
            "--out",
            "run",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("motion `blink` lasts 0.000001 s, less than one"),
        "{stderr}"
    );
}

/// Joint names with a comma, a quote and a line break: the CSV that
/// `inverse` writes keeps one column per field (the names quoted by CSV's
/// rules), and `fit` reads it back as truth with every row. Headers were
/// joined by commas: such a name made extra columns, or split the header
/// over two lines.
#[test]
fn names_with_commas_quotes_and_newlines_stay_one_csv_column() {
    let dir = temp_dir("hostile-csv");
    let (a, b) = ("elbow, left", "wrist &quot;roll&quot;&#10;second line");
    std::fs::write(dir.join("hostile.urdf"), urdf_with_joint_names(a, b)).unwrap();
    let out = armbond(
        &[
            "inverse",
            "--urdf",
            "hostile.urdf",
            "--every",
            "50",
            "--out",
            "t.csv",
        ],
        &dir,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("t.csv")).unwrap();
    let mut reader = csv::ReaderBuilder::new().from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_owned)
        .collect();
    let names = [
        "elbow, left".to_owned(),
        "wrist \"roll\"\nsecond line".to_owned(),
    ];
    assert_eq!(header.len(), 1 + 5 * names.len(), "{header:?}");
    assert!(header.contains(&format!("q.{}", names[1])), "{header:?}");
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert!(rows.len() > 5 && rows.iter().all(|r| r.len() == header.len()));
    let truth = armbond::harness::fit::csv_truth(&text, Path::new("t.csv"), &names).unwrap();
    assert_eq!(truth.len(), rows.len());
    assert_eq!(truth[3].q[1], rows[3][1 + 5].parse::<f64>().unwrap());
}
