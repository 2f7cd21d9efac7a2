//! The common skeleton representation: forward kinematics basics, invariants, and the named
//! Y-up → Z-up conversion round-tripped on a clip from every reader.

mod common;

use common::*;
use glam::{DQuat, DVec3};
use motion::axes::{y_up_to_z_up_vec, Y_UP_TO_Z_UP};
use motion::readers::{asf_amc, bvh, deepmimic, gltf};
use motion::skeleton::{SourceClip, SourceJoint, SourcePose, SourceSkeleton, UpAxis};

fn clips() -> Vec<(&'static str, SourceClip)> {
    vec![
        (
            "bvh",
            bvh::load(data_file("bvh_cmu/131_03_max.bvh"), &bvh::BvhOptions::cmu())
                .unwrap()
                .clip,
        ),
        (
            "asf/amc",
            asf_amc::load(
                data_file("cmu_asf_amc/09-run.asf"),
                data_file("cmu_asf_amc/09_06-run.amc"),
                &Default::default(),
            )
            .unwrap()
            .clip,
        ),
        (
            "deepmimic",
            deepmimic::load(
                data_file("deepmimic/humanoid3d_run.txt"),
                &Default::default(),
            )
            .unwrap()
            .clip,
        ),
        (
            "gltf",
            gltf::load(data_file("gltf/CesiumMan.glb"), &Default::default())
                .unwrap()
                .clip,
        ),
    ]
}

#[test]
fn y_up_to_z_up_round_trips_and_maps_positions() {
    for (name, clip) in clips() {
        assert_eq!(clip.animation.up_axis, UpAxis::Y);
        let z = clip.y_up_to_z_up();
        assert_eq!(z.animation.up_axis, UpAxis::Z);
        // Exact round trip, and converting twice is a no-op.
        assert_eq!(z.z_up_to_y_up(), clip, "{name}");
        assert_eq!(z.y_up_to_z_up(), z, "{name}");
        assert_eq!(clip.z_up_to_y_up(), clip, "{name}");
        // World positions are C·p; the up coordinate moves from y to z.
        for k in (0..clip.num_frames()).step_by(5) {
            let before = clip.global_positions(k);
            let after = z.global_positions(k);
            for (b, a) in before.iter().zip(&after) {
                assert!(
                    (y_up_to_z_up_vec(*b) - *a).length() < 1e-12,
                    "{name} frame {k}"
                );
                assert!((Y_UP_TO_Z_UP * *b - *a).length() < 1e-12);
                assert!((a.z - b.y).abs() < 1e-12);
            }
        }
        // Orientations are conjugated: R' = C R C⁻¹.
        let r = clip.skeleton.global_transforms(&clip.animation.frames[0]);
        let rz = z.skeleton.global_transforms(&z.animation.frames[0]);
        for (a, b) in r.iter().zip(&rz) {
            let expected = Y_UP_TO_Z_UP * a.rotation * Y_UP_TO_Z_UP.inverse();
            assert!(
                expected.abs_diff_eq(b.rotation, 1e-12) || expected.abs_diff_eq(-b.rotation, 1e-12)
            );
        }
    }
}

#[test]
fn forward_kinematics_and_invariants() {
    let joint = |name: &str, parent: Option<usize>, offset: DVec3| SourceJoint {
        name: name.into(),
        parent,
        offset,
        rest_rotation: DQuat::IDENTITY,
        end_site: None,
    };
    let mut sk = SourceSkeleton {
        joints: vec![
            joint("root", None, DVec3::new(0.0, 1.0, 0.0)),
            joint("a", Some(0), DVec3::X),
            joint("b", Some(1), DVec3::X),
        ],
    };
    sk.joints[2].end_site = Some(DVec3::Y);
    sk.validate().unwrap();
    let rest = sk.global_positions(&sk.rest_pose());
    assert_eq!(
        rest,
        [
            DVec3::Y,
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(2.0, 1.0, 0.0)
        ]
    );
    // Turn a by 90° about z: b moves to (1, 2, 0), b's end site to (0, 2, 0).
    let quarter = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2);
    let pose = SourcePose {
        root_translation: DVec3::Y,
        local_rotations: vec![DQuat::IDENTITY, quarter, DQuat::IDENTITY],
        local_translations: None,
    };
    let p = sk.global_positions(&pose);
    assert!((p[2] - DVec3::new(1.0, 2.0, 0.0)).length() < 1e-15);
    let end = sk.global_end_sites(&pose)[2].unwrap();
    assert!((end - DVec3::new(0.0, 2.0, 0.0)).length() < 1e-15);
    // Local translations override offsets.
    let moved = SourcePose {
        local_translations: Some(vec![DVec3::ZERO, DVec3::Z, DVec3::X]),
        ..pose
    };
    assert!((sk.global_positions(&moved)[1] - DVec3::new(0.0, 1.0, 1.0)).length() < 1e-15);
    // A child before its parent, a second root, a non-unit rest rotation are rejected.
    sk.joints[1].parent = Some(2);
    assert!(sk.validate().unwrap_err().contains("before its parent"));
    sk.joints[1].parent = None;
    assert!(sk.validate().unwrap_err().contains("second root"));
    sk.joints[1].parent = Some(0);
    sk.joints[1].rest_rotation = DQuat::from_xyzw(0.0, 0.0, 0.0, 2.0);
    assert!(sk.validate().unwrap_err().contains("non-unit"));
}
