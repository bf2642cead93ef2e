//! Where a result came from, written into every JSON report: armbond's
//! version, the MuJoCo library's, and every input file by path and SHA-256
//! (a built-in copy by its name and the hash of its text; each the hash of
//! the text the run used, read once as a [`Source`]), so two reports
//! can be told apart by their inputs and an edited parameter file is seen.
//! Nothing here depends on the clock, the machine or the command line, so a
//! report stays identical bit for bit across runs.

use std::path::Path;

use crate::input::{InputError, Source};

use serde::Serialize;

/// One input of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Input {
    /// What the file is: `parameters`, `tolerances`, `urdf`, `drives`, ...
    pub role: String,
    /// The path as given, or `built-in <path>` for a compiled-in copy.
    pub path: String,
    /// SHA-256 of the bytes read, hexadecimal.
    pub sha256: String,
}

/// The versions and inputs of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// armbond's version.
    pub armbond: &'static str,
    /// The MuJoCo versions compared against, e.g. `2.2.2` or `2.2.2, 4.1.0`.
    pub mujoco: String,
    /// The inputs, in the order the command read them.
    pub inputs: Vec<Input>,
}

impl Default for Provenance {
    fn default() -> Self {
        Self::new()
    }
}

impl Provenance {
    /// The versions, no inputs yet.
    pub fn new() -> Provenance {
        Provenance {
            armbond: env!("CARGO_PKG_VERSION"),
            mujoco: crate::mujoco::Version::default().to_string(),
            inputs: Vec::new(),
        }
    }

    /// Names the MuJoCo versions the run compared against, in order
    /// (`2.2.2`, or `2.2.2, 4.1.0`).
    pub fn mujoco(&mut self, versions: &[crate::mujoco::Version]) {
        self.mujoco = versions
            .iter()
            .map(|v| v.release())
            .collect::<Vec<_>>()
            .join(", ");
    }

    /// Adds an input as it was read ([`Source`]): its path (or built-in
    /// name) and the hash of the text the run used.
    pub fn source(&mut self, role: &str, source: &Source) {
        self.inputs.push(Input {
            role: role.to_owned(),
            path: source.label(),
            sha256: source.sha256.clone(),
        });
    }

    /// Adds a file that a library outside armbond reads itself (an MJCF,
    /// which MuJoCo opens), hashed from the bytes of a separate read of at
    /// most `limit` bytes.
    pub fn file_read_elsewhere(
        &mut self,
        role: &str,
        path: &Path,
        limit: u64,
    ) -> Result<(), InputError> {
        let s = Source::read(path, limit)?;
        self.source(role, &s);
        Ok(())
    }
}

pub use crate::input::sha256_hex;
