# Dataset `walk`: the walking clips of DeepMimic's humanoid3d motions, on models/amp_humanoid.xml.
#
# Clips: the plain walk and the two stylised walks (stealthy, zombie); every other humanoid3d
# clip (runs, jumps, kicks, acrobatics) is in `all.yaml`. Equal weights (normalised by the
# library). The files are read from the shared test data beside the checkout: ${SHARED_DATA}
# is the environment variable of that name if set, else the default below (relative to this
# file, i.e. <repo>/../shared/data). The root height of every clip is fitted to the model's
# floor when loaded (our foot geoms sit differently from humanoid3d's; joint angles are kept
# exactly). CMU motion-capture walks, retargeted on load, are in `cmu_walk.yaml`.
#
# Format: crates/motion/src/manifest.rs.
vars:
  SHARED_DATA: ../../shared/data
clips:
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_walk.txt
    weight: 1.0
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_stealthy_walk.txt
    weight: 1.0
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_zombie_walk.txt
    weight: 1.0
