//! Export round trips: a clip on the default humanoid, written to `.glb` and `.bvh`, read back
//! with this crate's readers, converted Y up → Z up, gives the model's forward-kinematics body
//! positions in every frame within 1e-5 m. Plus the structure of the `.glb` and the
//! `export-clip` CLI (good and malformed input).

mod common;

use common::{assert_fails_with, data_dir, export_clip};
use motion::export::{self, npz::NpyArray};
use motion::readers::{bvh, gltf as gltf_reader};
use motion::skeleton::SourceClip;
use motion::Clip;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Round-trip tolerance (metres), from issue 4 §6.
const TOL: f64 = 1e-5;

fn model_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml")
}

fn model() -> sim::Model {
    sim::mjcf::load_file(model_path()).expect("default humanoid loads")
}

fn default_walk(model: &sim::Model) -> Clip {
    let lib = motion::default_clip::library(Arc::new(model.clone())).expect("default walk");
    lib.clip(0).clone()
}

fn deepmimic_walk(model: &sim::Model) -> Clip {
    let path = data_dir().join("deepmimic/humanoid3d_walk.txt");
    motion::deepmimic_convert::load(&path, model).expect("DeepMimic walk converts")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("motion-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Largest distance (m) between the read-back joints (Y up → Z up) and the model's FK body
/// positions, over all frames and bodies; every body must be present by name.
fn max_error(model: &sim::Model, clip: &Clip, read: &SourceClip) -> f64 {
    assert_eq!(read.num_frames(), clip.num_frames(), "frame count");
    let z = read.y_up_to_z_up();
    let joint_of: Vec<usize> = (1..model.nbody())
        .map(|b| {
            z.skeleton
                .joint_index(&model.bodies[b].name)
                .unwrap_or_else(|| panic!("body {} missing", model.bodies[b].name))
        })
        .collect();
    let mut data = sim::Data::new(model);
    let mut worst: f64 = 0.0;
    for t in 0..clip.num_frames() {
        data.q.copy_from_slice(clip.frame(t));
        sim::kinematics::forward_kinematics(model, &mut data);
        let p = z.global_positions(t);
        for b in 1..model.nbody() {
            worst = worst.max((p[joint_of[b - 1]] - data.xpos[b]).length());
        }
    }
    worst
}

fn glb_round_trip(model: &sim::Model, clip: &Clip) -> f64 {
    let path = tmp(&format!("{}.glb", clip.name));
    export::gltf::write_clip(model, clip, &path).expect("glb written");
    let opts = gltf_reader::GltfOptions {
        fps: Some(clip.fps),
        scale: 1.0,
        ..Default::default()
    };
    let m = gltf_reader::load(&path, &opts).expect("glb reads back");
    max_error(model, clip, &m.clip)
}

fn bvh_round_trip(model: &sim::Model, clip: &Clip) -> f64 {
    let path = tmp(&format!("{}.bvh", clip.name));
    export::bvh::write_clip(model, clip, &path).expect("bvh written");
    let opts = bvh::BvhOptions {
        scale: 1.0,
        skip_tpose: false,
    };
    let m = bvh::load(&path, &opts).expect("bvh reads back");
    assert!((m.clip.animation.fps - clip.fps).abs() < 1e-6 * clip.fps);
    max_error(model, clip, &m.clip)
}

/// `clip` exported to .glb and to BVH and read back: body positions within [`TOL`].
fn assert_round_trips(name: &str, model: &sim::Model, clip: &Clip) {
    let (g, b) = (glb_round_trip(model, clip), bvh_round_trip(model, clip));
    eprintln!("{name}: glb {g:.3e} m, bvh {b:.3e} m");
    assert!(g <= TOL, "glb round trip error {g} m");
    assert!(b <= TOL, "bvh round trip error {b} m");
}

#[test]
fn default_walk_round_trips_through_glb_and_bvh() {
    let model = model();
    assert_round_trips("default walk", &model, &default_walk(&model));
}

#[test]
fn deepmimic_walk_round_trips_through_glb_and_bvh() {
    let model = model();
    assert_round_trips("DeepMimic walk", &model, &deepmimic_walk(&model));
}

#[test]
fn glb_has_the_required_structure() {
    let model = model();
    let clip = default_walk(&model);
    let bytes = export::gltf::to_glb_bytes(&model, &clip).unwrap();
    assert_eq!(&bytes[0..4], b"glTF");
    assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
    assert_eq!(
        u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
        bytes.len()
    );
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(json_len % 4, 0);
    assert_eq!(&bytes[16..20], b"JSON");
    let doc: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    assert_eq!(doc["asset"]["version"], "2.0");
    assert_eq!(doc["scenes"].as_array().unwrap().len(), 1);
    let all_nodes = doc["nodes"].as_array().unwrap();
    assert_eq!(
        all_nodes.len(),
        model.nbody(),
        "one node per body, plus the mesh node"
    );
    let (nodes, mesh_node) = all_nodes.split_at(model.nbody() - 1);
    assert_eq!(mesh_node[0]["mesh"], 0);
    assert_eq!(mesh_node[0]["skin"], 0);
    assert_eq!(
        doc["scenes"][0]["nodes"],
        serde_json::json!([0, model.nbody() - 1])
    );
    for (j, node) in nodes.iter().enumerate() {
        assert_eq!(node["name"], model.bodies[j + 1].name.as_str());
    }
    // Hierarchy mirrors the model: node j+1's parent is body parent − 1.
    for (j, node) in nodes.iter().enumerate() {
        for c in node["children"].as_array().into_iter().flatten() {
            let c = c.as_u64().unwrap() as usize;
            assert_eq!(model.bodies[c + 1].parent, j + 1);
        }
    }
    let anim = &doc["animations"][0];
    assert_eq!(anim["channels"].as_array().unwrap().len(), 2 * nodes.len());
    let time = &doc["accessors"][anim["samplers"][0]["input"].as_u64().unwrap() as usize];
    assert_eq!(time["count"], clip.num_frames());
    assert!(time["min"].is_array() && time["max"].is_array());

    // The gltf crate (independent parser, with its accessor readers) accepts the file; rotations
    // are unit and sign-continuous.
    let g = gltf::Gltf::from_slice(&bytes).expect("gltf crate parses the .glb");
    let blob = g.blob.clone().expect("BIN chunk");
    let anim = g.animations().next().unwrap();
    let mut rotations = 0;
    for ch in anim.channels() {
        assert_eq!(
            ch.sampler().interpolation(),
            gltf::animation::Interpolation::Linear
        );
        let reader = ch.reader(|_| Some(&blob));
        if let Some(gltf::animation::util::ReadOutputs::Rotations(r)) = reader.read_outputs() {
            rotations += 1;
            let q: Vec<[f32; 4]> = r.into_f32().collect();
            assert_eq!(q.len(), clip.num_frames());
            for w in q.windows(2) {
                let dot: f32 = (0..4).map(|k| w[0][k] * w[1][k]).sum();
                assert!(dot > 0.0, "sign flip between keys");
            }
            for v in &q {
                let n: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
                assert!((n - 1.0).abs() < 1e-6, "rotation norm {n}");
            }
        }
    }
    assert_eq!(rotations, nodes.len());
    // The bone mesh: indexed triangles, every vertex bound to a skeleton joint.
    let mesh = g.meshes().next().expect("bone mesh");
    let prim = mesh.primitives().next().unwrap();
    let reader = prim.reader(|_| Some(&blob));
    let npos = reader.read_positions().unwrap().count();
    assert!(npos >= 8 * (model.nbody() - 2), "{npos} vertices");
    let joints: Vec<[u16; 4]> = reader.read_joints(0).unwrap().into_u16().collect();
    assert_eq!(joints.len(), npos);
    assert!(joints.iter().all(|j| (j[0] as usize) < nodes.len()));
    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(idx.len() % 3, 0);
    assert!(idx.iter().all(|&i| (i as usize) < npos));
    // Triangles wind counter-clockwise seen from outside: each normal points away from the
    // centre of its box (8 vertices per box, 36 indices per box).
    let pos: Vec<[f32; 3]> = prim
        .reader(|_| Some(&blob))
        .read_positions()
        .unwrap()
        .collect();
    for (b, tris) in idx.chunks(36).enumerate() {
        let c = (0..3).map(|k| (0..8).map(|v| pos[8 * b + v][k]).sum::<f32>() / 8.0);
        let c: Vec<f32> = c.collect();
        for t in tris.chunks(3) {
            let [p0, p1, p2] = [0, 1, 2].map(|i| pos[t[i] as usize]);
            let e1 = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
            let e2 = [p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]];
            let nrm = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let out: f32 = (0..3).map(|k| nrm[k] * (p0[k] - c[k])).sum();
            assert!(out > 0.0, "box {b}: inward-facing triangle {t:?}");
        }
    }
}

#[test]
fn bvh_has_the_stated_channels_and_frame_time() {
    let model = model();
    let clip = default_walk(&model);
    let text = export::bvh::to_bvh_string(&model, &clip).unwrap();
    assert!(text.starts_with("HIERARCHY\nROOT pelvis\n"));
    assert!(text.contains("CHANNELS 6 Xposition Yposition Zposition Xrotation Zrotation Yrotation"));
    assert!(text.contains("CHANNELS 3 Xrotation Zrotation Yrotation"));
    assert!(text.contains("End Site"));
    assert!(text.contains(&format!("Frames: {}\n", clip.num_frames())));
    let m = bvh::parse(&text, "walk.bvh", &Default::default()).unwrap();
    assert!((m.frame_time - 1.0 / clip.fps).abs() < 1e-9);
    assert_eq!(m.clip.skeleton.len(), model.nbody() - 1);
}

fn write_npz(path: &Path, shape: Vec<usize>, q: &[f64], fps: Option<f64>) {
    let fps_v = [fps.unwrap_or(0.0)];
    let mut arrays = vec![("q", NpyArray::F64 { shape, data: q })];
    if fps.is_some() {
        arrays.push((
            "fps",
            NpyArray::F64 {
                shape: vec![],
                data: &fps_v,
            },
        ));
    }
    export::npz::write(path, &arrays).unwrap();
}

#[test]
fn export_clip_cli_writes_glb_and_bvh_that_round_trip() {
    let model = model();
    let clip = default_walk(&model);
    let npz = tmp("cli_walk.npz");
    write_npz(
        &npz,
        vec![clip.num_frames(), model.nq],
        &clip.frames,
        Some(clip.fps),
    );
    let mp = model_path();
    for ext in ["glb", "bvh"] {
        let out_path = tmp(&format!("cli_walk.{ext}"));
        let out = export_clip(&[&mp, &npz, &out_path]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let read = if ext == "glb" {
            let o = gltf_reader::GltfOptions {
                fps: Some(clip.fps),
                ..Default::default()
            };
            gltf_reader::load(&out_path, &o).unwrap().clip
        } else {
            bvh::load(&out_path, &Default::default()).unwrap().clip
        };
        let e = max_error(&model, &clip, &read);
        assert!(e <= TOL, "{ext} via CLI: {e} m");
    }
}

#[test]
fn export_clip_cli_rejects_malformed_input_with_one_line() {
    let model = model();
    let mp = model_path();
    let out_glb = tmp("bad.glb");
    // Missing input file.
    let missing = tmp("does_not_exist.npz");
    assert_fails_with(
        &export_clip(&[&mp, &missing, &out_glb]),
        "does_not_exist.npz",
    );
    // An .npz without q.
    let no_q = tmp("no_q.npz");
    export::npz::write(
        &no_q,
        &[(
            "fps",
            NpyArray::F64 {
                shape: vec![],
                data: &[30.0],
            },
        )],
    )
    .unwrap();
    assert_fails_with(&export_clip(&[&mp, &no_q, &out_glb]), "no array \"q\"");
    // Wrong nq for the model.
    let wrong = tmp("wrong_nq.npz");
    let nq = model.nq + 1;
    write_npz(&wrong, vec![2, nq], &vec![0.0; 2 * nq], Some(30.0));
    assert_fails_with(&export_clip(&[&mp, &wrong, &out_glb]), "the model needs");
    // No fps.
    let no_fps = tmp("no_fps.npz");
    write_npz(&no_fps, vec![1, model.nq], &vec![0.0; model.nq], None);
    assert_fails_with(&export_clip(&[&mp, &no_fps, &out_glb]), "fps");
    // Not a zip file.
    let text = tmp("text.npz");
    std::fs::write(&text, "hello").unwrap();
    assert_fails_with(&export_clip(&[&mp, &text, &out_glb]), "not an .npz");
    // Unknown output extension, wrong argument count, missing model.
    assert_fails_with(&export_clip(&[&mp, &wrong, &tmp("x.fbx")]), ".glb or .bvh");
    assert_fails_with(&export_clip(&[&mp]), "expected 3 arguments");
    assert_fails_with(
        &export_clip(&[&tmp("nope.xml"), &wrong, &out_glb]),
        "nope.xml",
    );
}

/// A clip of `frames` random poses on `model`: free joints at random positions (±1 m, z 0.5–1.5
/// m) with random unit quaternions, hinges uniform in [−π, π], slides in ±0.1 m.
fn random_clip(model: &sim::Model, frames: usize, seed: u64) -> Clip {
    use rand::{Rng, SeedableRng};
    use sim::model::JointKind;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut q = Vec::with_capacity(frames * model.nq);
    for _ in 0..frames {
        let mut f = vec![0.0; model.nq];
        for j in &model.joints {
            let a = j.qpos_adr;
            match j.kind {
                JointKind::Free => {
                    f[a] = rng.random_range(-1.0..1.0);
                    f[a + 1] = rng.random_range(-1.0..1.0);
                    f[a + 2] = rng.random_range(0.5..1.5);
                    let r = glam::DQuat::from_xyzw(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .normalize();
                    f[a + 3..a + 7].copy_from_slice(&[r.w, r.x, r.y, r.z]);
                }
                JointKind::Ball => {
                    let r = glam::DQuat::from_xyzw(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .normalize();
                    f[a..a + 4].copy_from_slice(&[r.w, r.x, r.y, r.z]);
                }
                JointKind::Hinge => {
                    f[a] = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
                }
                JointKind::Slide => f[a] = rng.random_range(-0.1..0.1),
            }
        }
        q.extend(f);
    }
    Clip {
        name: format!("random_{}", model.name),
        fps: 60.0,
        nq: model.nq,
        nv: model.nv,
        frames: q,
        looping: false,
    }
}

#[test]
fn random_poses_round_trip_on_other_humanoids() {
    // Other rigs: MimicKit's and ProtoMotions' AMP humanoids and MuJoCo's humanoid (joints
    // away from the body origins, so BVH needs position channels on those joints).
    for rel in [
        "mjcf/amp_humanoid_mimickit.xml",
        "mjcf/amp_humanoid_protomotions.xml",
        "mjcf/mujoco_humanoid.xml",
    ] {
        let model = sim::mjcf::load_file(data_dir().join(rel)).expect("model loads");
        let clip = random_clip(&model, 20, 7);
        let (g, b) = (glb_round_trip(&model, &clip), bvh_round_trip(&model, &clip));
        eprintln!("{rel}: glb {g:.3e} m, bvh {b:.3e} m");
        assert!(g <= TOL, "{rel}: glb round trip error {g} m");
        assert!(b <= TOL, "{rel}: bvh round trip error {b} m");
    }
}

#[test]
fn several_bodies_on_the_world_get_a_synthetic_root() {
    let xml = r#"<mujoco model="two">
      <worldbody>
        <body name="a" pos="0 0 1"><freejoint/><geom type="sphere" size="0.1"/>
          <body name="a2" pos="0.3 0 0" quat="0.9238795 0 0.3826834 0">
            <joint name="h" type="hinge" axis="0 1 0" pos="0 0 0.05"/>
            <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03"/>
          </body>
        </body>
        <body name="b" pos="1 1 0.5"><joint type="slide" axis="1 0 0"/><geom type="box" size="0.1 0.1 0.1"/></body>
      </worldbody>
    </mujoco>"#;
    let model = sim::mjcf::load_str(xml, "two.xml", None).expect("test model loads");
    let clip = random_clip(&model, 10, 3);
    let (g, b) = (glb_round_trip(&model, &clip), bvh_round_trip(&model, &clip));
    assert!(g <= TOL && b <= TOL, "glb {g} m, bvh {b} m");
    let text = export::bvh::to_bvh_string(&model, &clip).unwrap();
    assert!(
        text.starts_with("HIERARCHY\nROOT world\n"),
        "{}",
        &text[..40]
    );
    // Position channels on the root and on every joint whose translation varies: the free body,
    // the hinge away from its body origin and the slide.
    assert_eq!(text.matches("CHANNELS 6").count(), 4, "{text}");
}

/// `.npy` v1.0 bytes for raw little-endian `data` of dtype `descr` and shape literal `shape`.
fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((h.len() as u16).to_le_bytes());
    out.extend(h.as_bytes());
    out.extend(data);
    out
}

#[test]
fn npz_from_numpy_with_float32_q_and_integer_fps_exports() {
    use std::io::Write;
    // As `numpy.savez(path, q=q.astype(np.float32), fps=30)` writes it: q <f4, fps <i8 scalar.
    let model = model();
    let clip = default_walk(&model);
    let t = clip.num_frames();
    let q32: Vec<u8> = clip
        .frames
        .iter()
        .flat_map(|&v| (v as f32).to_le_bytes())
        .collect();
    let path = tmp("numpy_style.npz");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    zip.start_file("q.npy", opts).unwrap();
    zip.write_all(&npy("<f4", &format!("({t}, {})", model.nq), &q32))
        .unwrap();
    zip.start_file("fps.npy", opts).unwrap();
    zip.write_all(&npy("<i8", "()", &(clip.fps.round() as i64).to_le_bytes()))
        .unwrap();
    zip.finish().unwrap();
    let read = export::npz::read_clip(&path, &model).expect("numpy-style npz reads");
    assert_eq!(read.fps, clip.fps.round());
    assert_eq!(read.num_frames(), t);
    let out = tmp("numpy_style.bvh");
    let r = export_clip(&[&model_path(), &path, &out]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let back = bvh::load(&out, &Default::default()).unwrap();
    assert_eq!(back.clip.num_frames(), t);
}
