//! ASF/AMC (Acclaim skeleton + motion, CMU's native mocap format) reader.
//!
//! # Semantics (Acclaim ASF 1.10, as CMU's mocap player and `amc_parser` use it)
//!
//! * `:units length L`: file lengths are in units of `1/L` inch, so metres per unit are
//!   `0.0254 / L` (CMU: `L = 0.45`, 0.056444 m). `angle deg|rad` applies to `axis`,
//!   `orientation`, `limits` and to the AMC values, unless the AMC says `:DEGREES` or
//!   `:RADIANS`.
//! * A bone's `direction` (unit vector) is in the **global** frame of the rest pose; the bone
//!   runs from its parent bone's end to `direction × length` further on.
//! * A bone's `axis ax ay az ORDER` gives its local frame `C` in global rest coordinates:
//!   Euler rotations about fixed global axes applied in `ORDER`, so `XYZ` means
//!   `C = Rz(az)·Ry(ay)·Rx(ax)`.
//! * The AMC values of a bone are its `dof` angles, applied about the axes of `C` in the listed
//!   order (fixed axes): `dof rx ry rz` gives `M = Rz·Ry·Rx`. The bone's rotation relative to its
//!   parent, in world-aligned rest frames, is `L = C·M·C⁻¹`.
//! * The root's AMC values follow `order` (e.g. `TX TY TZ RX RY RZ`); its rotations are applied
//!   about fixed axes in that order, and `position` / `orientation` (with `axis` as the order)
//!   are the root's preset offset: root translation = `position + (TX, TY, TZ)`, root rotation
//!   = `C_root·M_root·C_root⁻¹` with `C_root` from `orientation`. (BodyBuilder writes zeros.)
//!
//! # Output skeleton
//!
//! Joint 0 is `root`; every bone becomes the joint at its **start** (where it rotates), named
//! after the bone, in depth-first order of the `:hierarchy`. A joint's offset is its parent
//! bone's `direction × length` (zero for children of the root); a bone without children gets
//! its own vector as end site. All joint frames are world-aligned at rest (rest rotation
//! identity), lengths in metres, Y up. AMC has no frame rate: [`AsfAmcOptions::fps`] (120 Hz by
//! default, CMU's rate).

mod amc;
mod asf;

/// Largest magnitude accepted for any ASF or AMC number (lengths in file units, angles,
/// translations): 1e5, about 5.6 km in CMU units or 280 turns in degrees. Beyond it a number
/// is corrupt; the error names the line.
pub const MAX_VALUE: f64 = 1e5;

pub use amc::parse_amc;
pub use asf::{parse_asf, AsfBone, AsfRoot, AsfSkeleton, RootDof};

use super::error::{read_text, ReadError};
use crate::skeleton::SourceClip;
use std::path::Path;

/// Options of the ASF/AMC reader.
#[derive(Debug, Clone, PartialEq)]
pub struct AsfAmcOptions {
    /// Metres per file length unit; `None` (default) derives it from `:units length L` as
    /// `0.0254 / L` (0.0254 when the ASF has no `length`).
    pub scale: Option<f64>,
    /// Frame rate of the AMC, frames per second (default 120, CMU's rate).
    pub fps: f64,
}

impl Default for AsfAmcOptions {
    fn default() -> Self {
        AsfAmcOptions {
            scale: None,
            fps: 120.0,
        }
    }
}

/// An ASF/AMC pair read into the common representation.
#[derive(Debug, Clone, PartialEq)]
pub struct AsfAmcMotion {
    /// Skeleton and animation (metres, Y up, world-aligned joint frames).
    pub clip: SourceClip,
    /// The parsed ASF.
    pub asf: AsfSkeleton,
    /// Number of the first AMC frame (CMU: 1).
    pub first_frame_number: i64,
}

/// Reads an ASF skeleton and an AMC motion of it.
pub fn load(
    asf_path: impl AsRef<Path>,
    amc_path: impl AsRef<Path>,
    options: &AsfAmcOptions,
) -> Result<AsfAmcMotion, ReadError> {
    let asf = load_asf(asf_path)?;
    let amc_path = amc_path.as_ref();
    let text = read_text(amc_path)?;
    parse_amc(asf, &text, &amc_path.display().to_string(), options)
}

/// Reads an ASF skeleton.
pub fn load_asf(path: impl AsRef<Path>) -> Result<AsfSkeleton, ReadError> {
    let path = path.as_ref();
    parse_asf(&read_text(path)?, &path.display().to_string())
}

/// Parses ASF and AMC text; the names are only used in error messages.
pub fn parse(
    asf_text: &str,
    asf_name: &str,
    amc_text: &str,
    amc_name: &str,
    options: &AsfAmcOptions,
) -> Result<AsfAmcMotion, ReadError> {
    let asf = parse_asf(asf_text, asf_name)?;
    parse_amc(asf, amc_text, amc_name, options)
}
