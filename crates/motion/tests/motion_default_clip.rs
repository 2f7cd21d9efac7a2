//! The generated default walking clip: speed, foot penetration, foot skating, looping.

use glam::DVec3;
use motion::default_clip;
use motion::{MotionError, MotionLibrary};
use sim::model::GeomKind;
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
    let lib = motion::default_clip::library(m.clone()).unwrap();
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

/// Foot contact quality of a clip, measured with the model's forward kinematics over the corners
/// of the foot boxes (bodies `right_foot` and `left_foot`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct FootStats {
    /// Mean horizontal root speed over the measured span, m/s.
    pub speed: f64,
    /// Deepest corner below the ground (z = 0), m (0 if none).
    pub max_penetration: f64,
    /// Largest / mean horizontal speed of corners in contact (height ≤ `contact_height` at both
    /// ends of a sample interval), m/s.
    pub max_skating: f64,
    pub mean_skating: f64,
    /// Lowest corner of a foot none of whose corners is in contact, m (foot clearance in swing).
    pub min_swing_clearance: f64,
}

/// Measures [`FootStats`] of clip `clip` of `lib` over `[0, span]` s, sampled with
/// [`MotionLibrary::state_at`] at `rate` Hz (speeds by finite differences between samples).
fn foot_stats(
    lib: &MotionLibrary,
    clip: usize,
    span: f64,
    rate: f64,
    contact_height: f64,
) -> Result<FootStats, MotionError> {
    let model = lib.model();
    let mut corners_local = Vec::new();
    for name in ["right_foot", "left_foot"] {
        let b = model
            .body_id(name)
            .ok_or_else(|| model_error(model, format!("has no body {name:?} (default walk)")))?;
        let g = model
            .geoms
            .iter()
            .find(|g| g.body == b && g.kind == GeomKind::Box)
            .ok_or_else(|| model_error(model, format!("{name} has no box geom")))?;
        for i in 0..8 {
            let sgn = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            let c = g.pos + g.quat * (g.size * DVec3::new(sgn(1), sgn(2), sgn(4)));
            corners_local.push((b, c));
        }
    }
    let mut data = sim::Data::new(model);
    let mut qd = vec![0.0; model.nv];
    let steps = (span * rate).round() as usize;
    let dt = span / steps as f64;
    let mut prev: Vec<DVec3> = Vec::new();
    let mut stats = FootStats {
        min_swing_clearance: f64::INFINITY,
        ..Default::default()
    };
    let (mut sum, mut count) = (0.0, 0usize);
    let mut root0 = DVec3::ZERO;
    for k in 0..=steps {
        let t = k as f64 * dt;
        let mut q = std::mem::take(&mut data.q);
        lib.state_at(clip, t, &mut q, &mut qd);
        data.q = q;
        sim::kinematics::forward_kinematics(model, &mut data);
        let cur: Vec<DVec3> = corners_local
            .iter()
            .map(|&(b, c)| data.xpos[b] + data.xmat[b] * c)
            .collect();
        let root = data.xpos[1];
        if k == 0 {
            root0 = root;
        } else if k == steps {
            stats.speed = (root - root0).truncate().length() / span;
        }
        for foot in 0..2 {
            let cs = &cur[foot * 8..foot * 8 + 8];
            if cs.iter().all(|c| c.z > contact_height) {
                let low = cs.iter().map(|c| c.z).fold(f64::INFINITY, f64::min);
                stats.min_swing_clearance = stats.min_swing_clearance.min(low);
            }
        }
        for (i, c) in cur.iter().enumerate() {
            stats.max_penetration = stats.max_penetration.max(-c.z);
            if k > 0 && c.z <= contact_height && prev[i].z <= contact_height {
                let v = (c.truncate() - prev[i].truncate()).length() / dt;
                stats.max_skating = stats.max_skating.max(v);
                sum += v;
                count += 1;
            }
        }
        prev = cur;
    }
    stats.mean_skating = if count > 0 { sum / count as f64 } else { 0.0 };
    Ok(stats)
}

fn model_error(model: &sim::Model, message: String) -> MotionError {
    MotionError::Model {
        model: model.name.clone(),
        message,
    }
}
