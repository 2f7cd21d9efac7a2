//! Request errors and their gRPC status codes.
//!
//! Every check that rejects a request builds an [`ApiError`] whose message says what was wrong
//! and what was expected; [`ApiError::into_status`] maps it to the status code of DESIGN.md:
//! bad tensors and config values → INVALID_ARGUMENT, unknown session → NOT_FOUND, step before
//! reset → FAILED_PRECONDITION, over a limit → RESOURCE_EXHAUSTED.

//!
//! A status message travels as metadata (`grpc-message`), which clients cap (grpcio at 8 or
//! 16 KiB): client strings are checked ([`check_name`]) and shortened ([`echo`]) before they
//! are echoed or logged, and every message is cut at [`MAX_MESSAGE_BYTES`].

use std::borrow::Cow;
use tonic::{Code, Status};

/// Longest client name or id accepted (model, dataset and body names, session ids), in bytes.
pub const MAX_NAME_BYTES: usize = 256;
/// Longest status message sent, in bytes (longer ones are cut, saying their length).
pub const MAX_MESSAGE_BYTES: usize = 2048;

/// `s` cut to at most `max` bytes (at a character boundary), with "… (N bytes)" when cut.
fn shorten(s: &str, max: usize) -> Cow<'_, str> {
    if s.len() <= max {
        return Cow::Borrowed(s);
    }
    let end = (0..=max)
        .rev()
        .find(|&i| s.is_char_boundary(i))
        .unwrap_or(0);
    Cow::Owned(format!("{}… ({} bytes)", &s[..end], s.len()))
}

/// A client string as it may be echoed in a message or a log line: whole up to
/// [`MAX_NAME_BYTES`], else its first bytes and its length.
pub fn echo(s: &str) -> Cow<'_, str> {
    shorten(s, MAX_NAME_BYTES)
}

/// Refuses a client name or id (`field`) over [`MAX_NAME_BYTES`] with INVALID_ARGUMENT.
pub fn check_name(field: &str, value: &str) -> Result<(), ApiError> {
    if value.len() <= MAX_NAME_BYTES {
        return Ok(());
    }
    Err(ApiError::invalid(format!(
        "{field} is {} bytes long, over the limit of {MAX_NAME_BYTES} bytes: \"{}\"",
        value.len(),
        shorten(value, 32)
    )))
}

/// An error as the client will see it: a gRPC status code and a message that says what was
/// wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ApiError {
    /// The gRPC status code.
    pub code: Code,
    /// What was wrong (at most [`MAX_MESSAGE_BYTES`]).
    pub message: String,
}

impl ApiError {
    /// An error of `code`; the message is cut at [`MAX_MESSAGE_BYTES`].
    pub fn new(code: Code, message: impl Into<String>) -> Self {
        let message = message.into();
        let message = match shorten(&message, MAX_MESSAGE_BYTES) {
            Cow::Borrowed(_) => message,
            Cow::Owned(cut) => cut,
        };
        ApiError { code, message }
    }

    /// `INVALID_ARGUMENT`: a malformed request (wrong shape, bad value).
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(Code::InvalidArgument, message)
    }

    /// `NOT_FOUND`: an unknown session, dataset or name.
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(Code::NotFound, message)
    }

    /// `FAILED_PRECONDITION`: a request the session's state does not allow yet (step before
    /// reset).
    pub fn precondition(message: impl Into<String>) -> Self {
        Self::new(Code::FailedPrecondition, message)
    }

    /// `RESOURCE_EXHAUSTED`: over a limit (sessions, envs, message size).
    pub fn exhausted(message: impl Into<String>) -> Self {
        Self::new(Code::ResourceExhausted, message)
    }

    /// `INTERNAL`: the server failed, not the request (a physics task that did not finish, a
    /// session it could not build).
    pub fn internal(message: impl Into<String>) -> Self {
        Self::new(Code::Internal, message)
    }

    /// `UNAVAILABLE`: the server cannot serve it now (shutting down).
    pub fn unavailable(message: impl Into<String>) -> Self {
        Self::new(Code::Unavailable, message)
    }

    /// The `tonic::Status` sent on the wire.
    pub fn into_status(self) -> Status {
        Status::new(self.code, self.message)
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}: {}", self.code, self.message)
    }
}

impl std::error::Error for ApiError {}

impl From<ApiError> for Status {
    fn from(e: ApiError) -> Status {
        e.into_status()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_strings_are_cut_at_a_character_boundary_with_their_length() {
        assert_eq!(echo("walk"), "walk");
        let s = "é".repeat(200); // 400 bytes, 2 per character
        let e = echo(&s);
        assert_eq!(e, format!("{}… (400 bytes)", "é".repeat(128)));
        let e = check_name("model", &"x".repeat(1 << 20)).unwrap_err();
        assert_eq!(e.code, Code::InvalidArgument);
        assert_eq!(
            e.message,
            format!(
                "model is 1048576 bytes long, over the limit of 256 bytes: \"{}… (1048576 \
                 bytes)\"",
                "x".repeat(32)
            )
        );
        assert!(check_name("model", &"x".repeat(256)).is_ok());
    }

    #[test]
    fn messages_are_cut() {
        let e = ApiError::invalid("y".repeat(10_000));
        assert!(
            e.message.len() < MAX_MESSAGE_BYTES + 32,
            "{}",
            e.message.len()
        );
        assert!(e.message.ends_with("… (10000 bytes)"), "{}", e.message);
    }
}
