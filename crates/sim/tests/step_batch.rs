//! The stepping contract: bit-identical batches for any thread count, no heap allocation per
//! step, and robustness under random PD targets.

mod common_models;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::model::Model;
use sim::{Batch, ControlMode, Data};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Counts allocations made on threads whose `COUNTING` flag is set (tests run in parallel, so
/// other threads' allocations must not count).
struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn counting_here() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting_here() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting_here() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn humanoid() -> Arc<Model> {
    let mut m =
        sim::mjcf::load_file(common_models::default_humanoid()).expect("default humanoid loads");
    m.opt.timestep = 1.0 / 120.0;
    Arc::new(m)
}

/// Random PD targets within the joint ranges, one row per env.
fn random_targets(model: &Model, rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n * model.nu());
    for _ in 0..n {
        for a in &model.actuators {
            let [lo, hi] = a.ctrl_range.unwrap_or([-1.0, 1.0]);
            out.push(rng.random_range(lo..=hi));
        }
    }
    out
}

fn perturbed_batch(model: &Arc<Model>, n: usize, seed: u64) -> Batch {
    let mut batch = Batch::new(model.clone(), n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for d in &mut batch.envs {
        for v in d.qd.iter_mut() {
            *v = rng.random_range(-0.5..0.5);
        }
    }
    batch
}

fn run_with_threads(threads: usize) -> Vec<Vec<u64>> {
    let model = humanoid();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut batch = perturbed_batch(&model, 24, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..60 {
            let ctrl = random_targets(&model, &mut rng, batch.len());
            batch.step(&ctrl, ControlMode::Native, 4);
        }
        batch
            .envs
            .iter()
            .map(|d| d.q.iter().chain(&d.qd).map(|v| v.to_bits()).collect())
            .collect()
    })
}

#[test]
fn batch_results_are_bit_identical_for_1_2_and_4_threads() {
    let one = run_with_threads(1);
    assert_eq!(one, run_with_threads(2));
    assert_eq!(one, run_with_threads(4));
}

#[test]
fn a_step_allocates_nothing() {
    let model = humanoid();
    let mut data = Data::new(&model);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let ctrl = random_targets(&model, &mut rng, 1);
    // Warm up (lying on the ground gives many contacts and limits).
    data.q[2] = 0.3;
    for _ in 0..200 {
        sim::step::step(&model, &mut data, &ctrl, ControlMode::Native, true);
    }
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    for _ in 0..200 {
        sim::step::step(&model, &mut data, &ctrl, ControlMode::Native, true);
    }
    COUNTING.with(|c| c.set(false));
    assert!(
        !data.contacts.is_empty(),
        "the test should exercise contacts"
    );
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "heap allocations during steps"
    );
}

/// Kinetic energy ½ q̇ᵀ M q̇ (J), with the mass matrix of the last step (`qm_diag`, `qm_tree`).
fn kinetic_energy(model: &Model, data: &Data) -> f64 {
    let mut m_qd = vec![0.0; model.nv];
    sim::crba::mass_matrix_times(model, &data.qm_diag, &data.qm_tree, &data.qd, &mut m_qd);
    0.5 * data.qd.iter().zip(&m_qd).map(|(v, m)| v * m).sum::<f64>()
}

#[test]
fn random_pd_targets_for_1000_episodes_stay_healthy() {
    // 1,000 episodes × 10 s at 120 Hz, new random targets at 30 Hz.
    let model = humanoid();
    let episodes = 1000;
    let steps = 1200;
    let mut batch = perturbed_batch(&model, episodes, 17);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut deepest: f64 = 0.0;
    let mut max_energy: f64 = 0.0;
    for _ in 0..steps / 4 {
        let ctrl = random_targets(&model, &mut rng, episodes);
        batch.step(&ctrl, ControlMode::Native, 4);
        for d in &batch.envs {
            for c in &d.contacts {
                deepest = deepest.max(-c.dist);
            }
            max_energy = max_energy.max(kinetic_energy(&model, d));
        }
    }
    let bad: u64 = batch.envs.iter().map(|d| d.bad_state_count).sum();
    assert_eq!(bad, 0, "envs went non-finite or ran away");
    assert!(batch
        .envs
        .iter()
        .all(|d| d.q.iter().chain(&d.qd).all(|v| v.is_finite())));
    assert!(deepest < 0.05, "penetration {deepest:.4} m");
    // A 45 kg body at 10 m/s has 2.25 kJ: far beyond anything PD targets can inject.
    assert!(
        max_energy < 2.5e3,
        "kinetic energy reached {max_energy:.1} J"
    );
    eprintln!("deepest penetration {deepest:.5} m, max kinetic energy {max_energy:.1} J");
}

#[test]
fn a_non_finite_control_never_poisons_the_state() {
    let model = humanoid();
    let mut data = Data::new(&model);
    let mut ctrl = vec![0.0; model.nu()];
    ctrl[3] = f64::NAN;
    ctrl[4] = f64::INFINITY;
    for _ in 0..50 {
        sim::step::step(&model, &mut data, &ctrl, ControlMode::Native, true);
    }
    assert!(data.q.iter().chain(&data.qd).all(|v| v.is_finite()));
}

#[test]
fn a_runaway_state_is_flagged_restored_and_counted() {
    let model = humanoid();
    let mut data = Data::new(&model);
    let ctrl = vec![0.0; model.nu()];
    data.qd[10] = 1e9;
    let before = data.q.clone();
    sim::step::step(&model, &mut data, &ctrl, ControlMode::Native, true);
    assert!(data.bad_state);
    assert_eq!(data.bad_state_count, 1);
    assert_eq!(data.q, before);
    assert!(data.qd.iter().all(|v| *v == 0.0));
    data.q[5] = f64::NAN;
    data.bad_state = false;
    sim::step::step(&model, &mut data, &ctrl, ControlMode::Native, true);
    assert!(data.bad_state);
    assert_eq!(data.bad_state_count, 2);
}
