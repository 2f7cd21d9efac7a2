//! The loader's error: where (file, line, element, attribute) and what.

use std::fmt;

/// An MJCF loading error. Displayed as `file:line: <element> attribute 'a': message`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MjcfError {
    /// The MJCF file (as given to the loader).
    pub file: String,
    /// 1-based line of the element (0 when the error is not at one element).
    pub line: u32,
    /// The element's tag name.
    pub element: String,
    /// The offending attribute, if the error is about one.
    pub attribute: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for MjcfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: <{}>", self.file, self.line, self.element)?;
        if let Some(a) = &self.attribute {
            write!(f, " attribute '{a}'")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for MjcfError {}
