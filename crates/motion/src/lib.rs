//! Mocap readers, retargeting onto a `sim::Model`, the motion library, discriminator
//! features Φ(s) and the pose-error metric.
//!
//! Frame conventions of the sources differ (BVH and glTF and DeepMimic are Y up, MuJoCo is
//! Z up); every conversion is a named function with a round-trip test.

#![warn(missing_docs)]

pub mod axes;
pub mod clip;
pub mod cycle;
pub mod deepmimic_convert;
pub mod default_clip;
pub mod export;
pub mod features;
pub mod library;
pub mod manifest;
pub mod metrics;
pub mod quat;
pub mod readers;
pub mod retarget;
pub mod sampling;
pub mod skeleton;
pub mod velocity;

pub use clip::{Clip, MotionError};
pub use features::{
    frame_summary, global_feature_names, global_features, local_feature_names, local_features,
    FeatureConfig, FrameSummary, MAX_KEY_BODIES,
};
pub use library::{ClipWeights, MotionLibrary};
pub use sampling::ReferenceSampler;
