//! Several characters in one `.glb` (a policy's rollout beside its reference, as
//! `py_client/evaluate.py` exports them): one skin, mesh and colour per character, prefixed
//! node names, rotation and translation channels for every joint of each; each skin read back
//! with this crate's glTF reader gives its clip's forward-kinematics body positions within
//! 1e-5 m. Plus the `export-clip` CLI with several inputs.

mod common;

use common::{assert_fails_with, export_clip};
use motion::export::{self, npz::NpyArray};
use motion::readers::gltf as gltf_reader;
use motion::Clip;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Round-trip tolerance (metres), as in export_roundtrip.rs.
const TOL: f64 = 1e-5;

fn model_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("motion-characters-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The default walk as "policy", and as "reference" one metre to the side (root y + 1) with
/// every hinge bent 0.1 rad more, so that the two characters differ in place and in pose.
fn two_clips(model: &sim::Model) -> (Clip, Clip) {
    let lib = motion::default_clip::library(Arc::new(model.clone())).expect("default walk");
    let mut policy = lib.clip(0).clone();
    policy.name = "policy".into();
    let mut reference = policy.clone();
    reference.name = "reference".into();
    for t in 0..reference.num_frames() {
        let f = &mut reference.frames[t * model.nq..(t + 1) * model.nq];
        f[1] += 1.0;
        for v in &mut f[7..] {
            *v += 0.1;
        }
    }
    (policy, reference)
}

/// Largest distance (m) between skin `skin` of the file at `path`, read back (Y up → Z up) and
/// matched by `prefix` + body name, and the FK body positions of `clip`.
fn skin_error(model: &sim::Model, clip: &Clip, path: &Path, skin: usize, prefix: &str) -> f64 {
    let opts = gltf_reader::GltfOptions {
        fps: Some(clip.fps),
        scale: 1.0,
        skin,
        ..Default::default()
    };
    let read = gltf_reader::load(path, &opts)
        .expect("skin reads back")
        .clip;
    assert_eq!(read.num_frames(), clip.num_frames(), "frame count");
    let z = read.y_up_to_z_up();
    let mut data = sim::Data::new(model);
    let mut worst: f64 = 0.0;
    for t in 0..clip.num_frames() {
        data.q.copy_from_slice(clip.frame(t));
        sim::kinematics::forward_kinematics(model, &mut data);
        let p = z.global_positions(t);
        for b in 1..model.nbody() {
            let name = format!("{prefix}{}", model.bodies[b].name);
            let j = z
                .skeleton
                .joint_index(&name)
                .unwrap_or_else(|| panic!("joint {name} missing"));
            worst = worst.max((p[j] - data.xpos[b]).length());
        }
    }
    worst
}

#[test]
fn two_characters_have_their_own_skins_meshes_and_channels_and_round_trip() {
    let model = sim::mjcf::load_file(model_path()).expect("default humanoid loads");
    let (policy, reference) = two_clips(&model);
    let path = tmp("two.glb");
    export::gltf::write_characters(&model, &[policy.clone(), reference.clone()], &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let g = gltf::Gltf::from_slice(&bytes).expect("gltf crate parses the .glb");
    let nj = model.nbody() - 1;
    assert_eq!(g.skins().count(), 2);
    assert_eq!(g.meshes().count(), 2);
    assert_eq!(g.animations().count(), 1, "one animation plays both");
    for (k, (skin, prefix)) in g.skins().zip(["policy_", "reference_"]).enumerate() {
        let joints: Vec<_> = skin.joints().collect();
        assert_eq!(joints.len(), nj);
        for j in &joints {
            assert!(j.name().unwrap().starts_with(prefix), "{:?}", j.name());
        }
        assert_eq!(joints[0].name(), Some(format!("{prefix}pelvis").as_str()));
        // The mesh node of character k: skin k, mesh k, material k.
        let node = g
            .nodes()
            .find(|n| n.name() == Some(format!("{prefix}bones").as_str()))
            .expect("mesh node");
        assert_eq!(node.skin().unwrap().index(), k);
        let mesh = node.mesh().unwrap();
        assert_eq!(mesh.index(), k);
        let material = mesh.primitives().next().unwrap().material();
        assert_eq!(material.index(), Some(k));
        assert_eq!(
            material.pbr_metallic_roughness().base_color_factor(),
            export::gltf::CHARACTER_COLOURS[k]
        );
    }
    // Every joint of both characters has a rotation and a translation channel.
    let anim = g.animations().next().unwrap();
    let mut rotations = std::collections::BTreeSet::new();
    let mut translations = std::collections::BTreeSet::new();
    for ch in anim.channels() {
        let node = ch.target().node().index();
        match ch.target().property() {
            gltf::animation::Property::Rotation => rotations.insert(node),
            gltf::animation::Property::Translation => translations.insert(node),
            p => panic!("unexpected channel {p:?}"),
        };
    }
    let skinned: std::collections::BTreeSet<usize> = g
        .skins()
        .flat_map(|s| s.joints().map(|j| j.index()).collect::<Vec<_>>())
        .collect();
    assert_eq!(skinned.len(), 2 * nj);
    assert_eq!(rotations, skinned);
    assert_eq!(translations, skinned);
    // Each skin is its clip.
    let e0 = skin_error(&model, &policy, &path, 0, "policy_");
    let e1 = skin_error(&model, &reference, &path, 1, "reference_");
    assert!(e0 <= TOL && e1 <= TOL, "policy {e0} m, reference {e1} m");
}

#[test]
fn one_character_is_the_single_clip_file() {
    let model = sim::mjcf::load_file(model_path()).expect("default humanoid loads");
    let (policy, _) = two_clips(&model);
    assert_eq!(
        export::gltf::to_glb_bytes_characters(&model, std::slice::from_ref(&policy)).unwrap(),
        export::gltf::to_glb_bytes(&model, &policy).unwrap()
    );
    assert!(export::gltf::to_glb_bytes_characters(&model, &[]).is_err());
}

fn write_npz(path: &Path, clip: &Clip) {
    let fps = [clip.fps];
    export::npz::write(
        path,
        &[
            (
                "q",
                NpyArray::F64 {
                    shape: vec![clip.num_frames(), clip.nq],
                    data: &clip.frames,
                },
            ),
            (
                "fps",
                NpyArray::F64 {
                    shape: vec![],
                    data: &fps,
                },
            ),
        ],
    )
    .unwrap();
}

#[test]
fn export_clip_cli_writes_one_character_per_input() {
    let model = sim::mjcf::load_file(model_path()).expect("default humanoid loads");
    let (policy, reference) = two_clips(&model);
    let dir = tmp("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("policy.npz"), dir.join("reference.npz"));
    write_npz(&a, &policy);
    write_npz(&b, &reference);
    let mp = model_path();
    let glb = dir.join("rollout.glb");
    let out = export_clip(&[&mp, &a, &b, &glb]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g = gltf::Gltf::open(&glb).expect("parses");
    let names: Vec<_> = g.skins().map(|s| s.name().unwrap().to_string()).collect();
    assert_eq!(names, ["policy", "reference"]);
    let e1 = skin_error(&model, &reference, &glb, 1, "reference_");
    assert!(e1 <= TOL, "reference via CLI: {e1} m");
    // A BVH holds one character; two inputs of one name would give clashing node names.
    assert_fails_with(
        &export_clip(&[&mp, &a, &b, &dir.join("x.bvh")]),
        "one character",
    );
    let other = tmp("policy.npz");
    write_npz(&other, &reference);
    assert_fails_with(&export_clip(&[&mp, &a, &other, &glb]), "named \"policy\"");
    assert_fails_with(&export_clip(&[&mp, &glb]), "expected 3 arguments");
}
