//! The XML layer of the loader: an element tree that remembers file and line of every element,
//! with `<include>` expanded in place.

use super::error::MjcfError;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// Maximum include depth; a deeper chain is almost certainly a cycle.
const MAX_INCLUDE_DEPTH: usize = 16;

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
    parse_with_depth(text, file, dir, 0)
}

fn parse_with_depth(
    text: &str,
    file: &str,
    dir: Option<&Path>,
    depth: usize,
) -> Result<Element, MjcfError> {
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
    convert(&doc, root, &file_rc, dir, depth)
}

fn convert(
    doc: &roxmltree::Document,
    node: roxmltree::Node,
    file: &Rc<str>,
    dir: Option<&Path>,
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
            let inc = convert(doc, child, file, dir, depth)?;
            inc.check_attrs(&["file"])?;
            let rel = inc
                .attr("file")
                .ok_or_else(|| inc.error(Some("file"), "missing required attribute 'file'"))?;
            if depth + 1 > MAX_INCLUDE_DEPTH {
                return Err(inc.error(
                    Some("file"),
                    format!("includes nested deeper than {MAX_INCLUDE_DEPTH} (a cycle?)"),
                ));
            }
            let path: PathBuf = match dir {
                Some(d) => d.join(rel),
                None => PathBuf::from(rel),
            };
            let text = std::fs::read_to_string(&path).map_err(|e| {
                inc.error(
                    Some("file"),
                    format!("cannot read included file '{}': {e}", path.display()),
                )
            })?;
            let sub_dir = path.parent().map(Path::to_path_buf);
            let included = parse_with_depth(
                &text,
                &path.display().to_string(),
                sub_dir.as_deref(),
                depth + 1,
            )?;
            if included.name != "mujoco" {
                return Err(included.error(
                    None,
                    "an included file must have <mujoco> as its top element",
                ));
            }
            element.children.extend(included.children);
        } else {
            element
                .children
                .push(convert(doc, child, file, dir, depth)?);
        }
    }
    Ok(element)
}
