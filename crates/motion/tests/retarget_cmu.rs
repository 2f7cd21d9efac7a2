//! Retargeting the CMU walks of ../shared/data onto the default humanoid and the MimicKit AMP
//! humanoid: keypoint error, penetration, foot skating, joint limits, continuity.

mod common;

use common::data_dir;
use motion::retarget::{self, source::load_source, RetargetOptions};
use std::path::PathBuf;

fn models() -> Vec<PathBuf> {
    vec![
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml"),
        data_dir().join("mjcf/amp_humanoid_mimickit.xml"),
    ]
}

fn walks() -> Vec<(PathBuf, Option<PathBuf>)> {
    let d = data_dir();
    vec![
        (d.join("bvh_cmu/02_01.bvh"), None),
        (
            d.join("cmu_asf_amc/07_05-walk.amc"),
            Some(d.join("cmu_asf_amc/07-walk.asf")),
        ),
    ]
}

#[test]
fn cmu_walks_meet_the_targets_on_both_amp_humanoids() {
    for model_path in models() {
        let model = sim::mjcf::load_file(&model_path).expect("model loads");
        for (input, asf) in walks() {
            let src = load_source(&input, asf.as_deref(), None).expect("source loads");
            let r = retarget::retarget(&src, &model, None, &RetargetOptions::default(), "walk")
                .expect("retargets");
            let rep = &r.report;
            let what = format!("{} on {}: {rep:?}", input.display(), model_path.display());
            assert_eq!(rep.frames, src.num_frames(), "{what}");
            assert_eq!(r.qd.len(), rep.frames * model.nv, "{what}");
            // Targets of issue 4 §2 that are met.
            assert!(rep.keypoint_mpjpe_m <= 0.03, "keypoint error {what}");
            assert_eq!(rep.joint_limit_violations, 0, "limits {what}");
            assert_eq!(rep.flips, 0, "flips {what}");
            // Continuity: at 120 Hz no hinge moves more than 1 rad between frames.
            assert!(rep.max_hinge_step_rad < 1.0, "continuity {what}");
            // Penetration ≤ 1 cm and foot skating ≤ 5 cm/s (issue 4 §2). Measured: 02_01 0.0 cm,
            // 3.0–3.1 cm/s; 07_05 0.0 cm, 1.5 cm/s on both humanoids.
            assert!(rep.max_penetration_m <= 0.01, "penetration {what}");
            assert!(rep.foot_skate_m_per_s <= 0.05, "skating {what}");
            assert!(r.clip.frames.iter().all(|v| v.is_finite()), "{what}");
        }
    }
}
