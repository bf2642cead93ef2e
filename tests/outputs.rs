//! Output sets: staged, published together under a directory lock, and
//! nothing left behind by a failure.

use std::path::Path;
use std::time::Duration;

use armbond::output::{Cleanup, DirLock, LOCK_FILE, Staging};
use armbond::process::Owner;

mod common;
use common::temp_dir;

fn listing(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_published_set_replaces_the_old_files_and_leaves_no_staging_or_lock() {
    let dir = temp_dir("publish");
    std::fs::write(dir.join("a.csv"), "old a").unwrap();
    let mut out = Staging::new(&Cleanup::new());
    out.write(&dir.join("a.csv"), b"new a").unwrap();
    out.write(&dir.join("sub/b.csv"), b"new b").unwrap();
    // Until published, the old file is what a reader sees.
    assert_eq!(std::fs::read_to_string(dir.join("a.csv")).unwrap(), "old a");
    assert!(!dir.join("sub/b.csv").exists());
    out.publish().unwrap();
    assert_eq!(std::fs::read_to_string(dir.join("a.csv")).unwrap(), "new a");
    assert_eq!(
        std::fs::read_to_string(dir.join("sub/b.csv")).unwrap(),
        "new b"
    );
    assert_eq!(listing(&dir), ["a.csv", "sub"]);
    assert_eq!(listing(&dir.join("sub")), ["b.csv"]);
}

#[test]
fn a_set_that_fails_before_publishing_leaves_the_old_set_whole() {
    // `simulate --mode all` failing on a later case overwrote the earlier
    // CSVs: a mixed set of new and old.
    let dir = temp_dir("fail");
    std::fs::write(dir.join("a.csv"), "old a").unwrap();
    std::fs::write(dir.join("b.csv"), "old b").unwrap();
    {
        let mut out = Staging::new(&Cleanup::new());
        out.write(&dir.join("a.csv"), b"new a").unwrap();
        // The command fails here; the set is dropped unpublished.
    }
    assert_eq!(std::fs::read_to_string(dir.join("a.csv")).unwrap(), "old a");
    assert_eq!(std::fs::read_to_string(dir.join("b.csv")).unwrap(), "old b");
    assert_eq!(listing(&dir), ["a.csv", "b.csv"]);
}

#[test]
fn a_file_staged_but_never_written_stops_publication_before_anything_moves() {
    let dir = temp_dir("unwritten");
    std::fs::write(dir.join("a.csv"), "old a").unwrap();
    let mut out = Staging::new(&Cleanup::new());
    out.write(&dir.join("a.csv"), b"new a").unwrap();
    let _ = out.path(&dir.join("plot.png")).unwrap();
    let e = out.publish().unwrap_err().to_string();
    assert!(e.contains("plot.png") && e.contains("never written"), "{e}");
    assert_eq!(std::fs::read_to_string(dir.join("a.csv")).unwrap(), "old a");
    assert_eq!(listing(&dir), ["a.csv"]);
}

#[test]
fn a_directory_as_a_destination_is_refused_when_staged() {
    let dir = temp_dir("dir-target");
    std::fs::create_dir_all(dir.join("x.csv")).unwrap();
    let e = Staging::new(&Cleanup::new())
        .path(&dir.join("x.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.csv") && e.contains("is a directory"), "{e}");
}

#[test]
fn a_held_lock_makes_a_second_taker_wait_then_name_the_owner() {
    let dir = temp_dir("lock");
    let held = DirLock::acquire(&dir, Duration::ZERO, &Cleanup::new()).unwrap();
    let e = DirLock::acquire(&dir, Duration::from_millis(100), &Cleanup::new())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&format!("process {}", std::process::id())) && e.contains(LOCK_FILE),
        "{e}"
    );
    drop(held);
    assert!(!dir.join(LOCK_FILE).exists());
    DirLock::acquire(&dir, Duration::ZERO, &Cleanup::new()).unwrap();
}

#[test]
fn a_lock_left_by_a_dead_process_is_taken_over() {
    let dir = temp_dir("stale");
    // Above Linux's largest process id (2^22), so no such process runs.
    std::fs::write(dir.join(LOCK_FILE), "4194305\n").unwrap();
    let lock = DirLock::acquire(&dir, Duration::ZERO, &Cleanup::new()).unwrap();
    let owner = std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap();
    assert_eq!(owner.trim(), Owner::this().token());
    drop(lock);
    // A live process whose id is the lock's but which started at another
    // time is not the owner (the id was reused): taken over at once, not
    // waited on for a minute and called "another armbond run".
    let me = Owner::this();
    let reused = Owner {
        start: me.start - 1,
        ..me
    };
    std::fs::write(dir.join(LOCK_FILE), reused.token()).unwrap();
    let start = std::time::Instant::now();
    let lock = DirLock::acquire(&dir, Duration::from_secs(60), &Cleanup::new()).unwrap();
    assert!(start.elapsed() < Duration::from_secs(5));
    drop(lock);
    assert_eq!(listing(&dir), Vec::<String>::new());
}

#[test]
fn a_lock_that_is_a_directory_or_holds_no_owner_is_refused_at_once_with_its_path() {
    let dir = temp_dir("odd-locks");
    let lock = dir.join(LOCK_FILE);
    for (make, said) in [
        (
            &(|p: &Path| std::fs::create_dir(p).unwrap()) as &dyn Fn(&Path),
            "a directory",
        ),
        (&|p: &Path| std::fs::write(p, "").unwrap(), "holds no owner"),
        (
            &|p: &Path| std::fs::write(p, "not a pid\n").unwrap(),
            "holds no owner",
        ),
    ] {
        make(&lock);
        let start = std::time::Instant::now();
        let e = DirLock::acquire(&dir, Duration::from_secs(60), &Cleanup::new())
            .unwrap_err()
            .to_string();
        assert!(start.elapsed() < Duration::from_secs(5), "waited: {e}");
        assert!(
            e.contains(&lock.display().to_string()) && e.contains(said) && e.contains("remove it"),
            "{e}"
        );
        // Left as it was, and no temporary beside it.
        assert!(lock.exists());
        assert_eq!(listing(&dir), [LOCK_FILE]);
        if lock.is_dir() {
            std::fs::remove_dir(&lock).unwrap();
        } else {
            std::fs::remove_file(&lock).unwrap();
        }
    }
}

#[test]
fn one_directory_spelt_two_ways_is_staged_and_locked_once() {
    // `viz` and `./viz` were two staging directories, so publishing took
    // the same lock twice and waited on itself; one file named two ways was
    // staged twice and its second rename failed.
    let dir = temp_dir("two-spellings");
    std::fs::create_dir(dir.join("sub")).unwrap();
    let mut out = Staging::new(&Cleanup::new());
    out.write(&dir.join("a.csv"), b"a").unwrap();
    out.write(&dir.join("./b.csv"), b"b").unwrap();
    out.write(&dir.join("sub/../a.csv"), b"a again").unwrap();
    let start = std::time::Instant::now();
    out.publish().unwrap();
    assert!(start.elapsed() < Duration::from_secs(5));
    assert_eq!(listing(&dir), ["a.csv", "b.csv", "sub"]);
    // The later write of the one file is the one published.
    assert_eq!(
        std::fs::read_to_string(dir.join("a.csv")).unwrap(),
        "a again"
    );
}

#[test]
fn a_set_dropped_unpublished_removes_the_directories_it_created_and_only_those() {
    // `graph --urdf BAD --export new/a/m.toml` left `new/a/` behind.
    let dir = temp_dir("outputs-created");
    let cleanup = Cleanup::new();
    std::fs::create_dir_all(dir.join("mine")).unwrap();
    std::fs::write(dir.join("mine/keep.txt"), b"the user's").unwrap();
    {
        let mut set = Staging::new(&cleanup);
        set.write(&dir.join("new/a/b/x.csv"), b"1").unwrap();
        set.write(&dir.join("mine/sub/y.csv"), b"2").unwrap();
        // dropped: the command failed
    }
    assert!(!dir.join("new").exists(), "{:?}", listing(&dir));
    assert_eq!(listing(&dir.join("mine")), ["keep.txt"]);
    // Published, they stay.
    let mut set = Staging::new(&cleanup);
    set.write(&dir.join("new/a/b/x.csv"), b"1").unwrap();
    set.publish().unwrap();
    assert_eq!(listing(&dir.join("new/a/b")), ["x.csv"]);
}

#[test]
fn a_refused_graph_command_leaves_no_directory() {
    let dir = temp_dir("outputs-refused-graph");
    std::fs::write(dir.join("bad.urdf"), "<robot name='x'><link name=").unwrap();
    let (code, c) = common::in_dir(
        &dir,
        &[
            "graph",
            "--urdf",
            "@bad.urdf",
            "--export",
            "@new/m.toml",
            "--dot",
            "@new/g.dot",
        ],
    );
    assert_eq!(code, 2, "{}", c.stderr());
    assert!(!dir.join("new").exists(), "{:?}", listing(&dir));
}

/// No output may replace an input or another output of the same run: each
/// row of the hardening issue, refused before any work with the flag and
/// the reason, the input left as it was and nothing written.
#[test]
fn an_output_that_is_an_input_or_another_output_is_refused() {
    let dir = temp_dir("outputs-vs-inputs");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let urdf = std::fs::read_to_string(root.join("tests/robots/tree.urdf")).unwrap();
    let model = std::fs::read_to_string(root.join("tests/models/dc_motor_gearbox.toml")).unwrap();
    let tolerances = std::fs::read_to_string(root.join("tolerances.toml")).unwrap();
    std::fs::write(dir.join("arm.xml"), &urdf).unwrap();
    std::fs::write(dir.join("tree.urdf"), &urdf).unwrap();
    std::fs::write(dir.join("m.toml"), &model).unwrap();
    std::fs::write(dir.join("tol.toml"), &tolerances).unwrap();
    let cases: [(&[&str], &str); 9] = [
        (
            &["mjcf", "--urdf", "arm.xml", "--out-dir", "."],
            "this run's urdf input",
        ),
        (
            &["graph", "m.toml", "--simulate", "0.1", "--csv", "m.toml"],
            "this run's model input",
        ),
        (
            &["graph", "m.toml", "--dot", "./m.toml"],
            "this run's model input",
        ),
        (
            &[
                "verify",
                "--urdf",
                "tree.urdf",
                "--json",
                "tree.urdf",
                "--out",
                "r1",
            ],
            "this run's urdf input",
        ),
        (
            &[
                "verify",
                "--urdf",
                "tree.urdf",
                "--tolerances",
                "tol.toml",
                "--json",
                "tol.toml",
                "--out",
                "r2",
            ],
            "this run's tolerances input",
        ),
        (
            &[
                "verify",
                "--urdf",
                "tree.urdf",
                "--out",
                "r3",
                "--json",
                "r3/run.json",
            ],
            "both the run's manifest run.json and --json",
        ),
        (
            &[
                "verify",
                "--urdf",
                "tree.urdf",
                "--out",
                "r4",
                "--rrd-dir",
                "rec",
                "--json",
                "rec/tree-wrist_roll-closed-matched.rrd",
            ],
            "both --json and the recording of case tree-wrist_roll-closed-matched",
        ),
        (
            &[
                "graph",
                "m.toml",
                "--simulate",
                "0.1",
                "--csv",
                "x.rrd",
                "--rrd",
                "x.rrd",
            ],
            "both --csv and --rrd",
        ),
        (
            &[
                "graph",
                "m.toml",
                "--simulate",
                "0.1",
                "--csv",
                "y",
                "--dot",
                "y",
            ],
            "both --csv and --dot",
        ),
    ];
    for (args, why) in cases {
        let before = std::fs::read_dir(&dir).unwrap().count();
        let out = common::armbond(args, &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(why), "{args:?}: {stderr}");
        assert_eq!(std::fs::read_to_string(dir.join("arm.xml")).unwrap(), urdf);
        assert_eq!(
            std::fs::read_to_string(dir.join("tree.urdf")).unwrap(),
            urdf
        );
        assert_eq!(std::fs::read_to_string(dir.join("m.toml")).unwrap(), model);
        assert_eq!(
            std::fs::read_to_string(dir.join("tol.toml")).unwrap(),
            tolerances
        );
        let after: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(after.len(), before, "{args:?} left {after:?}");
    }
}
