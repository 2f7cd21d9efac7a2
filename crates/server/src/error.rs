//! Request errors and their gRPC status codes.
//!
//! Every check that rejects a request builds an [`ApiError`] whose message says what was wrong
//! and what was expected; [`ApiError::into_status`] maps it to the status code of DESIGN.md:
//! bad tensors and config values → INVALID_ARGUMENT, unknown session → NOT_FOUND, step before
//! reset → FAILED_PRECONDITION, over a limit → RESOURCE_EXHAUSTED.

use tonic::{Code, Status};

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ApiError {
    pub code: Code,
    pub message: String,
}

impl ApiError {
    pub fn invalid(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::InvalidArgument,
            message: message.into(),
        }
    }

    pub fn not_found(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::NotFound,
            message: message.into(),
        }
    }

    pub fn precondition(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::FailedPrecondition,
            message: message.into(),
        }
    }

    pub fn exhausted(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::ResourceExhausted,
            message: message.into(),
        }
    }

    pub fn internal(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::Internal,
            message: message.into(),
        }
    }

    pub fn unavailable(message: impl Into<String>) -> Self {
        ApiError {
            code: Code::Unavailable,
            message: message.into(),
        }
    }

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
