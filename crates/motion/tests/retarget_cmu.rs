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
            // Targets of issues 4 §2 and 18 §1: keypoints ≤ 3 cm mean and ≤ 8 cm max, no limit
            // violation, penetration ≤ 1 cm, skating ≤ 5 cm/s, and no hinge faster than 30 rad/s
            // unless the source segment itself turns faster.
            assert!(rep.keypoint_mpjpe_m <= 0.03, "keypoint error {what}");
            assert!(rep.keypoint_max_m <= 0.08, "keypoint max {what}");
            assert_eq!(rep.joint_limit_violations, 0, "limits {what}");
            assert_eq!(rep.flips_unexplained, 0, "flips {what}");
            for s in &rep.fast_steps {
                assert!(s.source_speed_rad_s.unwrap() > 30.0, "{s:?}: {what}");
            }
            assert!(rep.max_penetration_m <= 0.01, "penetration {what}");
            assert!(rep.foot_skate_m_per_s <= 0.05, "skating {what}");
            assert!(r.clip.frames.iter().all(|v| v.is_finite()), "{what}");
        }
    }
}

/// Every motion-capture clip in ../shared/data that maps onto the default humanoid retargets
/// without a hinge step faster than 30 rad/s unless its source segment turns faster itself
/// (`flips_unexplained` = 0; the temporal retarget's speed bound, docs/retargeting.md), and
/// the flips that remain name a source faster than 30 rad/s; and with the stance feet skating
/// at most 5 cm/s, less than the source's own feet on the same contacts.
#[test]
fn every_mocap_clip_retargets_without_unexplained_jumps_or_skating() {
    let d = data_dir();
    let model = sim::mjcf::load_file(&models()[0]).expect("model loads");
    let asf = |s: &str| Some(d.join("cmu_asf_amc").join(s));
    let clips: Vec<(PathBuf, Option<PathBuf>)> = vec![
        (d.join("bvh_cmu/01_01.bvh"), None),
        (d.join("bvh_cmu/02_01.bvh"), None),
        (d.join("bvh_cmu/11_01_daz.bvh"), None),
        (d.join("bvh_cmu/131_01_max.bvh"), None),
        (d.join("bvh_cmu/131_03_max.bvh"), None),
        (d.join("cmu_asf_amc/01_01.amc"), asf("01.asf")),
        (d.join("cmu_asf_amc/07_05-walk.amc"), asf("07-walk.asf")),
        (d.join("cmu_asf_amc/09_06-run.amc"), asf("09-run.asf")),
        (d.join("cmu_asf_amc/11_01.amc"), asf("11.asf")),
        (d.join("cmu_asf_amc/131_04-dance.amc"), asf("131-dance.asf")),
        (
            d.join("cmu_asf_amc/135_06-martialArts.amc"),
            asf("135-martialArts.asf"),
        ),
        (d.join("cmu_asf_amc/49_18.amc"), asf("49.asf")),
        (d.join("gltf/CesiumMan.glb"), None),
        (d.join("gltf/RiggedFigure.glb"), None),
    ];
    for (input, skeleton) in clips {
        let src = load_source(&input, skeleton.as_deref(), None).expect("source loads");
        let r = retarget::retarget(&src, &model, None, &RetargetOptions::default(), "clip")
            .expect("retargets");
        let rep = &r.report;
        let what = format!("{}: {:?}", input.display(), rep.fast_steps);
        assert_eq!(rep.flips_unexplained, 0, "{what}");
        let fastest = rep
            .max_joint_speed_at
            .as_ref()
            .expect("more than one frame");
        assert!(
            fastest.speed_rad_s <= 30.0 || fastest.source_speed_rad_s.is_some_and(|v| v > 30.0),
            "{what}: fastest {fastest:?}"
        );
        assert_eq!(rep.joint_limit_violations, 0, "{what}");
        assert!(rep.max_penetration_m <= 0.01, "{what}");
        let skate = (rep.foot_skate_m_per_s, rep.source_foot_skate_m_per_s);
        assert!(skate.0 <= 0.05, "skating {skate:?} {what}");
        assert!(
            skate.1.is_some_and(|s| skate.0 <= s),
            "skating {skate:?} {what}"
        );
        // Every listed step is a flip whose source segment turns faster than 30 rad/s.
        for s in &rep.fast_steps {
            assert!(
                s.speed_rad_s > 30.0 && s.source_speed_rad_s.is_some_and(|v| v > 30.0),
                "{what}"
            );
        }
        assert!(rep.flips >= rep.flips_unexplained);
    }
}

/// CesiumMan walks in place (its root moves 0.3 mm in 2 s while its feet step). Retargeted as
/// it is, its stance feet slide back at about 1 m/s in the source; with `in_place` the body
/// walks instead: the feet stand (skating ≤ 5 cm/s, the source's own under 15 cm/s), the
/// keypoints follow (mean ≤ 3 cm) and the root travels more than 2 m.
#[test]
fn an_in_place_walk_gets_root_motion_from_its_stance_feet() {
    let model = sim::mjcf::load_file(&models()[0]).expect("model loads");
    let src = load_source(&data_dir().join("gltf/CesiumMan.glb"), None, None).expect("loads");
    let options = RetargetOptions {
        in_place: true,
        ..RetargetOptions::default()
    };
    let r = retarget::retarget(&src, &model, None, &options, "walk").expect("retargets");
    let rep = &r.report;
    let what = format!("{rep:?}");
    assert!(rep.foot_skate_m_per_s <= 0.05, "{what}");
    assert!(rep.source_foot_skate_m_per_s.unwrap() < 0.15, "{what}");
    assert!(rep.keypoint_mpjpe_m <= 0.03, "{what}");
    assert!(rep.max_penetration_m <= 0.01, "{what}");
    assert_eq!(rep.joint_limit_violations, 0, "{what}");
    assert_eq!(rep.flips, 0, "{what}");
    let nq = r.clip.nq;
    let (first, last) = (
        &r.clip.frames[..2],
        &r.clip.frames[r.clip.frames.len() - nq..][..2],
    );
    let travel = ((last[0] - first[0]).powi(2) + (last[1] - first[1]).powi(2)).sqrt();
    assert!(travel > 2.0, "root travels {travel} m: {what}");
}
