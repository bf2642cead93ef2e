//! Reading input files with a size limit, so a wrong path (`/dev/zero`, a
//! log, a disk image) is refused instead of exhausting memory.

use std::io::Read as _;
use std::path::{Path, PathBuf};

/// Largest parameter, tolerance, drive or trajectory file (TOML) read,
/// bytes: such a file is kilobytes.
pub const MAX_TOML_BYTES: u64 = 4 << 20;

/// Largest MJCF file handed to MuJoCo, bytes (a robot's MJCF is kilobytes;
/// meshes live in files of their own).
pub const MAX_MJCF_BYTES: u64 = 16 << 20;

/// Reads the text of `path`, at most `limit` bytes; a longer file (or an
/// endless device) is an error saying so.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    let file = std::fs::File::open(path)?;
    let mut text = String::new();
    file.take(limit + 1).read_to_string(&mut text)?;
    if text.len() as u64 > limit {
        return Err(std::io::Error::other(format!(
            "larger than the {limit}-byte limit for this kind of file"
        )));
    }
    Ok(text)
}

/// SHA-256 of `bytes`, as 64 hexadecimal digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest as _, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Where an input came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A file, by the path as given.
    File(PathBuf),
    /// A copy compiled into armbond, by the path it has in the repository.
    Builtin(&'static str),
}

/// An input resolved once: where it came from, its text and the SHA-256 of
/// that text. The parser reads `text`, and the provenance records `sha256`,
/// so the hash is of the bytes actually used (a file is never opened a
/// second time to hash it: a FIFO or `/dev/stdin` is read once).
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// Where it came from.
    pub origin: Origin,
    /// Its text.
    pub text: String,
    /// SHA-256 of the text, hexadecimal.
    pub sha256: String,
}

/// An input file that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("cannot read {path}: {source}")]
pub struct InputError {
    /// The file.
    pub path: PathBuf,
    /// The operating-system error (or the size limit).
    #[source]
    pub source: std::io::Error,
}

impl Source {
    /// The file at `path`, at most `limit` bytes ([`read_limited`]).
    pub fn read(path: &Path, limit: u64) -> Result<Source, InputError> {
        let text = read_limited(path, limit).map_err(|source| InputError {
            path: path.to_owned(),
            source,
        })?;
        Ok(Source::from_text(Origin::File(path.to_owned()), text))
    }

    /// The compiled-in copy of the file `name`.
    pub fn builtin(name: &'static str, text: &str) -> Source {
        Source::from_text(Origin::Builtin(name), text.to_owned())
    }

    /// Text that came from `origin`, with its hash.
    pub fn from_text(origin: Origin, text: String) -> Source {
        Source {
            sha256: sha256_hex(text.as_bytes()),
            origin,
            text,
        }
    }

    /// The input a command reads: `given` if set; else the file `default`
    /// in the working directory if there is one (so editing it changes the
    /// results); else the built-in copy `builtin` of that file.
    pub fn resolve(
        given: Option<&Path>,
        default: &'static str,
        builtin: &str,
        limit: u64,
    ) -> Result<Source, InputError> {
        match given {
            Some(p) => Source::read(p, limit),
            None if Path::new(default).is_file() => Source::read(Path::new(default), limit),
            None => Ok(Source::builtin(default, builtin)),
        }
    }

    /// The path that names this input in messages: the file's, or the
    /// repository path of the built-in copy.
    pub fn path(&self) -> &Path {
        match &self.origin {
            Origin::File(p) => p,
            Origin::Builtin(name) => Path::new(name),
        }
    }

    /// Whether this is a compiled-in copy.
    pub fn is_builtin(&self) -> bool {
        matches!(self.origin, Origin::Builtin(_))
    }

    /// How the provenance names it: the path as given, or `built-in <path>`.
    pub fn label(&self) -> String {
        match &self.origin {
            Origin::File(p) => p.display().to_string(),
            Origin::Builtin(name) => format!("built-in {name}"),
        }
    }
}
