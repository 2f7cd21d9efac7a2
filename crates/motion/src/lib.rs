//! Mocap readers, retargeting onto a `sim::Model`, the motion library, discriminator
//! features Φ(s) and the pose-error metric.
//!
//! Frame conventions of the sources differ (BVH and glTF and DeepMimic are Y up, MuJoCo is
//! Z up); every conversion is a named function with a round-trip test.

pub mod axes;
pub mod readers;
pub mod skeleton;
