//! The XML layer of the loader: an element tree that remembers file and line of every element,
//! with `<include>` expanded in place.

use super::error::MjcfError;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// Maximum include depth; a deeper chain is almost certainly a cycle.
const MAX_INCLUDE_DEPTH: usize = 16;

/// Largest model file or included file read (bytes). Humanoid models are tens of kB; the
/// limit stops a runaway read (`<include file="/dev/zero"/>` is refused before reading, as
/// every file that is not a regular file is).
pub const MAX_FILE_BYTES: u64 = 16 << 20;

/// Most bytes read for one model, the main file and all its includes together (a file may be
/// included many times).
pub const MAX_TOTAL_BYTES: u64 = 64 << 20;

/// Deepest element nesting accepted, counted across includes (`<mujoco>` is depth 1). Real
/// models nest bodies a few tens deep; the tree is built recursively, and 8,000 nested bodies
/// overflowed the stack before this limit.
pub const MAX_ELEMENT_DEPTH: usize = 128;

/// Reads a whole file of at most `max` bytes that must be a regular file (not a device, pipe or
/// directory), checked before reading; the error says what was wrong.
pub fn read_bounded(path: &Path, max: u64) -> Result<String, String> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > max {
        return Err(format!(
            "{} bytes, more than the limit of {max}",
            meta.len()
        ));
    }
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| e.to_string())?;
    if bytes.len() as u64 > max {
        return Err(format!("more than the limit of {max} bytes"));
    }
    String::from_utf8(bytes).map_err(|e| format!("not UTF-8 text ({e})"))
}

/// One XML element with its source position.
#[derive(Clone, Debug)]
pub struct Element {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub children: Vec<Element>,
    pub file: Rc<str>,
    pub line: u32,
}

impl Element {
    pub fn attr(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// An error located at this element.
    pub fn error(&self, attribute: Option<&str>, message: impl Into<String>) -> MjcfError {
        MjcfError {
            file: self.file.to_string(),
            line: self.line,
            element: self.name.clone(),
            attribute: attribute.map(str::to_string),
            message: message.into(),
        }
    }

    /// Fails on the first attribute not in `allowed`.
    pub fn check_attrs(&self, allowed: &[&str]) -> Result<(), MjcfError> {
        for (k, _) in &self.attrs {
            if !allowed.contains(&k.as_str()) {
                return Err(self.error(Some(k), format!("unknown or unsupported attribute '{k}'")));
            }
        }
        Ok(())
    }
}

/// Parses `text` (named `file` in messages) into an element tree; includes are resolved
/// relative to `dir`.
pub fn parse_document(text: &str, file: &str, dir: Option<&Path>) -> Result<Element, MjcfError> {
    let mut p = Parser {
        bytes_read: text.len() as u64,
    };
    p.parse(text, file, dir, 0, 0)
}

/// The state of one document's parse: bytes read so far, for [`MAX_TOTAL_BYTES`].
struct Parser {
    bytes_read: u64,
}

impl Parser {
    /// `text` as an element tree whose top element is at nesting `depth` (0 for the main file;
    /// an included file's `<mujoco>` stands at its `<include>`'s depth).
    fn parse(
        &mut self,
        text: &str,
        file: &str,
        dir: Option<&Path>,
        include_depth: usize,
        depth: usize,
    ) -> Result<Element, MjcfError> {
        check_depth(text, file, depth)?;
        let doc = roxmltree::Document::parse(text).map_err(|e| {
            let pos = e.pos();
            MjcfError {
                file: file.to_string(),
                line: pos.row,
                element: "xml".into(),
                attribute: None,
                message: format!("malformed XML: {e}"),
            }
        })?;
        let file_rc: Rc<str> = Rc::from(file);
        let root = doc.root_element();
        self.convert(&doc, root, &file_rc, dir, include_depth, depth)
    }

    fn convert(
        &mut self,
        doc: &roxmltree::Document,
        node: roxmltree::Node,
        file: &Rc<str>,
        dir: Option<&Path>,
        include_depth: usize,
        depth: usize,
    ) -> Result<Element, MjcfError> {
        let line = doc.text_pos_at(node.range().start).row;
        let mut element = Element {
            name: node.tag_name().name().to_string(),
            attrs: node
                .attributes()
                .map(|a| (a.name().to_string(), a.value().to_string()))
                .collect(),
            children: Vec::new(),
            file: file.clone(),
            line,
        };
        for child in node.children().filter(|n| n.is_element()) {
            if child.tag_name().name() == "include" {
                let inc = self.convert(doc, child, file, dir, include_depth, depth + 1)?;
                inc.check_attrs(&["file"])?;
                let rel = inc
                    .attr("file")
                    .ok_or_else(|| inc.error(Some("file"), "missing required attribute 'file'"))?;
                if include_depth + 1 > MAX_INCLUDE_DEPTH {
                    return Err(inc.error(
                        Some("file"),
                        format!("includes nested deeper than {MAX_INCLUDE_DEPTH} (a cycle?)"),
                    ));
                }
                let path: PathBuf = match dir {
                    Some(d) => d.join(rel),
                    None => PathBuf::from(rel),
                };
                let budget = MAX_TOTAL_BYTES - self.bytes_read.min(MAX_TOTAL_BYTES);
                let text = read_bounded(&path, MAX_FILE_BYTES.min(budget)).map_err(|e| {
                    let total = if budget < MAX_FILE_BYTES {
                        format!(" ({MAX_TOTAL_BYTES} bytes in all for one model)")
                    } else {
                        String::new()
                    };
                    inc.error(
                        Some("file"),
                        format!("cannot read included file '{}': {e}{total}", path.display()),
                    )
                })?;
                self.bytes_read += text.len() as u64;
                let sub_dir = path.parent().map(Path::to_path_buf);
                let included = self.parse(
                    &text,
                    &path.display().to_string(),
                    sub_dir.as_deref(),
                    include_depth + 1,
                    depth,
                )?;
                if included.name != "mujoco" {
                    return Err(included.error(
                        None,
                        "an included file must have <mujoco> as its top element",
                    ));
                }
                element.children.extend(included.children);
            } else {
                let c = self.convert(doc, child, file, dir, include_depth, depth + 1)?;
                element.children.push(c);
            }
        }
        Ok(element)
    }
}

/// Fails, naming the line of the first element too deep, when elements nest deeper than
/// [`MAX_ELEMENT_DEPTH`] (counting from `depth`, the nesting of the element the text's top
/// element stands in for). A scan of the text, iterative and linear, before the XML parser
/// sees it: roxmltree descends recursively and overflows the stack at some thousands of levels.
/// Comments, CDATA, processing instructions, declarations and quoted attribute values are
/// skipped; malformed markup is left to the parser to report.
fn check_depth(text: &str, file: &str, depth: usize) -> Result<(), MjcfError> {
    let b = text.as_bytes();
    let skip_to = |from: usize, end: &[u8]| -> usize {
        b[from..]
            .windows(end.len())
            .position(|w| w == end)
            .map_or(b.len(), |p| from + p + end.len())
    };
    let mut d = depth;
    let mut i = 0;
    while let Some(p) = b[i..].iter().position(|&c| c == b'<') {
        let at = i + p;
        let rest = &b[at..];
        if rest.starts_with(b"<!--") {
            i = skip_to(at + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = skip_to(at + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = skip_to(at + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            // A declaration (DOCTYPE), possibly with an internal subset in brackets.
            let close = rest
                .iter()
                .position(|&c| c == b'>')
                .map_or(b.len(), |q| at + q);
            i = match rest.iter().position(|&c| c == b'[') {
                Some(q) if at + q < close => skip_to(at + q, b"]"),
                _ => close,
            };
        } else if rest.starts_with(b"</") {
            d = d.saturating_sub(1);
            i = at + 2;
        } else {
            // A start tag: to its `>` outside quoted attribute values.
            let mut j = at + 1;
            let mut quote = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (None, b'"' | b'\'') => quote = Some(b[j]),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if j >= b.len() || b[j - 1] != b'/' {
                d += 1;
                if d > MAX_ELEMENT_DEPTH {
                    let name_end = rest[1..]
                        .iter()
                        .position(|c| c.is_ascii_whitespace() || b"/>".contains(c))
                        .map_or(rest.len(), |q| q + 1);
                    return Err(MjcfError {
                        file: file.to_string(),
                        line: 1 + b[..at].iter().filter(|&&c| c == b'\n').count() as u32,
                        element: String::from_utf8_lossy(&rest[1..name_end]).into_owned(),
                        attribute: None,
                        message: format!("elements nest deeper than {MAX_ELEMENT_DEPTH}"),
                    });
                }
            }
            i = j;
        }
        if i >= b.len() {
            break;
        }
    }
    Ok(())
}
