//! The loader's error: where (file, line, element, attribute) and what.

use std::fmt;

/// An MJCF loading error. Displayed as `file:line: <element> attribute 'a': message`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MjcfError {
    pub file: String,
    pub line: u32,
    pub element: String,
    pub attribute: Option<String>,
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
