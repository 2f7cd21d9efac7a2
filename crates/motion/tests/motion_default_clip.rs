//! The generated default walking clip: speed, foot penetration, foot skating, looping.

use motion::default_clip::{self, foot_stats};
use motion::MotionLibrary;
use std::path::Path;
use std::sync::Arc;

fn model() -> Arc<sim::Model> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml");
    Arc::new(sim::mjcf::load_file(p).unwrap())
}

/// Speed 1.1–1.4 m/s, foot penetration ≤ 1 cm and skating ≤ 5 cm/s, measured with our FK on
/// the corners of the foot boxes over two cycles (the loop seam included) sampled at 240 Hz
/// through the library's interpolation. A corner is "in contact" when it is within 1 cm of the
/// ground at both ends of a sample interval (the numbers for 5 mm are printed too).
#[test]
fn default_walk_speed_penetration_skating() {
    let m = model();
    let lib = MotionLibrary::default_walk(m.clone()).unwrap();
    let c = lib.clip(0);
    assert!(c.looping);
    assert_eq!(c.fps, 60.0);
    let d = c.duration();
    let s = foot_stats(&lib, 0, 2.0 * d, 240.0, 0.01).unwrap();
    let s5 = foot_stats(&lib, 0, 2.0 * d, 240.0, 0.005).unwrap();
    eprintln!(
        "default walk: {} frames at {} Hz, cycle {d} s\n  contact band 1 cm: {s:?}\n  contact band 5 mm: {s5:?}",
        c.num_frames(),
        c.fps
    );
    assert!((1.1..=1.4).contains(&s.speed), "speed {} m/s", s.speed);
    assert!(
        s.max_penetration <= 0.01,
        "penetration {} m",
        s.max_penetration
    );
    assert!(s.max_skating <= 0.05, "skating {} m/s", s.max_skating);
    assert!(
        s.min_swing_clearance > 0.01,
        "swing foot clearance {} m",
        s.min_swing_clearance
    );
}

/// Every hinge stays inside its range, and the mid-swing knee follows the published curve up to
/// the extra flexion of the clearance lift.
#[test]
fn default_walk_is_inside_the_joint_ranges_and_follows_the_published_swing() {
    let m = model();
    let clip = default_clip::generate(&m).unwrap();
    let (n, worst) = motion::deepmimic_convert::count_out_of_range(&clip, &m, 1e-9);
    assert_eq!(n, 0, "{n} hinge values out of range (worst {worst} rad)");
    let p = default_clip::GaitParams::default();
    let curves = default_clip::GaitCurves::published();
    let knee = m.joints[m.joint_id("right_knee").unwrap()].qpos_adr;
    let mut worst: f64 = 0.0;
    for f in 0..clip.num_frames() {
        let u = f as f64 / (clip.num_frames() - 1) as f64;
        if (p.toe_off + p.early_swing..1.0 - p.late_swing).contains(&u) {
            worst = worst.max((clip.frame(f)[knee] - curves.knee.eval(u)).abs());
        }
    }
    eprintln!("mid-swing knee vs published: max difference {worst:.3} rad");
    assert!(
        worst < 0.3,
        "mid-swing knee differs from the published curve by {worst} rad"
    );
    // The fitted curves pass near their published key points (within 3°).
    for (pts, curve) in [
        (&default_clip::HIP_FLEXION_DEG[..], &curves.hip),
        (&default_clip::KNEE_FLEXION_DEG[..], &curves.knee),
        (&default_clip::ANKLE_DORSIFLEXION_DEG[..], &curves.ankle),
    ] {
        for &(pct, deg) in pts {
            let v = curve.eval(pct / 100.0).to_degrees();
            assert!((v - deg).abs() < 3.0, "{pct}%: {v:.1}° vs {deg}°");
        }
    }
}
