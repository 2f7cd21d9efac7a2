//! Motion library: interpolation, velocities, loops, weights, resampling, manifests, errors.

mod common;

use common::data_dir;
use glam::{DQuat, DVec3};
use motion::clip::Clip;
use motion::manifest;
use motion::quat::{angle_between, exp, heading};
use motion::{ClipWeights, MotionError, MotionLibrary};
use sim::data::quat_from_q;
use sim::Model;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn model() -> Arc<Model> {
    Arc::new(sim::mjcf::load_file(repo().join("models/amp_humanoid.xml")).unwrap())
}

/// The DeepMimic walk as manifests load it (root height fitted to the floor).
fn walk_lib(m: &Arc<Model>) -> MotionLibrary {
    let path = data_dir().join("deepmimic/humanoid3d_walk.txt");
    let (clip, _) = motion::deepmimic_convert::load_on_ground(&path, m).unwrap();
    MotionLibrary::new(m.clone(), vec![(clip, 1.0)]).unwrap()
}

fn state(lib: &MotionLibrary, c: usize, t: f64) -> (Vec<f64>, Vec<f64>) {
    let m = lib.model();
    let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
    lib.state_at(c, t, &mut q, &mut qd);
    (q, qd)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// At frame times the library returns the frames exactly (to rounding of t·fps).
#[test]
fn interpolation_at_frame_times_equals_frames() {
    let m = model();
    for lib in [
        walk_lib(&m),
        motion::default_clip::library(m.clone()).unwrap(),
    ] {
        let c = lib.clip(0);
        for i in 0..c.num_frames() {
            let (q, qd) = state(&lib, 0, i as f64 / c.fps);
            let want = if c.looping && i == c.num_frames() - 1 {
                // t = D is time 0 of the next cycle: frame 0 advanced by one cycle.
                continue;
            } else {
                c.frame(i)
            };
            assert!(max_abs_diff(&q, want) < 1e-12, "{} frame {i}", c.name);
            let v = &lib.frame_velocities_of(0)[i * m.nv..(i + 1) * m.nv];
            assert!(max_abs_diff(&qd, v) < 1e-9, "{} frame {i} velocity", c.name);
        }
    }
}

/// Halfway between frames, rotations are the slerp of the frames' rotations (hinge triples
/// included), up to clamping to the joint range.
#[test]
fn interpolation_slerps_hinge_triples() {
    let m = model();
    let lib = walk_lib(&m);
    let c = lib.clip(0);
    let mut da = sim::Data::new(&m);
    let mut db = sim::Data::new(&m);
    let mut dm = sim::Data::new(&m);
    for i in 0..c.num_frames() - 1 {
        da.q.copy_from_slice(c.frame(i));
        db.q.copy_from_slice(c.frame(i + 1));
        let (q, _) = state(&lib, 0, (i as f64 + 0.5) / c.fps);
        dm.q.copy_from_slice(&q);
        for d in [&mut da, &mut db, &mut dm] {
            sim::kinematics::forward_kinematics(&m, d);
        }
        for b in 1..m.nbody() {
            let p = m.bodies[b].parent;
            let la = da.xquat[p].conjugate() * da.xquat[b];
            let lb = db.xquat[p].conjugate() * db.xquat[b];
            let lm = dm.xquat[p].conjugate() * dm.xquat[b];
            let want = la.slerp(lb, 0.5);
            assert!(
                angle_between(lm, want) < 1e-9,
                "frame {i} body {}",
                m.bodies[b].name
            );
        }
    }
}

/// Worst differences over a cycle between the positions and the integral of the velocities:
/// hinges and root position by the trapezoid rule, the root orientation by composing
/// exp(ω_body dt) (joints rad, root m, root rotation rad).
fn integration_errors(lib: &MotionLibrary, t0: f64, t1: f64) -> (f64, f64, f64) {
    let m = lib.model();
    let steps = 4000;
    let h = (t1 - t0) / steps as f64;
    let (q0, mut v_prev) = state(lib, 0, t0);
    let mut q_int = q0.clone();
    let mut rot = quat_from_q(&q0, 3);
    let (mut wj, mut wp, mut wr): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 1..=steps {
        let t = t0 + k as f64 * h;
        let (q, v) = state(lib, 0, t.min(t1 - 1e-12));
        for i in 0..3 {
            q_int[i] += 0.5 * h * (v_prev[i] + v[i]);
        }
        let w = DVec3::new(v_prev[3] + v[3], v_prev[4] + v[4], v_prev[5] + v[5]) * 0.5;
        rot = (rot * exp(w * h)).normalize();
        for j in 6..m.nv {
            q_int[j + 1] += 0.5 * h * (v_prev[j] + v[j]);
        }
        v_prev = v;
        if k % 100 == 0 {
            for j in 7..m.nq {
                wj = wj.max((q_int[j] - q[j]).abs());
            }
            wp = wp.max(max_abs_diff(&q_int[..3], &q[..3]));
            wr = wr.max(angle_between(rot, quat_from_q(&q, 3)));
        }
    }
    (wj, wp, wr)
}

/// A smooth synthetic loop over 1 s (every hinge and the root orientation sinusoidal, the root
/// moving forward), `n − 1` frame intervals.
fn smooth_loop(m: &Arc<Model>, n: usize) -> MotionLibrary {
    let mut frames = Vec::new();
    for f in 0..n {
        let w = std::f64::consts::TAU * f as f64 / (n - 1) as f64;
        let mut q = m.qpos0.clone();
        q[0] = 0.8 * f as f64 / (n - 1) as f64;
        q[2] = 0.9 + 0.02 * (2.0 * w).cos();
        let r = DQuat::from_rotation_z(0.2 * w.sin()) * DQuat::from_rotation_x(0.1 * w.cos());
        sim::data::quat_to_q(r, &mut q, 3);
        for (k, v) in q.iter_mut().enumerate().skip(7) {
            *v = 0.3 * (w + k as f64).sin();
        }
        frames.extend_from_slice(&q);
    }
    let clip = Clip {
        name: format!("smooth{n}"),
        fps: (n - 1) as f64,
        nq: m.nq,
        nv: m.nv,
        frames,
        looping: true,
    };
    MotionLibrary::new(m.clone(), vec![(clip, 1.0)]).unwrap()
}

/// Velocities integrate back to the positions: on a smooth loop within the scheme's O(h²)
/// accuracy (and 4× better at twice the rate), on the real clips within stated bounds.
#[test]
fn velocities_integrate_back() {
    let m = model();
    let e30 = integration_errors(&smooth_loop(&m, 31), 0.0, 1.0);
    let e60 = integration_errors(&smooth_loop(&m, 61), 0.0, 1.0);
    eprintln!("smooth loop, 30 Hz: {e30:?}; 60 Hz: {e60:?} (joints rad, root m, rotation rad)");
    assert!(e30.0 < 1e-2 && e30.1 < 3e-3 && e30.2 < 5e-3, "{e30:?}");
    assert!(
        e60.0 < e30.0 / 3.0 && e60.1 < e30.1 / 3.0 && e60.2 < e30.2 / 3.0,
        "{e60:?}"
    );
    // DeepMimic's walk is integrated between its second and second-to-last frames: its loop is
    // not closed (the last frame is up to 0.24 rad from the first), so no velocity can be both
    // continuous across the seam and consistent with both sides of it. At its 30 Hz rate the
    // central differences integrate back to within about h²·|q̈| at the ends (0.11 rad for the
    // knee swing), the O(h²) accuracy shown on the smooth loop.
    for (lib, tol, interior) in [
        (
            motion::default_clip::library(m.clone()).unwrap(),
            (5e-2, 2e-3, 2e-3),
            false,
        ),
        (walk_lib(&m), (0.15, 1e-2, 5e-2), true),
    ] {
        let c = lib.clip(0);
        let (t0, t1) = if interior {
            (1.0 / c.fps, c.duration() - 1.0 / c.fps)
        } else {
            (0.0, c.duration())
        };
        let e = integration_errors(&lib, t0, t1);
        eprintln!("{}: {e:?}", lib.clip(0).name);
        assert!(
            e.0 < tol.0 && e.1 < tol.1 && e.2 < tol.2,
            "{}: {e:?}",
            lib.clip(0).name
        );
    }
}

/// The default clip loops seamlessly (position and velocity), with the root advanced by one
/// stride per cycle; DeepMimic's walk loops with its root advanced by the same displacement.
#[test]
fn looping_continuity_and_cycle_shift() {
    let m = model();
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let d = lib.clip(0).duration();
    for n in [1.0, 2.0, 5.0] {
        let e = 1e-7;
        let (qa, va) = state(&lib, 0, n * d - e);
        let (qb, vb) = state(&lib, 0, n * d + e);
        assert!(max_abs_diff(&qa, &qb) < 1e-5, "q jumps at cycle {n}");
        assert!(max_abs_diff(&va, &vb) < 1e-3, "qd jumps at cycle {n}");
    }
    for lib in [lib, walk_lib(&m)] {
        let cyc = *lib.cycle(0);
        let d = lib.clip(0).duration();
        assert_eq!(cyc.yaw, 0.0, "straight walks do not turn");
        for t in [0.1, 0.37 * d] {
            let (q1, v1) = state(&lib, 0, t);
            let (q2, v2) = state(&lib, 0, t + 3.0 * d);
            assert!((q2[0] - q1[0] - 3.0 * cyc.displacement[0]).abs() < 1e-9);
            assert!((q2[1] - q1[1] - 3.0 * cyc.displacement[1]).abs() < 1e-9);
            assert!(max_abs_diff(&q1[2..], &q2[2..]) < 1e-9);
            assert!(max_abs_diff(&v1, &v2) < 1e-9);
        }
    }
}

/// A clip that turns 90° per cycle: after 4 cycles the state is back to its heading, rotated
/// consistently in between (position, orientation and world velocity).
#[test]
fn turning_loop_applies_heading() {
    let m = model();
    let nq = m.nq;
    let frames = 11;
    let mut data = Vec::with_capacity(frames * nq);
    for f in 0..frames {
        let s = f as f64 / (frames - 1) as f64;
        let mut q = m.qpos0.clone();
        // Quarter circle of radius 1 about the origin, heading along the tangent.
        let a = s * std::f64::consts::FRAC_PI_2;
        q[0] = a.sin();
        q[1] = 1.0 - a.cos();
        let r = DQuat::from_rotation_z(a);
        sim::data::quat_to_q(r, &mut q, 3);
        data.extend_from_slice(&q);
    }
    let clip = Clip {
        name: "turn".into(),
        fps: 10.0,
        nq,
        nv: m.nv,
        frames: data,
        looping: true,
    };
    let lib = MotionLibrary::new(m.clone(), vec![(clip, 1.0)]).unwrap();
    assert!((lib.cycle(0).yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    for t in [0.2, 0.5, 0.7] {
        let (q0, v0) = state(&lib, 0, t);
        let (q4, v4) = state(&lib, 0, t + 4.0);
        assert!(
            max_abs_diff(&q0[..3], &q4[..3]) < 1e-9,
            "4 quarter turns close the circle"
        );
        assert!(max_abs_diff(&v0, &v4) < 1e-9);
        let (q1, v1) = state(&lib, 0, t + 1.0);
        let h0 = heading(quat_from_q(&q0, 3));
        let h1 = heading(quat_from_q(&q1, 3));
        assert!((motion::quat::wrap_angle(h1 - h0) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        // On the circle of radius 1 about (0, 1).
        assert!(((q1[0]).hypot(q1[1] - 1.0) - 1.0).abs() < 1e-9);
        let speed0 = DVec3::new(v0[0], v0[1], v0[2]).length();
        let speed1 = DVec3::new(v1[0], v1[1], v1[2]).length();
        assert!((speed0 - speed1).abs() < 1e-9);
    }
}

#[test]
fn weights_and_sampling() {
    let m = model();
    let a = motion::default_clip::library(m.clone())
        .unwrap()
        .clip(0)
        .clone();
    let mut b = a.clone();
    b.name = "b".into();
    let lib = MotionLibrary::new(m.clone(), vec![(a, 1.0), (b, 3.0)]).unwrap();
    assert!((lib.weight(0) - 0.25).abs() < 1e-15 && (lib.weight(1) - 0.75).abs() < 1e-15);
    let n = 10_000;
    let picked_b = (0..n)
        .filter(|&i| lib.sample_clip((i as f64 + 0.5) / n as f64) == 1)
        .count();
    assert_eq!(picked_b, 7500);
    assert_eq!(lib.sample_clip(0.0), 0);
    assert_eq!(lib.sample_clip(0.999_999_999), 1);
    assert_eq!(lib.sample_clip(1.0), 1);
    assert_eq!(lib.sample_clip(f64::NAN), 0);
}

/// Fraction of `n` evenly spaced uniforms that draw each clip.
fn draw_shares(w: &ClipWeights, n: usize) -> Vec<f64> {
    let mut counts = vec![0usize; w.len()];
    for i in 0..n {
        counts[w.sample((i as f64 + 0.5) / n as f64)] += 1;
    }
    counts.iter().map(|&c| c as f64 / n as f64).collect()
}

#[test]
fn clip_weights_with_zeros_never_draw_those_clips() {
    let w = ClipWeights::new(&[0.0, 2.0, 0.0, 6.0, 0.0]).unwrap();
    assert_eq!(w.as_slice(), &[0.0, 0.25, 0.0, 0.75, 0.0]);
    assert_eq!(draw_shares(&w, 8_000), vec![0.0, 0.25, 0.0, 0.75, 0.0]);
    // The ends of [0, 1): no rounding residue reaches a zero-weight clip.
    assert_eq!(w.sample(0.0), 1);
    assert_eq!(w.sample(1.0 - f64::EPSILON), 3);
    assert_eq!(w.sample(1.0), 3);
    assert_eq!(w.sample(f64::NAN), 1);
}

#[test]
fn clip_weights_of_a_library_equal_its_sampling() {
    let m = model();
    let a = walk_lib(&m).clip(0).clone();
    let clips = [("a", 1.0), ("b", 3.0), ("c", 2.0)].map(|(name, w)| {
        (
            Clip {
                name: name.into(),
                ..a.clone()
            },
            w,
        )
    });
    let lib = MotionLibrary::new(m, clips.to_vec()).unwrap();
    let w = ClipWeights::new(&[1.0, 3.0, 2.0]).unwrap();
    assert_eq!(&w, lib.weights());
    for i in 0..1000 {
        let u = (i as f64 + 0.25) / 1000.0;
        assert_eq!(w.sample(u), lib.sample_clip(u));
    }
}

#[test]
fn bad_clip_weights_say_which_and_why() {
    assert!(ClipWeights::new(&[])
        .unwrap_err()
        .contains("no clip weights"));
    let e = ClipWeights::new(&[1.0, -0.5]).unwrap_err();
    assert!(e.contains("weight 1 is -0.5"), "{e}");
    let e = ClipWeights::new(&[f64::NAN, 1.0]).unwrap_err();
    assert!(e.contains("weight 0 is NaN"), "{e}");
    let e = ClipWeights::new(&[0.0, 0.0]).unwrap_err();
    assert!(e.contains("sum to 0"), "{e}");
    let e = ClipWeights::new(&[f64::MAX, f64::MAX]).unwrap_err();
    assert!(e.contains("sum to inf"), "{e}");
}

#[test]
fn bad_clips_and_weights_are_rejected_with_names() {
    let m = model();
    let good = motion::default_clip::library(m.clone())
        .unwrap()
        .clip(0)
        .clone();
    let err = |clips: Vec<(Clip, f64)>| {
        MotionLibrary::new(m.clone(), clips)
            .unwrap_err()
            .to_string()
    };
    assert!(err(vec![]).contains("at least one clip"));
    let e = err(vec![(good.clone(), 0.0)]);
    assert!(e.contains("default_walk") && e.contains("weight"), "{e}");
    let e = err(vec![(good.clone(), f64::NAN)]);
    assert!(e.contains("weight"), "{e}");
    let mut short = good.clone();
    short.nq = 30;
    let e = err(vec![(short, 1.0)]);
    assert!(e.contains("nq = 30") && e.contains("35"), "{e}");
    let mut nan = good.clone();
    nan.frames[5 * nan.nq + 9] = f64::NAN;
    let e = err(vec![(nan, 1.0)]);
    assert!(e.contains("frame 5") && e.contains("value 9"), "{e}");
    let mut ragged = good;
    ragged.frames.pop();
    assert!(err(vec![(ragged, 1.0)]).contains("multiple of nq"));
}

#[test]
fn non_looping_clips_clamp_and_resampling_keeps_duration() {
    let m = model();
    let path = data_dir().join("deepmimic/humanoid3d_kick.txt");
    let clip = motion::deepmimic_convert::load(&path, &m).unwrap();
    assert!(!clip.looping);
    let lib = MotionLibrary::new(m.clone(), vec![(clip, 1.0)]).unwrap();
    let c = lib.clip(0);
    let d = c.duration();
    assert_eq!(state(&lib, 0, -1.0).0, c.frame(0));
    assert_eq!(state(&lib, 0, d + 5.0).0, c.frame(c.num_frames() - 1));
    let r = lib.resampled_clip(0, 30.0).unwrap();
    assert!((r.duration() - d).abs() < 1e-12);
    assert!((r.fps - 30.0).abs() < 0.5);
    for i in 0..r.num_frames() {
        let (q, _) = state(&lib, 0, (i as f64 / r.fps).min(d));
        assert!(max_abs_diff(&q, r.frame(i)) < 1e-9, "resampled frame {i}");
    }
    let lib30 = lib.resample(30.0).unwrap();
    assert_eq!(lib30.clip(0).num_frames(), r.num_frames());
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motion-manifest-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The shipped datasets load: `walk` (3 walking clips), `all` (10 clips), `default`.
#[test]
fn shipped_datasets_load() {
    let m = model();
    let _ = data_dir();
    let walk =
        motion::manifest::load_library(&repo().join("datasets/walk.yaml"), m.clone()).unwrap();
    let names: Vec<&str> = (0..walk.num_clips())
        .map(|i| walk.clip(i).name.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "humanoid3d_walk",
            "humanoid3d_stealthy_walk",
            "humanoid3d_zombie_walk"
        ]
    );
    let all = motion::manifest::load_library(&repo().join("datasets/all.yaml"), m.clone()).unwrap();
    assert_eq!(all.num_clips(), 10);
    let total: f64 = (0..all.num_clips()).map(|i| all.weight(i)).sum();
    assert!((total - 1.0).abs() < 1e-12);
    let def =
        motion::manifest::load_library(&repo().join("datasets/default.yaml"), m.clone()).unwrap();
    assert_eq!(def.clip(0).name, "default_walk");
}

#[test]
fn manifest_ranges_rates_and_variables() {
    let m = model();
    let dir = tmp_dir("ok");
    let shared = data_dir();
    let text = format!(
        "vars:\n  DATA: {}\nfps: 30\nclips:\n  - file: ${{DATA}}/deepmimic/humanoid3d_walk.txt\n    weight: 2\n    start: 0.2\n    end: 0.8\n    name: part\n  - file: builtin:default_walk\n",
        shared.display()
    );
    let p = write(&dir, "m.yaml", &text);
    let lib = motion::manifest::load_library(&p, m.clone()).unwrap();
    let part = lib.clip(0);
    assert_eq!(part.name, "part");
    assert!(!part.looping, "a time range is not a loop unless asked");
    assert!((part.duration() - 0.6).abs() < 1e-12);
    assert!((part.fps - 30.0).abs() < 1e-9);
    assert!((lib.weight(0) - 2.0 / 3.0).abs() < 1e-12);
    assert!(lib.clip(1).looping && (lib.clip(1).fps - 30.0).abs() < 0.5);
    // The cut clip's frame 0 is the walk at 0.2 s.
    let whole = walk_lib(&m);
    let (q, _) = state(&whole, 0, 0.2);
    assert!(max_abs_diff(&q, part.frame(0)) < 1e-12);
}

#[test]
fn manifest_errors_name_file_and_line() {
    let m = model();
    let dir = tmp_dir("bad");
    let cases: [(&str, &str, &str); 8] = [
        (
            "syntax.yaml",
            "clips:\n  - file: a.txt\n   weight: [\n",
            "syntax.yaml:",
        ),
        (
            "unknown.yaml",
            "clips:\n  - file: a.txt\n    wieght: 1\n",
            "wieght",
        ),
        (
            "weight.yaml",
            "clips:\n  - file: builtin:default_walk\n  - file: b.txt\n    weight: -1\n",
            "weight.yaml:3: weight -1",
        ),
        (
            "var.yaml",
            "clips:\n  - file: ${NOPE_NOT_SET}/x.txt\n",
            "var.yaml:2: unknown variable ${NOPE_NOT_SET}",
        ),
        ("bvh.yaml", "clips:\n  - file: x.bvh\n", "x.bvh"),
        (
            "amc.yaml",
            "clips:\n  - file: x.amc\n",
            "needs its skeleton",
        ),
        (
            "missing.yaml",
            "clips:\n  - file: does_not_exist.txt\n",
            "does_not_exist.txt",
        ),
        ("empty.yaml", "clips: []\n", "no clips"),
    ];
    for (name, text, want) in cases {
        let p = write(&dir, name, text);
        let e = motion::manifest::load_library(&p, m.clone()).unwrap_err();
        let s = e.to_string();
        assert!(s.contains(want), "{name}: {s}");
        assert!(!s.contains('\n'), "{name}: one line: {s}");
    }
    let e = motion::manifest::load_library(&dir.join("nope.yaml"), m.clone()).unwrap_err();
    assert!(matches!(e, MotionError::Io { .. }));
    assert!(manifest::parse("clips:\n  - file: a\n", Path::new("x")).is_ok());
}

#[test]
fn default_walk_rejects_other_models() {
    let text = r#"<mujoco><worldbody><body name="pelvis"><freejoint/>
        <geom type="sphere" size="0.1"/></body></worldbody></mujoco>"#;
    let m = Arc::new(sim::mjcf::load_str(text, "tiny.xml", None).unwrap());
    let e = motion::default_clip::library(m).unwrap_err().to_string();
    assert!(e.contains("has no"), "{e}");
}

#[test]
fn manifest_with_a_relative_path_resolves_its_variables_once() {
    // The repository's walk manifest, named relative to the working directory (the crate's
    // folder under `cargo test`): its ${SHARED_DATA} default is relative to the manifest.
    if std::env::var_os("SHARED_DATA").is_some() {
        return; // the environment variable replaces the default under test
    }
    let cwd = std::env::current_dir().unwrap();
    let absolute = repo().join("datasets/walk.yaml");
    let relative = pathdiff(&absolute, &cwd);
    assert!(relative.is_relative(), "{relative:?}");
    let lib = manifest::load_library(&relative, model()).unwrap();
    assert_eq!(lib.num_clips(), 3);
}

/// `path` relative to `base` (both absolute, `base` an ancestor chain apart).
fn pathdiff(path: &Path, base: &Path) -> PathBuf {
    let path = path.canonicalize().unwrap();
    let base = base.canonicalize().unwrap();
    let common = path
        .components()
        .zip(base.components())
        .take_while(|(a, b)| a == b)
        .count();
    let mut out = PathBuf::new();
    for _ in base.components().skip(common) {
        out.push("..");
    }
    for c in path.components().skip(common) {
        out.push(c);
    }
    out
}

#[test]
fn manifest_retargets_mocap_clips_and_grounds_deepmimic_clips() {
    let m = model();
    let cmu =
        motion::manifest::load_library(&repo().join("datasets/cmu_walk.yaml"), m.clone()).unwrap();
    assert_eq!(cmu.num_clips(), 2);
    let walk =
        motion::manifest::load_library(&repo().join("datasets/walk.yaml"), m.clone()).unwrap();
    // Every DeepMimic walk frame keeps its feet out of the floor (to 1 mm) and touches it
    // (lowest foot point within 3 cm of z = 0), as fitted by load_on_ground.
    let mut data = sim::Data::new(&m);
    let feet = [
        m.body_id("left_foot").unwrap(),
        m.body_id("right_foot").unwrap(),
    ];
    let mut pts = Vec::new();
    for c in 0..walk.num_clips() {
        let clip = walk.clip(c);
        let mut lowest = f64::INFINITY;
        for f in 0..clip.num_frames() {
            let z = motion::retarget::ground::lowest_foot_point(
                &m,
                &mut data,
                clip.frame(f),
                &feet,
                &mut pts,
            );
            assert!(
                z > -1e-3,
                "{}: frame {f} puts a foot {z} m into the floor",
                clip.name
            );
            lowest = lowest.min(z);
        }
        assert!(
            lowest < 0.03,
            "{}: feet never reach the floor ({lowest})",
            clip.name
        );
    }
}
