//! DeepMimic clips converted onto the default humanoid: forward kinematics agreement with
//! DeepMimic's own FK, loop flags and rates, and the `walk`/`all` dataset manifests.

mod common;

use common::data_dir;
use glam::DVec3;
use motion::axes::y_up_to_z_up_vec;
use motion::deepmimic_convert::{self, BODY_FOR_JOINT};
use motion::readers::deepmimic;
use motion::MotionLibrary;
use sim::{kinematics, Data, Model};
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn model() -> Arc<Model> {
    Arc::new(sim::mjcf::load_file(repo().join("models/amp_humanoid.xml")).unwrap())
}

/// Every humanoid3d clip except the character file.
fn all_clips() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(data_dir().join("deepmimic"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with("humanoid3d_") && n.ends_with(".txt")
        })
        .collect();
    v.sort();
    assert!(
        v.len() >= 10,
        "expected the 10 humanoid3d clips, found {}",
        v.len()
    );
    v
}

/// Our FK of every converted frame equals DeepMimic's FK (humanoid3d offsets) mapped to Z up.
#[test]
fn converted_clips_match_deepmimic_forward_kinematics() {
    let m = model();
    let mut data = Data::new(&m);
    let body_ids: Vec<usize> = BODY_FOR_JOINT
        .iter()
        .map(|n| m.body_id(n).unwrap())
        .collect();
    let mut worst: f64 = 0.0;
    for path in all_clips() {
        let raw = deepmimic::load(&path, &Default::default()).unwrap();
        let clip = deepmimic_convert::load(&path, &m).unwrap();
        assert_eq!(clip.num_frames(), raw.raw_frames.len());
        let mut clip_worst: f64 = 0.0;
        for (f, rf) in raw.raw_frames.iter().enumerate() {
            data.q.copy_from_slice(clip.frame(f));
            kinematics::forward_kinematics(&m, &mut data);
            let dm = deepmimic::forward_kinematics(rf);
            for (j, &b) in body_ids.iter().enumerate() {
                let expected: DVec3 = y_up_to_z_up_vec(dm[j]);
                clip_worst = clip_worst.max((data.xpos[b] - expected).length());
            }
        }
        let (n_out, excess) = deepmimic_convert::count_out_of_range(&clip, &m, 1e-9);
        eprintln!(
            "{}: {} frames at {} Hz, loop {}, FK max error {:.2e} m, {} hinge values out of range (worst {:.3} rad)",
            clip.name, clip.num_frames(), clip.fps, clip.looping, clip_worst, n_out, excess
        );
        worst = worst.max(clip_worst);
    }
    assert!(worst < 1e-6, "FK disagreement {worst:e} m");
}

/// Loop flags, rates and cycle transforms of the converted clips: every clip but the kick
/// loops; the straight walks advance along x only and none turns (their heading mismatch
/// between first and last frame, up to 8°, is below the library's turn threshold).
#[test]
fn deepmimic_loops_rates_and_cycles() {
    let m = model();
    let mut rates = Vec::new();
    for path in all_clips() {
        let clip = deepmimic_convert::load(&path, &m).unwrap();
        let name = clip.name.clone();
        assert_eq!(clip.looping, name != "humanoid3d_kick", "{name}");
        rates.push((name.clone(), clip.fps));
        let lib = MotionLibrary::new(m.clone(), vec![(clip, 1.0)]).unwrap();
        let cyc = lib.cycle(0);
        assert_eq!(cyc.yaw, 0.0, "{name}");
        if name.contains("walk") {
            assert!(
                cyc.displacement[0] > 1.0 && cyc.displacement[1] == 0.0,
                "{name}: {cyc:?}"
            );
        }
    }
    let rate = |n: &str| rates.iter().find(|(k, _)| k == n).unwrap().1;
    assert_eq!(rate("humanoid3d_walk"), 30.0);
    assert_eq!(rate("humanoid3d_zombie_walk"), 60.0);
    assert_eq!(rate("humanoid3d_backflip"), 16.0);
    // DeepMimic's walk advances 1.23859 m per 1.267 s cycle.
    let walk = deepmimic_convert::load(&data_dir().join("deepmimic/humanoid3d_walk.txt"), &m);
    let lib = MotionLibrary::new(m.clone(), vec![(walk.unwrap(), 1.0)]).unwrap();
    assert!((lib.cycle(0).displacement[0] - 1.23859).abs() < 1e-12);
}
