# Dataset `cmu_walk`: CMU motion-capture walks, retargeted onto models/amp_humanoid.xml when
# the library loads them (crates/motion/src/retarget; about 1 s per clip).
#
# Clips: subject 2 trial 1 "walk" (BVH, Hahne cmuconvert skeleton) and subject 7 trial 5
# "slow walk" (the native ASF/AMC). ${SHARED_DATA} as in walk.yaml. Format:
# crates/motion/src/manifest.rs.
vars:
  SHARED_DATA: ../../shared/data
clips:
  - file: ${SHARED_DATA}/bvh_cmu/02_01.bvh
    weight: 1.0
  - file: ${SHARED_DATA}/cmu_asf_amc/07_05-walk.amc
    skeleton: ${SHARED_DATA}/cmu_asf_amc/07-walk.asf
    weight: 1.0
