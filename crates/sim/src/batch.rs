//! Many worlds at once: N envs sharing one `Arc<Model>`, stepped in parallel with rayon.
//!
//! Every env is stepped independently, so the results are bit-identical for any number of
//! threads.

use crate::actuation::ControlMode;
use crate::data::Data;
use crate::model::Model;
use crate::step::step;
use rayon::prelude::*;
use std::sync::Arc;

/// The most items per rayon task for `items` unequal items whose tasks need per-task setup
/// (such as scratch buffers): about 8 tasks per thread, so that an expensive item (a falling
/// env) cannot hold one thread long after the others ran out of work, while the setup stays a
/// few dozen times per call. Rayon's default split instead hands each thread runs of about
/// `items / (2 · threads)`.
pub fn balanced_task_len(items: usize) -> usize {
    (items / (8 * rayon::current_num_threads())).max(1)
}

/// A batch of envs on one model.
pub struct Batch {
    pub model: Arc<Model>,
    pub envs: Vec<Data>,
}

impl Batch {
    pub fn new(model: Arc<Model>, num_envs: usize) -> Self {
        let envs = (0..num_envs).map(|_| Data::new(&model)).collect();
        Batch { model, envs }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Steps every env `substeps` times with its row of `ctrl` (num_envs × nu, row-major),
    /// in parallel on the current rayon pool.
    pub fn step(&mut self, ctrl: &[f64], mode: ControlMode, substeps: usize) {
        let nu = self.model.nu();
        assert_eq!(
            ctrl.len(),
            nu * self.envs.len(),
            "ctrl must hold num_envs × nu values"
        );
        let model = &*self.model;
        // One env per rayon task: envs cost unequally (a falling env's solve takes 10–30 sweeps,
        // a resting one 1–2), and rayon's default split hands each thread runs of several envs,
        // so the last long run would leave the other threads idle until the call returns.
        if nu == 0 {
            self.envs.par_iter_mut().with_max_len(1).for_each(|d| {
                for _ in 0..substeps {
                    step(model, d, &[], mode, true);
                }
            });
            return;
        }
        self.envs
            .par_iter_mut()
            .zip(ctrl.par_chunks(nu))
            .with_max_len(1)
            .for_each(|(d, c)| {
                for _ in 0..substeps {
                    step(model, d, c, mode, true);
                }
            });
    }
}
