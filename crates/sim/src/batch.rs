//! Many worlds at once: N envs sharing one `Arc<Model>`, stepped in parallel with rayon.
//!
//! [`EnvLoop`] is the one loop that envs are stepped in: the server's sessions run their envs'
//! control steps (physics, reward, observation, features) in it, and [`Batch`], which
//! `sim-bench` times, runs bare physics steps in it. Its per-env physics is [`step_substeps`]
//! in both.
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
use std::ops::ControlFlow;
use std::sync::{Arc, Mutex};

/// One `T` per thread of a rayon pool, each used only by its own thread: workspaces that
/// stay in that core's cache across the items it processes, and across calls. Grown (the only
/// allocation) by [`PerThread::ensure`] when a pool with more threads comes along.
struct PerThread<T> {
    slots: Vec<Mutex<T>>,
}

impl<T> PerThread<T> {
    /// Makes sure the current rayon pool's threads each have a slot, making the missing ones.
    fn ensure(&mut self, make: impl Fn() -> T) {
        while self.slots.len() < rayon::current_num_threads() {
            self.slots.push(Mutex::new(make()));
        }
    }

    /// Runs `f` on the calling thread's slot. Must run inside the pool that [`Self::ensure`] was
    /// called for (a caller outside any pool gets slot 0); `f` must not wait on other rayon
    /// tasks, which could run on this thread and ask for the same slot.
    fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let slot = &self.slots[rayon::current_thread_index().unwrap_or(0)];
        // Only this thread locks its slot, so the lock is never contended (nor poisoned, since
        // a panic here ends the batch call anyway).
        let mut guard = slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        f(&mut guard)
    }
}

/// The env loop: runs a per-env function over a slice of envs in parallel on the current
/// rayon pool, one env per task, each in a workspace `W` of the thread it runs on (one per
/// thread, kept across calls, so it stays in that core's cache: docs/benchmarks.md, "One
/// workspace per thread"). The envs keep only their own state between calls; nothing in a
/// workspace may outlive one env's turn, so results do not depend on the number of threads
/// or on which thread ran which env.
pub struct EnvLoop<W> {
    workspaces: PerThread<W>,
}

impl<W: Send> EnvLoop<W> {
    /// A loop with no workspaces yet ([`Self::run`] makes them).
    pub fn new() -> Self {
        EnvLoop {
            workspaces: PerThread { slots: Vec::new() },
        }
    }

    /// Runs `work(env, item, workspace)` for every env with the item of the same index of
    /// `items` (which must have at least as many as there are envs; extra ones are unused).
    /// Allocates only the workspaces (with `make`) of pool threads that have none yet.
    pub fn run<E, I>(
        &mut self,
        envs: &mut [E],
        items: I,
        make: impl Fn() -> W,
        work: impl Fn(&mut E, I::Item, &mut W) + Sync + Send,
    ) where
        E: Send,
        I: IntoParallelIterator,
        I::Iter: IndexedParallelIterator,
    {
        self.workspaces.ensure(make);
        let workspaces = &self.workspaces;
        // One env per rayon task: envs cost unequally (a falling env's contact solve takes many
        // more sweeps than a resting one's), and rayon's default split hands each thread runs of
        // several envs, so the last long run would leave the other threads idle until the call
        // returns.
        envs.par_iter_mut()
            .zip(items)
            .with_max_len(1)
            .for_each(|(env, item)| workspaces.with(|w| work(env, item, w)));
    }
}

impl<W: Send> Default for EnvLoop<W> {
    fn default() -> Self {
        Self::new()
    }
}

/// One env's physics over one call: loads `state` into the workspace `data`, takes up to
/// `substeps` physics steps of `model.opt.timestep` (s) each with the controls `ctrl` (nu) held,
/// calling `after_step` with the workspace after each step (which may stop the call early with
/// `ControlFlow::Break`), and saves the result into `state`. `data` is left holding the state
/// after the last step taken (its stages as that step left them).
#[inline]
pub fn step_substeps(
    model: &Model,
    state: &mut State,
    data: &mut Data,
    ctrl: &[f64],
    mode: ControlMode,
    substeps: usize,
    mut after_step: impl FnMut(&Data) -> ControlFlow<()>,
) {
    data.load_state(state);
    for _ in 0..substeps {
        step(model, data, ctrl, mode, Constraints::Solved);
        if after_step(data).is_break() {
            break;
        }
    }
    data.save_state(state);
}

/// A batch of envs on one model: one [`State`] per env, stepped in one [`Data`] per thread
/// (see [`crate::state`] for why) by the [`EnvLoop`]. Read an env's kinematics or mass matrix
/// by loading its state into a `Data` ([`Data::load_state`]) and running the stage wanted.
pub struct Batch {
    /// The model every env steps on.
    pub model: Arc<Model>,
    /// One state per env, stepped in place by [`Batch::step`].
    pub envs: Vec<State>,
    env_loop: EnvLoop<Data>,
}

impl Batch {
    /// `num_envs` envs at the model's initial state (qpos0, at rest).
    pub fn new(model: Arc<Model>, num_envs: usize) -> Self {
        let envs = (0..num_envs).map(|_| State::new(&model)).collect();
        Batch {
            model,
            envs,
            env_loop: EnvLoop::new(),
        }
    }

    /// The number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether the batch has no envs.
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
        let n = self.envs.len();
        self.env_loop.run(
            &mut self.envs,
            0..n,
            || Data::new(model),
            |state, i, data| {
                let c = &ctrl[i * nu..(i + 1) * nu];
                step_substeps(model, state, data, c, mode, substeps, |_| {
                    ControlFlow::Continue(())
                });
            },
        );
    }
}
