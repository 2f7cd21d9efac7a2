//! Shared paths for the integration tests (included with `mod common_models;`).
#![allow(dead_code)]

use std::path::PathBuf;

/// The project's default humanoid.
pub fn default_humanoid() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml")
}
