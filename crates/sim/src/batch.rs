//! Many worlds at once: N envs sharing one `Arc<Model>`, stepped in parallel with rayon.
//!
//! Every env is stepped independently (a step reads nothing of its workspace from before it,
//! see [`crate::state`]), so the results are bit-identical for any number of threads and to
//! stepping each env in a `Data` of its own.

use crate::actuation::ControlMode;
use crate::constraint::Constraints;
use crate::data::Data;
use crate::model::Model;
use crate::state::State;
use crate::step::step;
use rayon::prelude::*;
use std::sync::{Arc, Mutex};

/// One `T` per thread of a rayon pool, each used only by its own thread: workspaces that
/// stay in that core's cache across the items it processes, and across calls. Grown (the only
/// allocation) by [`PerThread::ensure`] when a pool with more threads comes along.
pub struct PerThread<T> {
    slots: Vec<Mutex<T>>,
}

impl<T> PerThread<T> {
    pub fn new() -> Self {
        PerThread { slots: Vec::new() }
    }

    /// Makes sure the current rayon pool's threads each have a slot, making the missing ones.
    pub fn ensure(&mut self, make: impl Fn() -> T) {
        while self.slots.len() < rayon::current_num_threads() {
            self.slots.push(Mutex::new(make()));
        }
    }

    /// Runs `f` on the calling thread's slot. Must run inside the pool that [`Self::ensure`] was
    /// called for (a caller outside any pool gets slot 0); `f` must not wait on other rayon
    /// tasks, which could run on this thread and ask for the same slot.
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let slot = &self.slots[rayon::current_thread_index().unwrap_or(0)];
        // Only this thread locks its slot, so the lock is never contended (nor poisoned, since
        // a panic here ends the batch call anyway).
        let mut guard = slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        f(&mut guard)
    }
}

impl<T> Default for PerThread<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// A batch of envs on one model: one [`State`] per env, stepped in one [`Data`] per thread
/// (see [`crate::state`] for why). Read an env's kinematics or mass matrix by loading its state
/// into a `Data` ([`Data::load_state`]) and running the stage wanted.
pub struct Batch {
    pub model: Arc<Model>,
    pub envs: Vec<State>,
    workspaces: PerThread<Data>,
}

impl Batch {
    pub fn new(model: Arc<Model>, num_envs: usize) -> Self {
        let envs = (0..num_envs).map(|_| State::new(&model)).collect();
        Batch {
            model,
            envs,
            workspaces: PerThread::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Steps every env `substeps` times with its row of `ctrl` (num_envs × nu, row-major),
    /// in parallel on the current rayon pool. Allocates only on the first call in a pool
    /// (a workspace per thread).
    pub fn step(&mut self, ctrl: &[f64], mode: ControlMode, substeps: usize) {
        let nu = self.model.nu();
        assert_eq!(
            ctrl.len(),
            nu * self.envs.len(),
            "ctrl must hold num_envs × nu values"
        );
        let model = &*self.model;
        self.workspaces.ensure(|| Data::new(model));
        let workspaces = &self.workspaces;
        let step_env = |state: &mut State, c: &[f64]| {
            workspaces.with(|data| {
                data.load_state(state);
                for _ in 0..substeps {
                    step(model, data, c, mode, Constraints::Solved);
                }
                data.save_state(state);
            })
        };
        // One env per rayon task: envs cost unequally (a falling env's contact solve takes many
        // more sweeps than a resting one's), and rayon's default split hands each thread runs of
        // several envs, so the last long run would leave the other threads idle until the call
        // returns.
        if nu == 0 {
            self.envs
                .par_iter_mut()
                .with_max_len(1)
                .for_each(|state| step_env(state, &[]));
            return;
        }
        self.envs
            .par_iter_mut()
            .zip(ctrl.par_chunks(nu))
            .with_max_len(1)
            .for_each(|(state, c)| step_env(state, c));
    }
}
