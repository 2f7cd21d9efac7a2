//! Motion-library sampling rate and feature cost, on the default humanoid and the generated
//! default walk (issue 4 §8):
//! - `sampling/global_window_x4096`: 4096 reference windows (k = 10 frames, dt = 1/30 s) → Φ_H,
//!   one batch as the server asks for discriminator samples (throughput: windows per second);
//! - `sampling/local_pair_x4096`: 4096 reference (Φ_L(s_t), Φ_L(s_t+dt)) pairs;
//! - `sampling/state_at`: one interpolated reference state (q, qd);
//! - `features/local_and_summary`: Φ_L and the frame summary of one env's state after a physics
//!   step (kinematics already done by the step), i.e. the feature cost per env per step;
//! - `features/fk_vel_local`: the same with forward kinematics and velocities included.
//!
//! Single-threaded: the server spreads envs over a rayon pool.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use motion::features::FeatureConfig;
use motion::{MotionLibrary, ReferenceSampler};
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

fn setup() -> (Arc<sim::Model>, MotionLibrary, FeatureConfig) {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml");
    let m = Arc::new(sim::mjcf::load_file(p).unwrap());
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    (m, lib, cfg)
}

fn bench(c: &mut Criterion) {
    let (m, lib, cfg) = setup();
    let dt = 1.0 / 30.0;
    let n = 4096;
    let mut sampler = ReferenceSampler::new(&lib, &cfg);
    let mut g = c.benchmark_group("sampling");
    g.throughput(Throughput::Elements(n as u64));
    let mut out = vec![0.0; cfg.global_dim()];
    g.bench_function("global_window_x4096", |b| {
        b.iter(|| {
            for i in 0..n {
                let u = (i as f64 * 0.618_034).fract();
                sampler.global_window(&lib, &cfg, u, 1.0 - u, dt, &mut out);
            }
            black_box(&out);
        })
    });
    let mut pair = vec![0.0; 2 * cfg.local_dim(&m)];
    g.bench_function("local_pair_x4096", |b| {
        b.iter(|| {
            for i in 0..n {
                let u = (i as f64 * 0.618_034).fract();
                sampler.local_pair(&lib, &cfg, u, 1.0 - u, dt, &mut pair);
            }
            black_box(&pair);
        })
    });
    g.finish();
    let mut g = c.benchmark_group("single");
    let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
    let mut t = 0.0;
    g.bench_function("state_at", |b| {
        b.iter(|| {
            t += 0.0137;
            lib.state_at(0, black_box(t), &mut q, &mut qd);
        })
    });
    let mut data = sim::Data::new(&m);
    lib.state_at(0, 0.3, &mut data.q, &mut data.qd);
    sim::kinematics::forward_kinematics(&m, &mut data);
    sim::velocity::compute_velocities(&m, &mut data);
    let mut local = vec![0.0; cfg.local_dim(&m)];
    g.bench_function("features_local_and_summary", |b| {
        b.iter(|| {
            motion::local_features(&m, black_box(&data), &cfg, &mut local);
            black_box(motion::frame_summary(&m, &data, &cfg))
        })
    });
    g.bench_function("features_fk_vel_local", |b| {
        b.iter_batched_ref(
            || data.clone(),
            |d| {
                sim::kinematics::forward_kinematics(&m, d);
                sim::velocity::compute_velocities(&m, d);
                motion::local_features(&m, d, &cfg, &mut local);
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
