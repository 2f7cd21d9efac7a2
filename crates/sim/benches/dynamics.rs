//! Criterion benches of the dynamics stages on the project's default humanoid
//! (`models/amp_humanoid.xml`: 15 bodies, free root + 28 hinges, nq 35, nv 34), at one fixed
//! random state (seeded), with `black_box` inputs and outputs.
//!
//! Group "dynamics"; what each bench times, per iteration (every bench first copies the
//! state `q`, `q̇` (and `τ` or `q̈` where used) into `Data`, 35 + 34 floats):
//! - `fk`: forward kinematics (`kinematics::forward_kinematics`: poses, COMs, world inertias,
//!   joint axes, motion subspace `S`, dof inertias);
//! - `rnea`: FK + link velocities (`velocity::compute_velocities`) + RNEA
//!   (`rnea::inverse_dynamics` with a given `q̈`, gravity on);
//! - `crba`: FK + CRBA (`crba::mass_matrix`; CRBA needs no velocities);
//! - `aba`: FK + velocities + ABA (`aba::forward_dynamics` with a given `τ`);
//! - `crba_cholesky`: FK + CRBA + `Lᵀ D L` factorisation (`crba::factor_mass_matrix`) + one
//!   solve (`crba::solve_mass_matrix`) of `M x = τ`;
//! - `smooth_forward`: `forward::forward_dynamics_aba` = FK + velocities + passive forces
//!   (springs, dampers) + ABA with `τ = qfrc_applied + qfrc_passive + qfrc_actuator`.
//!
//! Run: `cargo bench -p sim --bench dynamics` (short: 50 samples, 2 s of measurement each).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::model::JointKind;
use sim::{aba, crba, forward, kinematics, rnea, velocity, Data, Model};
use std::path::Path;
use std::time::Duration;

fn model_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml")
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A fixed random state: root at 1 m with a random orientation, hinges uniform in ±0.8 rad,
/// q̇ ~ N(0, 1), q̈ ~ N(0, 1), τ ~ N(0, 10²).
struct State {
    q: Vec<f64>,
    qd: Vec<f64>,
    qacc: Vec<f64>,
    tau: Vec<f64>,
}

fn random_state(model: &Model) -> State {
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let mut q = model.qpos0.clone();
    for j in &model.joints {
        let a = j.qpos_adr;
        match j.kind {
            JointKind::Free => {
                q[a] = 0.1 * normal(&mut rng);
                q[a + 1] = 0.1 * normal(&mut rng);
                q[a + 2] = 1.0;
                let v: Vec<f64> = (0..4).map(|_| normal(&mut rng)).collect();
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                for k in 0..4 {
                    q[a + 3 + k] = v[k] / n;
                }
            }
            JointKind::Ball => {
                let v: Vec<f64> = (0..4).map(|_| normal(&mut rng)).collect();
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                for k in 0..4 {
                    q[a + k] = v[k] / n;
                }
            }
            JointKind::Hinge | JointKind::Slide => q[a] += rng.random_range(-0.8..0.8),
        }
    }
    let nv = model.nv;
    State {
        q,
        qd: (0..nv).map(|_| normal(&mut rng)).collect(),
        qacc: (0..nv).map(|_| normal(&mut rng)).collect(),
        tau: (0..nv).map(|_| 10.0 * normal(&mut rng)).collect(),
    }
}

fn set_state(data: &mut Data, s: &State) {
    data.q.copy_from_slice(black_box(&s.q));
    data.qd.copy_from_slice(black_box(&s.qd));
}

fn dynamics(c: &mut Criterion) {
    let path = model_path();
    let model = sim::mjcf::load_file(&path)
        .unwrap_or_else(|e| panic!("cannot load {}: {e}", path.display()));
    let s = random_state(&model);
    let mut data = Data::new(&model);
    let mut tau_out = vec![0.0; model.nv];
    let mut x = vec![0.0; model.nv];

    let mut group = c.benchmark_group("dynamics");

    group.bench_function("fk", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            kinematics::forward_kinematics(&model, &mut data);
            black_box(&data.cdof);
        })
    });

    group.bench_function("rnea", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            kinematics::forward_kinematics(&model, &mut data);
            velocity::compute_velocities(&model, &mut data);
            rnea::inverse_dynamics(
                &model,
                &mut data,
                Some(black_box(&s.qacc)),
                true,
                &mut tau_out,
            );
            black_box(&tau_out);
        })
    });

    group.bench_function("crba", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            kinematics::forward_kinematics(&model, &mut data);
            crba::mass_matrix(&model, &mut data);
            black_box(&data.qm);
        })
    });

    group.bench_function("aba", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            kinematics::forward_kinematics(&model, &mut data);
            velocity::compute_velocities(&model, &mut data);
            aba::forward_dynamics(&model, &mut data, black_box(&s.tau));
            black_box(&data.qacc);
        })
    });

    group.bench_function("crba_cholesky", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            kinematics::forward_kinematics(&model, &mut data);
            crba::mass_matrix(&model, &mut data);
            let ok = crba::factor_mass_matrix(&model, &mut data);
            x.copy_from_slice(black_box(&s.tau));
            crba::solve_mass_matrix(&model, &data, &mut x);
            black_box((ok, &x));
        })
    });

    data.qfrc_applied.copy_from_slice(&s.tau);
    group.bench_function("smooth_forward", |b| {
        b.iter(|| {
            set_state(&mut data, &s);
            forward::forward_dynamics_aba(&model, &mut data);
            black_box(&data.qacc);
        })
    });

    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(50)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    targets = dynamics
}
criterion_main!(benches);
