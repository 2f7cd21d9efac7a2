//! The generated default walking clip: speed, foot penetration, foot skating, looping.

use motion::default_clip::{self, foot_stats};
use motion::MotionLibrary;
use std::path::Path;
use std::sync::Arc;

fn model() -> Arc<sim::Model> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml");
    Arc::new(sim::mjcf::load_file(p).unwrap())
}

#[test]
fn default_walk_speed_penetration_skating() {
    let m = model();
    let lib = MotionLibrary::default_walk(m.clone()).unwrap();
    let c = lib.clip(0);
    assert!(c.looping);
    let d = c.duration();
    let s = foot_stats(&lib, 0, 2.0 * d, 240.0, 0.01).unwrap();
    eprintln!(
        "default walk: {} frames at {} Hz, cycle {d} s: {s:?}",
        c.num_frames(),
        c.fps
    );
    let (n_out, worst) = motion::deepmimic_convert::count_out_of_range(c, &m, 1e-9);
    eprintln!("out of range: {n_out} worst {worst}");
    assert!((1.1..=1.4).contains(&s.speed), "speed {} m/s", s.speed);
    assert!(
        s.max_penetration <= 0.01,
        "penetration {} m",
        s.max_penetration
    );
    assert!(s.max_skating <= 0.05, "skating {} m/s", s.max_skating);
    let _ = default_clip::GaitParams::default();
}
