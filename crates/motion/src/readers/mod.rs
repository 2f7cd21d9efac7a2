//! Mocap readers. Each turns one file format into the common [`SourceClip`](crate::skeleton)
//! representation (source axes, metres, radians) and has a `load(path, options)` and a
//! `parse(text_or_bytes, file_name, options)`.
//!
//! All readers report malformed input as a [`ReadError`] naming the file and the line (text
//! formats) or byte offset (binary glTF); none of them panics on any input.

pub mod asf_amc;
pub mod bvh;
pub mod deepmimic;
mod error;
pub mod gltf;
mod text;

pub(crate) use error::read_bounded;
pub use error::{Location, ReadError, MAX_FILE_BYTES};
pub use text::Axis;

/// A frame rate computed as `1 / frame_time`, snapped to the nearest integer when within 1e-4
/// relative (`1 / .0083333 s` → 120 Hz), otherwise unchanged.
pub(crate) fn snap_rate(fps: f64) -> f64 {
    let r = fps.round();
    if r > 0.0 && (fps - r).abs() <= 1e-4 * fps {
        r
    } else {
        fps
    }
}
