//! The stepping contract: bit-identical batches for any thread count and against stepping each
//! env in its own `Data`, no heap allocation per step (alone or in a batch), and robustness
//! under random PD targets.

mod common_models;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::model::Model;
use sim::{Batch, Constraints, ControlMode, Data, State};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Counts allocations made on threads that have a counter set, into that counter (tests run in
/// parallel, so other threads' allocations must not count, and each test has its own counter).
struct CountingAllocator;

thread_local! {
    static COUNTER: Cell<Option<&'static AtomicUsize>> = const { Cell::new(None) };
}
static STEP_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static BATCH_ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

fn count_allocation() {
    if let Some(counter) = COUNTER.try_with(|c| c.get()).ok().flatten() {
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

fn count_here(counter: Option<&'static AtomicUsize>) {
    COUNTER.with(|c| c.set(counter));
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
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
/// One physics step with the actuators in their native mode and the constraints solved (what
/// the server steps).
fn step_native(model: &Model, data: &mut Data, ctrl: &[f64]) {
    sim::step::step(model, data, ctrl, ControlMode::Native, Constraints::Solved);
}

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

/// Bit patterns of everything a batch keeps per env.
fn state_bits(s: &State) -> Vec<u64> {
    let mut out: Vec<u64> = [s.time]
        .iter()
        .chain(&s.q)
        .chain(&s.qd)
        .chain(&s.qacc)
        .chain(&s.ctrl)
        .chain(s.warm_lambda.iter().flatten())
        .copied()
        .chain(
            s.contacts
                .iter()
                .flat_map(|c| [c.dist, c.pos.x, c.normal.z, c.friction]),
        )
        .map(|v| v.to_bits())
        .collect();
    out.extend(&s.warm_keys);
    out.extend([
        s.bad_state_count,
        s.contacts.len() as u64,
        s.solver_sweeps as u64,
        s.warm_started as u64,
        s.servo_newton_iterations as u64,
    ]);
    out
}

#[test]
fn batch_matches_each_env_stepped_in_its_own_data() {
    // One thread, so all envs share one workspace: anything a step read from its workspace's
    // past (another env's step) would show here. Falling and lying envs, then random PD
    // targets, with an env reset midway.
    let model = humanoid();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let n = 12;
    let mut batch = perturbed_batch(&model, n, 7);
    let mut own: Vec<Data> = batch
        .envs
        .iter()
        .map(|s| {
            let mut d = Data::new(&model);
            d.load_state(s);
            d
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for call in 0..50 {
        let ctrl = if call < 20 {
            vec![0.0; n * model.nu()]
        } else {
            random_targets(&model, &mut rng, n)
        };
        let mode = if call < 20 {
            ControlMode::Torque
        } else {
            ControlMode::Native
        };
        if call == 30 {
            batch.envs[3].reset(&model);
            own[3].reset(&model);
        }
        pool.install(|| batch.step(&ctrl, mode, 4));
        for (i, d) in own.iter_mut().enumerate() {
            for _ in 0..4 {
                sim::step::step(
                    &model,
                    d,
                    &ctrl[i * model.nu()..(i + 1) * model.nu()],
                    mode,
                    Constraints::Solved,
                );
            }
            let mut saved = State::new(&model);
            d.save_state(&mut saved);
            assert_eq!(
                state_bits(&batch.envs[i]),
                state_bits(&saved),
                "env {i} after call {call}"
            );
        }
    }
    assert!(batch.envs.iter().any(|s| !s.contacts.is_empty()));
}

#[test]
fn a_batch_step_allocates_nothing_after_the_first() {
    // Every allocation on the pool's threads counts, and on the calling thread while stepping.
    let model = humanoid();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .start_handler(|_| count_here(Some(&BATCH_ALLOCATIONS)))
        .build()
        .unwrap();
    let mut batch = perturbed_batch(&model, 16, 9);
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let ctrls: Vec<Vec<f64>> = (0..60)
        .map(|_| random_targets(&model, &mut rng, 16))
        .collect();
    pool.install(|| {
        for c in &ctrls[..30] {
            batch.step(c, ControlMode::Native, 4);
        }
    });
    BATCH_ALLOCATIONS.store(0, Ordering::SeqCst);
    count_here(Some(&BATCH_ALLOCATIONS));
    pool.install(|| {
        for c in &ctrls[30..] {
            batch.step(c, ControlMode::Native, 4);
        }
    });
    count_here(None);
    assert!(batch.envs.iter().any(|s| !s.contacts.is_empty()));
    assert_eq!(
        BATCH_ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "heap allocations during batch steps"
    );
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
        step_native(&model, &mut data, &ctrl);
    }
    STEP_ALLOCATIONS.store(0, Ordering::SeqCst);
    count_here(Some(&STEP_ALLOCATIONS));
    for _ in 0..200 {
        step_native(&model, &mut data, &ctrl);
    }
    count_here(None);
    assert!(
        !data.contacts.is_empty(),
        "the test should exercise contacts"
    );
    assert_eq!(
        STEP_ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "heap allocations during steps"
    );
}

/// Kinetic energy ½ q̇ᵀ M(q) q̇ (J) of `state`, with `data` as the workspace.
fn kinetic_energy(model: &Model, state: &State, data: &mut Data) -> f64 {
    data.load_state(state);
    sim::forward::position_velocity(model, data);
    sim::crba::mass_matrix_tree(model, data);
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
    let mut work = Data::new(&model);
    for _ in 0..steps / 4 {
        let ctrl = random_targets(&model, &mut rng, episodes);
        batch.step(&ctrl, ControlMode::Native, 4);
        for d in &batch.envs {
            for c in &d.contacts {
                deepest = deepest.max(-c.dist);
            }
            max_energy = max_energy.max(kinetic_energy(&model, d, &mut work));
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
        step_native(&model, &mut data, &ctrl);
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
    step_native(&model, &mut data, &ctrl);
    assert!(data.bad_state);
    assert_eq!(data.bad_state_count, 1);
    assert_eq!(data.q, before);
    assert!(data.qd.iter().all(|v| *v == 0.0));
    data.q[5] = f64::NAN;
    data.bad_state = false;
    step_native(&model, &mut data, &ctrl);
    assert!(data.bad_state);
    assert_eq!(data.bad_state_count, 2);
}
