//! Where a result came from, written into every JSON report: armbond's
//! version, the MuJoCo library's, and every input file by path and SHA-256
//! (a built-in copy by its name and the hash of its text), so two reports
//! can be told apart by their inputs and an edited parameter file is seen.
//! Nothing here depends on the clock, the machine or the command line, so a
//! report stays identical bit for bit across runs.

use std::path::Path;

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
    /// The MuJoCo library loaded, e.g. `2.2.2`.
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
        let mj = crate::mujoco::version();
        Provenance {
            armbond: env!("CARGO_PKG_VERSION"),
            mujoco: format!("{}.{}.{}", mj / 100, mj / 10 % 10, mj % 10),
            inputs: Vec::new(),
        }
    }

    /// Adds a file read from disk (read again here, at most 16 MiB).
    pub fn file(&mut self, role: &str, path: &Path) -> std::io::Result<()> {
        let text = crate::input::read_limited(path, 16 << 20)?;
        self.inputs.push(Input {
            role: role.to_owned(),
            path: path.display().to_string(),
            sha256: sha256_hex(text.as_bytes()),
        });
        Ok(())
    }

    /// Adds a compiled-in copy of the file `name`.
    pub fn builtin(&mut self, role: &str, name: &str, text: &str) {
        self.inputs.push(Input {
            role: role.to_owned(),
            path: format!("built-in {name}"),
            sha256: sha256_hex(text.as_bytes()),
        });
    }

    /// Adds `given` if set, else the file `default` in the working
    /// directory if it exists, else the built-in copy `text`: the order in
    /// which the commands choose a parameter or tolerance file.
    pub fn file_or_default(
        &mut self,
        role: &str,
        given: Option<&Path>,
        default: &str,
        text: &str,
    ) -> std::io::Result<()> {
        match given {
            Some(p) => self.file(role, p),
            None if Path::new(default).is_file() => self.file(role, Path::new(default)),
            None => {
                self.builtin(role, default, text);
                Ok(())
            }
        }
    }
}

pub use crate::input::sha256_hex;
