//! Reading input files with a size limit, so a wrong path (`/dev/zero`, a
//! log, a disk image) is refused instead of exhausting memory.

use std::io::Read as _;
use std::path::Path;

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
