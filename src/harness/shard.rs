//! A verify split over machines: a deterministic partition of the case
//! matrix into shards (`--shard i/n`, 0-based as a Slurm array task id),
//! each run anywhere with the same inputs, and the shards' reports joined
//! into the report one machine would have written ([`merge`]), after
//! checking that they were made from the same inputs by the same versions.
//!
//! Case `k` of the matrix (in its fixed order) belongs to shard `k mod n`:
//! round robin, so each shard gets every robot's and every motion's cases
//! in turn and the shards' loads stay within one case of each other.
//! Merging `s` shards of `c` cases costs `O(c log c)` (the names are
//! looked up in a map).

use std::collections::HashMap;

use serde::Serialize;
use serde_json::Value;

/// Shard `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Shard {
    /// From 0 to `count - 1`.
    pub index: usize,
    /// How many shards, at least 1.
    pub count: usize,
}

/// The most shards a partition has: far above any case matrix here (the
/// largest default matrix, a 43-joint humanoid's, has 88 cases).
pub const MAX_SHARDS: usize = 100_000;

/// Why a shard was not understood, or shards do not join.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    /// Not `i/n`.
    #[error(
        "`{0}`: a shard is `i/n`, shard i (from 0) of n, e.g. `0/4` (Slurm: $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT with --array=0-3)"
    )]
    Syntax(String),
    /// `i` or `n` out of range.
    #[error("`{given}`: the shard index must be from 0 to n - 1 and n from 1 to {MAX_SHARDS}")]
    Range {
        /// As given.
        given: String,
    },
    /// A report that is not a shard's, or is malformed.
    #[error("{report}: {what}")]
    NotAShard {
        /// Which report.
        report: String,
        /// What is missing or wrong.
        what: String,
    },
    /// Two shards disagree on something that must be the same.
    #[error(
        "{a} and {b} differ in {field}: shards must come from the same inputs (by SHA-256), versions and settings"
    )]
    Differ {
        /// One shard.
        a: String,
        /// The other.
        b: String,
        /// What differs.
        field: String,
    },
    /// A shard given twice, or missing.
    #[error("{0}")]
    Cover(String),
}

impl Shard {
    /// Reads `i/n`.
    pub fn parse(s: &str) -> Result<Shard, ShardError> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| ShardError::Syntax(s.to_owned()))?;
        let num = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| ShardError::Syntax(s.to_owned()))
        };
        let (index, count) = (num(i)?, num(n)?);
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(ShardError::Range {
                given: s.to_owned(),
            });
        }
        Ok(Shard { index, count })
    }

    /// Whether case `k` of the matrix is this shard's.
    pub fn takes(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The `shard` entry of a shard's report: which shard, and the names of
/// every case of the whole matrix in order (so a merge can tell that every
/// case ran exactly once).
pub fn report_entry(shard: Shard, all_cases: &[String]) -> Value {
    serde_json::json!({
        "index": shard.index,
        "count": shard.count,
        "cases": all_cases,
    })
}

/// What of the provenance must agree between shards: the versions and each
/// input's role and SHA-256 (the paths may differ between machines).
fn provenance_key(p: &Value) -> Value {
    let inputs: Vec<Value> = p["inputs"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|i| serde_json::json!([i["role"], i["sha256"]]))
                .collect()
        })
        .unwrap_or_default();
    serde_json::json!({
        "armbond": p["armbond"],
        "mujoco": p["mujoco"],
        "inputs": inputs,
    })
}

/// Joins the shards' reports (each with a name for messages: its run
/// directory) into the report of the whole matrix, as one machine writes
/// it: the cases in the matrix's order, `pass` when every case passed (and
/// every comparison of MuJoCo versions, with `--mujoco all`), the
/// provenance and settings of the first shard. Refuses reports that are
/// not shards, shards of different partitions, matrices, inputs (by
/// SHA-256), versions, settings or comparisons of MuJoCo versions, a
/// shard given twice or missing, and a
/// shard holding a case that is not its own.
pub fn merge(reports: &[(String, Value)]) -> Result<Value, ShardError> {
    let not = |report: &str, what: &str| ShardError::NotAShard {
        report: report.to_owned(),
        what: what.to_owned(),
    };
    if reports.is_empty() {
        return Err(ShardError::Cover("no shard to merge".into()));
    }
    struct Part<'a> {
        name: &'a str,
        report: &'a Value,
        index: usize,
        count: usize,
        all: Vec<&'a str>,
    }
    let mut parts = Vec::with_capacity(reports.len());
    for (name, report) in reports {
        let entry = report.get("shard").ok_or_else(|| {
            not(
                name,
                "not a shard's report (no `shard` entry: run verify with --shard i/n)",
            )
        })?;
        let field = |k: &str| {
            entry[k]
                .as_u64()
                .map(|v| v as usize)
                .ok_or_else(|| not(name, &format!("shard.{k} is not a count")))
        };
        let all = entry["cases"]
            .as_array()
            .ok_or_else(|| not(name, "shard.cases is not a list"))?
            .iter()
            .map(|c| {
                c.as_str()
                    .ok_or_else(|| not(name, "shard.cases holds a non-string"))
            })
            .collect::<Result<Vec<&str>, _>>()?;
        if report["cases"].as_array().is_none() {
            return Err(not(name, "cases is not a list"));
        }
        parts.push(Part {
            name,
            report,
            index: field("index")?,
            count: field("count")?,
            all,
        });
    }
    parts.sort_by_key(|p| p.index);
    let first = &parts[0];
    let count = first.count;
    for p in &parts[1..] {
        let differ = |field: &str| ShardError::Differ {
            a: first.name.to_owned(),
            b: p.name.to_owned(),
            field: field.to_owned(),
        };
        if p.count != count {
            return Err(differ("the number of shards"));
        }
        if p.all != first.all {
            return Err(differ("the case matrix"));
        }
        // `mujoco_versions` (verify --mujoco all) compares the versions on
        // the robots' poses, the same in every shard: one that differs was
        // made otherwise.
        for key in [
            "timestep",
            "integrator",
            "models",
            "tolerances",
            "mujoco_versions",
        ] {
            if p.report[key] != first.report[key] {
                return Err(differ(key));
            }
        }
        if provenance_key(&p.report["provenance"]) != provenance_key(&first.report["provenance"]) {
            return Err(differ("the provenance (versions or inputs' SHA-256)"));
        }
    }
    let mut seen = vec![None::<&str>; count];
    for p in &parts {
        if p.index >= count {
            return Err(not(p.name, &format!("shard {} of {count}", p.index)));
        }
        if let Some(other) = seen[p.index] {
            return Err(ShardError::Cover(format!(
                "shard {}/{count} is given twice: {other} and {}",
                p.index, p.name
            )));
        }
        seen[p.index] = Some(p.name);
    }
    if let Some(missing) = seen.iter().position(Option::is_none) {
        return Err(ShardError::Cover(format!(
            "shard {missing}/{count} is missing: give all {count} shards' run directories"
        )));
    }
    // Every case where the partition puts it, exactly once.
    let position: HashMap<&str, usize> =
        first.all.iter().enumerate().map(|(k, c)| (*c, k)).collect();
    let mut cases: Vec<Option<&Value>> = vec![None; first.all.len()];
    for p in &parts {
        let ran = p.report["cases"].as_array().expect("checked above");
        for c in ran {
            let name = c["name"]
                .as_str()
                .ok_or_else(|| not(p.name, "a case without a name"))?;
            let k = *position
                .get(name)
                .ok_or_else(|| not(p.name, &format!("case `{name}` is not in the matrix")))?;
            if k % count != p.index {
                return Err(not(
                    p.name,
                    &format!("case `{name}` belongs to shard {}/{count}", k % count),
                ));
            }
            if cases[k].replace(c).is_some() {
                return Err(not(p.name, &format!("case `{name}` appears twice")));
            }
        }
    }
    if let Some(k) = cases.iter().position(Option::is_none) {
        return Err(not(
            parts[k % count].name,
            &format!("case `{}` of its shard did not run", first.all[k]),
        ));
    }
    let cases: Vec<Value> = cases.into_iter().flatten().cloned().collect();
    // As one machine's run: every case passed and, with `--mujoco all`,
    // every comparison of the versions.
    let versions_pass = match &first.report["mujoco_versions"] {
        Value::Null => true,
        Value::Array(v) => v.iter().all(|d| d["pass"] == Value::Bool(true)),
        _ => return Err(not(first.name, "mujoco_versions is not a list")),
    };
    let pass = versions_pass && cases.iter().all(|c| c["pass"] == Value::Bool(true));
    let mut merged = first.report.clone();
    let obj = merged
        .as_object_mut()
        .ok_or_else(|| not(first.name, "not a JSON object"))?;
    obj.remove("shard");
    obj.insert("cases".into(), Value::Array(cases));
    obj.insert("pass".into(), Value::Bool(pass));
    Ok(merged)
}

/// The largest shard report read, bytes: a report holds about 300 bytes
/// per signal of each case (a 43-joint humanoid's 88 cases: about 6 MB).
pub const MAX_REPORT_BYTES: u64 = 256 << 20;
