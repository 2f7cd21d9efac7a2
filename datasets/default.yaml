# Dataset `default`: the project's own generated walking clip (crates/motion/src/default_clip.rs)
# on its default humanoid, models/amp_humanoid.xml. Nothing is read from disk, so this dataset
# works on a fresh machine with nothing downloaded. Same as MotionLibrary::default_walk.
#
# Format: crates/motion/src/manifest.rs.
clips:
  - file: builtin:default_walk
    weight: 1.0
