//! The hot paths allocate nothing: state_at, local/global features, frame summaries, the
//! sampler's pairs, windows and body positions, and the metrics. A counting global allocator
//! counts allocations made by this test's thread while counting is switched on.

use glam::{DQuat, DVec3};
use motion::features::FeatureConfig;
use motion::{metrics, ReferenceSampler};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::Arc;

struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    f();
    ON.with(|o| o.set(false));
    COUNT.with(|c| c.get())
}

#[test]
fn hot_paths_do_not_allocate() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml");
    let m = Arc::new(sim::mjcf::load_file(p).unwrap());
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    let mut s = ReferenceSampler::new(&lib, &cfg);
    let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
    let l = cfg.local_dim(&m);
    let mut pair = vec![0.0; 2 * l];
    let mut glob = vec![0.0; cfg.global_dim()];
    let mut pos = vec![DVec3::ZERO; m.nbody() - 1];
    let mut pos2 = vec![DVec3::ZERO; m.nbody() - 1];
    let rots = vec![DQuat::IDENTITY; m.nbody() - 1];
    let mut local = vec![0.0; l];
    let n = allocations(|| {
        for i in 0..200 {
            let u = (i as f64 * 0.618).fract();
            lib.state_at(0, 7.3 * u, &mut q, &mut qd);
            s.local_pair(&lib, &cfg, u, 1.0 - u, 1.0 / 30.0, &mut pair);
            s.global_window(&lib, &cfg, u, u, 1.0 / 30.0, &mut glob);
            s.body_positions(&lib, 0, u, &mut pos);
            s.body_positions(&lib, 0, u + 0.01, &mut pos2);
            let data = s.reference_data(&lib, 0, u);
            motion::local_features(&m, data, &cfg, &mut local);
            let _ = motion::frame_summary(&m, data, &cfg);
            let e = metrics::pose_error(&pos, &pos2)
                + metrics::global_mean_error(&pos, &pos2)
                + metrics::global_max_error(&pos, &pos2)
                + metrics::root_position_error(&pos, &pos2)
                + metrics::joint_rotation_error(&rots, &rots);
            assert!(e.is_finite());
        }
    });
    assert_eq!(n, 0, "{n} allocations on the hot paths");
    // The counter works.
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))), 1);
}
