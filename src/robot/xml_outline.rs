//! A first, flat look at a URDF's XML before the recursive parser sees it:
//! its root element and its nesting depth, by one pass over the bytes that
//! keeps no stack (`O(n)` time, `O(1)` memory). The serde parser behind
//! urdf-rs recurses once per nested element, so a file nested tens of
//! thousands deep overflowed the stack; it is refused here, as is a file
//! whose root is not `<robot>` (an MJCF file given to `--urdf`, say), with a
//! message that says what it is. It also finds the self-closing `<texture/>`
//! elements without a filename that some exporters write into materials
//! (visual only; urdf-rs refuses them for the missing field), so the reader
//! can blank them out.
//!
//! The scan understands comments, processing instructions, CDATA sections,
//! declarations (`<!DOCTYPE ...>`) and quoted attribute values; on text that
//! is not well-formed it stops and leaves the verdict to the parser.

/// The deepest element nesting accepted. A URDF needs five levels
/// (`robot/link/visual/geometry/mesh`); xacro output and vendor extensions
/// (`gazebo`, `transmission`) add a few. 64 leaves room for any of them and
/// keeps the recursive parser far from the stack's end.
pub const MAX_XML_DEPTH: usize = 64;

/// What the scan saw.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outline {
    /// The root element's name (`None` when the text has no element).
    pub root: Option<String>,
    /// The deepest nesting met (the root is depth 1), up to the first
    /// element deeper than [`MAX_XML_DEPTH`].
    pub depth: usize,
    /// The line of the first element deeper than [`MAX_XML_DEPTH`].
    pub too_deep_at: Option<usize>,
    /// Byte ranges of self-closing `<texture>` elements without a
    /// `filename` (a material's, visual only, written by some exporters as
    /// `<texture />`), which urdf-rs refuses for the missing field.
    pub bare_textures: Vec<std::ops::Range<usize>>,
}

/// Scans `text`.
pub fn outline(text: &str) -> Outline {
    let b = text.as_bytes();
    let find = |from: usize, pat: &[u8]| -> Option<usize> {
        b.get(from..)?
            .windows(pat.len())
            .position(|w| w == pat)
            .map(|p| from + p)
    };
    let mut out = Outline {
        root: None,
        depth: 0,
        too_deep_at: None,
        bare_textures: Vec::new(),
    };
    let (mut i, mut depth) = (0usize, 0usize);
    while let Some(lt) = b.get(i..).and_then(|r| r.iter().position(|&c| c == b'<')) {
        i += lt;
        let rest = &b[i..];
        let skip_to = |open: usize, close: &[u8]| find(i + open, close).map(|e| e + close.len());
        let next = if rest.starts_with(b"<!--") {
            skip_to(4, b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            skip_to(9, b"]]>")
        } else if rest.starts_with(b"<?") {
            skip_to(2, b"?>")
        } else if rest.starts_with(b"<!") {
            skip_to(2, b">")
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            skip_to(2, b">")
        } else {
            // An element: its name, then its attributes up to `>` or `/>`,
            // quoted values skipped (they may hold `>`).
            let name_len = rest[1..]
                .iter()
                .position(|c| c.is_ascii_whitespace() || matches!(c, b'>' | b'/'))
                .unwrap_or(rest.len() - 1);
            let mut k = 1 + name_len;
            let mut quote = None;
            let mut closed = None;
            while k < rest.len() {
                let c = rest[k];
                match quote {
                    Some(q) if c == q => quote = None,
                    Some(_) => {}
                    None if c == b'"' || c == b'\'' => quote = Some(c),
                    None if c == b'>' => {
                        closed = Some(rest[k - 1] == b'/');
                        break;
                    }
                    None => {}
                }
                k += 1;
            }
            let Some(self_closing) = closed else { break };
            let name = &rest[1..1 + name_len];
            if out.root.is_none() {
                out.root = Some(String::from_utf8_lossy(name).into_owned());
            }
            if self_closing
                && name == b"texture"
                && find_in(&rest[1 + name_len..k], b"filename").is_none()
            {
                out.bare_textures.push(i..i + k + 1);
            }
            if !self_closing {
                depth += 1;
                out.depth = out.depth.max(depth);
                if depth > MAX_XML_DEPTH {
                    out.too_deep_at = Some(1 + b[..i].iter().filter(|&&c| c == b'\n').count());
                    return out;
                }
            }
            Some(i + k + 1)
        };
        match next {
            Some(n) => i = n,
            None => break,
        }
    }
    out
}

fn find_in(hay: &[u8], pat: &[u8]) -> Option<usize> {
    hay.windows(pat.len()).position(|w| w == pat)
}

/// `text` without the ranges `cut` (sorted, disjoint, on character
/// boundaries): each replaced by spaces and the newlines it held, so lines
/// and byte columns stay where they were for the parser's messages. O(n).
pub fn without(text: &str, cut: &[std::ops::Range<usize>]) -> String {
    let mut out = String::with_capacity(text.len());
    let mut at = 0;
    for r in cut {
        out.push_str(&text[at..r.start]);
        for c in text[r.clone()].chars() {
            match c {
                '\n' => out.push('\n'),
                c => out.extend(std::iter::repeat_n(' ', c.len_utf8())),
            }
        }
        at = r.end;
    }
    out.push_str(&text[at..]);
    out
}

/// Why `text` cannot be a URDF for the recursive parser, if it cannot.
pub fn refuse(text: &str) -> Option<String> {
    refusal(&outline(text))
}

/// Why a text of outline `o` cannot be a URDF, if it cannot.
pub fn refusal(o: &Outline) -> Option<String> {
    if let Some(line) = o.too_deep_at {
        return Some(format!(
            "line {line}: elements nested deeper than {MAX_XML_DEPTH} levels (a URDF needs about 5): not read"
        ));
    }
    match o.root.as_deref() {
        None | Some("robot") => None,
        Some("mujoco") => Some(
            "the root element is <mujoco>: this is an MJCF file, not a URDF (armbond reads robots as URDF, and writes the MJCF itself)".into(),
        ),
        Some(other) => Some(format!(
            "the root element is <{other}>, where a URDF's is <robot>"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_and_root_through_comments_declarations_and_quotes() {
        let text = r#"<?xml version="1.0"?>
<!-- <not><an><element> -->
<!DOCTYPE robot>
<robot name="a>b"><link name="l"><visual><geometry><box size="1 1 1"/></geometry></visual></link>
<![CDATA[ <x><y><z> ]]></robot>"#;
        let o = outline(text);
        assert_eq!(o.root.as_deref(), Some("robot"));
        assert_eq!(o.depth, 4);
        assert_eq!(o.too_deep_at, None);
        assert_eq!(refuse(text), None);
    }

    #[test]
    fn the_limit_is_at_its_value() {
        let nest = |n: usize| {
            format!(
                "<robot>{}{}</robot>",
                "<a>".repeat(n - 1),
                "</a>".repeat(n - 1)
            )
        };
        assert_eq!(outline(&nest(MAX_XML_DEPTH)).too_deep_at, None);
        assert_eq!(outline(&nest(MAX_XML_DEPTH)).depth, MAX_XML_DEPTH);
        assert_eq!(outline(&nest(MAX_XML_DEPTH + 1)).too_deep_at, Some(1));
    }

    #[test]
    fn an_mjcf_file_and_a_stranger_root_are_named() {
        let m = refuse("<?xml version='1.0'?>\n<mujoco model='m'><worldbody/></mujoco>").unwrap();
        assert!(m.contains("MJCF"), "{m}");
        let s = refuse("<sdf version='1.6'/>").unwrap();
        assert!(s.contains("<sdf>"), "{s}");
    }

    #[test]
    fn bare_textures_are_found_and_cut_keeping_lines() {
        let text = "<robot>\n<material name=\"m\"><texture />\n<texture\n/></material>\n<material name=\"n\"><texture filename=\"a.png\"/></material></robot>";
        let o = outline(text);
        assert_eq!(o.bare_textures.len(), 2);
        let cut = without(text, &o.bare_textures);
        assert_eq!(cut.len(), text.len());
        assert_eq!(cut.lines().count(), text.lines().count());
        assert!(!cut.contains("<texture />") && cut.contains("<texture filename"));
        assert!(outline(&cut).bare_textures.is_empty());
    }

    #[test]
    fn text_that_is_not_well_formed_is_left_to_the_parser() {
        assert_eq!(refuse("<robot name='x'><link name="), None);
        assert_eq!(refuse(""), None);
        assert_eq!(refuse("<!-- unterminated"), None);
    }
}
