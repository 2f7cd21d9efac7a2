//! The one error type of all readers: which file, where in it, and what was wrong.

use std::fmt;

/// Where in a file a [`ReadError`] was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of a text file (BVH, ASF, AMC, DeepMimic JSON, .gltf JSON).
    Line(usize),
    /// 1-based line and column of a text file.
    LineColumn(usize, usize),
    /// 0-based byte offset into a binary file (.glb).
    Byte(u64),
    /// A glTF JSON path such as `animations[0].samplers[2]` (glTF validation errors).
    Item(String),
    /// The file as a whole (it could not be read, or it ends before a required part).
    File,
}

/// A reader failure: `file:location: message`, e.g.
/// `01_01.bvh:142: expected 96 channel values, found 95`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ReadError {
    /// The file name (the path as given to `load`, or the name given to `parse`).
    pub file: String,
    /// Where in the file.
    pub location: Location,
    /// What was wrong.
    pub message: String,
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.location {
            Location::Line(l) => write!(f, "{}:{}: {}", self.file, l, self.message),
            Location::LineColumn(l, c) => write!(f, "{}:{}:{}: {}", self.file, l, c, self.message),
            Location::Byte(b) => write!(f, "{}: byte {}: {}", self.file, b, self.message),
            Location::Item(p) => write!(f, "{}: {}: {}", self.file, p, self.message),
            Location::File => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl ReadError {
    /// An error at a 1-based line.
    pub fn at_line(file: &str, line: usize, message: impl Into<String>) -> Self {
        Self::new(file, Location::Line(line), message)
    }

    /// An error at a 0-based byte offset.
    pub fn at_byte(file: &str, offset: u64, message: impl Into<String>) -> Self {
        Self::new(file, Location::Byte(offset), message)
    }

    /// An error about the whole file.
    pub fn in_file(file: &str, message: impl Into<String>) -> Self {
        Self::new(file, Location::File, message)
    }

    /// An error at any location.
    pub fn new(file: &str, location: Location, message: impl Into<String>) -> Self {
        ReadError {
            file: file.to_string(),
            location,
            message: message.into(),
        }
    }

    /// The 1-based line, if the location has one.
    pub fn line(&self) -> Option<usize> {
        match self.location {
            Location::Line(l) | Location::LineColumn(l, _) => Some(l),
            _ => None,
        }
    }

    /// The byte offset, if the location is one.
    pub fn byte_offset(&self) -> Option<u64> {
        match self.location {
            Location::Byte(b) => Some(b),
            _ => None,
        }
    }
}

/// Largest mocap file a reader reads (bytes), glTF external buffers included: the real files
/// are at most a few MB. The limit, and the refusal of anything that is not a regular file
/// (`/dev/zero`, a pipe), bound what a path can make a reader read.
pub const MAX_FILE_BYTES: u64 = 256 << 20;

/// Reads a whole regular file of at most `max` bytes (checked before reading, and again while
/// reading, for a file that grows); a file that is not regular or is too large is an
/// `InvalidInput` error that says so.
pub(crate) fn read_bounded(path: &std::path::Path, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    let refuse = |msg: String| Error::new(ErrorKind::InvalidInput, msg);
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(refuse("not a regular file".into()));
    }
    if meta.len() > max {
        let n = meta.len();
        return Err(refuse(format!("{n} bytes, more than the limit of {max}")));
    }
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(refuse(format!("more than the limit of {max} bytes")));
    }
    Ok(bytes)
}

/// Reads a whole file ([`read_bounded`] to [`MAX_FILE_BYTES`]), mapping failures to a
/// [`ReadError`] about that file.
pub(crate) fn read_file(path: &std::path::Path) -> Result<Vec<u8>, ReadError> {
    read_bounded(path, MAX_FILE_BYTES)
        .map_err(|e| ReadError::in_file(&path.display().to_string(), format!("cannot read: {e}")))
}

/// Reads a whole file as UTF-8 text (see [`read_file`]).
pub(crate) fn read_text(path: &std::path::Path) -> Result<String, ReadError> {
    let bytes = read_file(path)?;
    let name = path.display().to_string();
    String::from_utf8(bytes).map_err(|e| text_error(&name, e.as_bytes(), e.utf8_error()))
}

/// Error for bytes that are not UTF-8: reports the line of the first bad byte.
pub(crate) fn text_error(file: &str, bytes: &[u8], e: std::str::Utf8Error) -> ReadError {
    let at = e.valid_up_to();
    let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
    ReadError::at_line(file, line, format!("not UTF-8 text (byte {at})"))
}
