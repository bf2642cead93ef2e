//! Names from input files are data, never paths. A joint, link, motion,
//! element or case name comes from a file a stranger wrote; where one
//! becomes part of a file name it goes through [`file_component`], which
//! gives a single path component that cannot leave its directory (no
//! separator, no `.` or `..`, no control character, bounded length), stays
//! readable, and never maps two different names to one component.
//! [`FileNames`] hands out such components unique within one directory.

use std::collections::HashSet;

/// Longest component [`file_component`] returns, bytes, before any
/// extension: far below the 255 bytes of common file systems, so a name and
/// its extension and a staging prefix always fit.
pub const MAX_COMPONENT_BYTES: usize = 96;

/// Hexadecimal digits of the SHA-256 of the original name appended to a
/// name that had to be changed, so two changed names stay apart.
const HASH_DIGITS: usize = 10;

/// Whether `c` may stand in a file name as it is: ASCII letters, digits,
/// `_`, `-`, `.` and `+`.
fn is_plain(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '+')
}

/// Whether `name` is already a safe component: non-empty, plain characters
/// only, not starting with `.` (no `.`, `..` or hidden file), at most
/// [`MAX_COMPONENT_BYTES`].
pub fn is_safe_component(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_COMPONENT_BYTES
        && !name.starts_with('.')
        && name.chars().all(is_plain)
}

/// A single, safe file-name component for `name`: `name` itself when
/// [`is_safe_component`] holds; otherwise every character that is not plain
/// becomes `_`, a leading `.` becomes `_`, the result is cut to leave room,
/// and `-` plus the first 10 hexadecimal digits of the
/// SHA-256 of the original is appended. `x/../../evil` becomes
/// `x_.._.._evil-<hash>`: readable, one component, and distinct from the
/// component of any other changed name. Cost: linear in the name.
pub fn file_component(name: &str) -> String {
    if is_safe_component(name) {
        return name.to_owned();
    }
    let hash = crate::input::sha256_hex(name.as_bytes());
    let room = MAX_COMPONENT_BYTES - HASH_DIGITS - 1;
    let mut out = String::with_capacity(MAX_COMPONENT_BYTES);
    for c in name.chars() {
        if out.len() >= room {
            break;
        }
        out.push(if is_plain(c) { c } else { '_' });
    }
    if out.starts_with('.') {
        out.replace_range(0..1, "_");
    }
    out.push('-');
    out.push_str(&hash[..HASH_DIGITS]);
    out
}

/// A file name `<component>.<ext>` for `name` ([`file_component`]); `ext`
/// is the program's own (`rrd`, `png`, `csv`).
pub fn file_name(name: &str, ext: &str) -> String {
    format!("{}.{ext}", file_component(name))
}

/// Components handed out for one directory, each unique: a second name that
/// maps to a component already given (possible only when a safe name
/// spells another's changed form) gets `-2`, `-3`, ... appended. Lookups
/// are hashed: n names cost O(n).
#[derive(Debug, Default)]
pub struct FileNames {
    taken: HashSet<String>,
}

impl FileNames {
    /// No name given yet.
    pub fn new() -> FileNames {
        FileNames::default()
    }

    /// A file name `<component>.<ext>` for `name`, unique among those this
    /// set has handed out.
    pub fn file_name(&mut self, name: &str, ext: &str) -> String {
        let base = file_component(name);
        let mut candidate = format!("{base}.{ext}");
        let mut k = 2;
        while !self.taken.insert(candidate.clone()) {
            candidate = format!("{base}-{k}.{ext}");
            k += 1;
        }
        candidate
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Component, Path};

    fn one_normal_component(s: &str) -> bool {
        let mut c = Path::new(s).components();
        matches!(c.next(), Some(Component::Normal(_))) && c.next().is_none()
    }

    #[test]
    fn safe_names_are_kept_as_they_are() {
        for n in [
            "shoulder_pan_joint",
            "harvest-both-closed-matched",
            "a.b",
            "j+1",
        ] {
            assert_eq!(file_component(n), n);
        }
    }

    #[test]
    fn hostile_names_become_one_component_inside_the_directory() {
        for n in [
            "x/../../../../../outside/evil",
            "..",
            ".",
            "",
            "/etc/passwd",
            "a\nb",
            "a\\b",
            "C:evil",
            ".hidden",
            "\u{0}",
            "名前",
            &"a".repeat(10_000),
        ] {
            let c = file_component(n);
            assert!(one_normal_component(&c), "{n:?} -> {c:?}");
            assert!(is_safe_component(&c), "{n:?} -> {c:?}");
            assert!(c.len() <= MAX_COMPONENT_BYTES, "{n:?} -> {} bytes", c.len());
        }
        assert!(file_component("x/../evil").starts_with("x_.._evil-"));
    }

    #[test]
    fn two_changed_names_never_share_a_component() {
        // Same transliteration, different originals.
        assert_ne!(file_component("a/b"), file_component("a\\b"));
        assert_ne!(file_component("a/b"), file_component("a_b"));
        let long = "x".repeat(200);
        assert_ne!(file_component(&long), file_component(&format!("{long}y")));
    }

    #[test]
    fn a_set_of_file_names_never_hands_out_one_twice() {
        let mut names = FileNames::new();
        let spoof = file_component("a/b");
        let first = names.file_name("a/b", "rrd");
        let second = names.file_name(&spoof, "rrd");
        let third = names.file_name(&spoof, "rrd");
        assert_eq!(first, format!("{spoof}.rrd"));
        assert_eq!(second, format!("{spoof}-2.rrd"));
        assert_eq!(third, format!("{spoof}-3.rrd"));
        assert_eq!(names.file_name("a/b", "png"), format!("{spoof}.png"));
    }
}
