# Dataset `all`: every DeepMimic humanoid3d motion clip (humanoid3d_*.txt; humanoid3d.txt is
# the character file, not a clip), on models/amp_humanoid.xml, with equal weights.
#
# ${SHARED_DATA}: the environment variable if set, else <repo>/../shared/data (relative to this
# file). CMU BVH and ASF/AMC clips are left out until the project can retarget them.
# Some clips (cartwheel, backflip, dance_a, kick, jump) have poses outside the model's joint
# ranges; the conversion keeps them exact (see crates/motion/src/deepmimic_convert.rs).
#
# Format: crates/motion/src/manifest.rs.
vars:
  SHARED_DATA: ../../shared/data
clips:
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_backflip.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_cartwheel.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_dance_a.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_jog.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_jump.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_kick.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_run.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_stealthy_walk.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_walk.txt
  - file: ${SHARED_DATA}/deepmimic/humanoid3d_zombie_walk.txt
