//! The part of an env that one step carries to the next, apart from the scratch it works in.
//!
//! A step reads only [`State`]'s fields of [`Data`] from before it: everything else in `Data`
//! (kinematics, mass matrix, factor, constraint rows, solver scratch) is recomputed from them.
//! So many envs can share one `Data` per thread as their workspace, each keeping only a
//! `State` of a few kB (about 8 kB allocated for the humanoid) between steps:
//! [`Data::load_state`] before its steps, [`Data::save_state`] after. The results are
//! bit-identical to stepping each env in its own `Data` (tested), and the workspace stays in
//! the core's cache while the states are streamed through it (why this layout and not a `Data`
//! per env: docs/benchmarks.md#one-workspace-per-thread).

use crate::collision::Contact;
use crate::data::Data;
use crate::model::Model;

/// What a step carries over: the integration state, its inputs, the warm start of the
/// constraint solve and the health flags, plus the last step's outputs that callers read
/// (contacts and solver diagnostics). Field meanings as in [`Data`].
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Simulation time (s).
    pub time: f64,
    /// Generalized positions (nq) and velocities (nv), MuJoCo's `qpos` and `qvel`.
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    /// Generalized accelerations of the last step (nv).
    pub qacc: Vec<f64>,
    /// Applied generalized force (nv), an input kept until changed.
    pub qfrc_applied: Vec<f64>,
    /// Controls of the last step (nu).
    pub ctrl: Vec<f64>,
    /// Warm start: keys and impulses of the last step's constraint blocks
    /// (`ConstraintRows::prev_keys`, `prev_lambda`).
    pub warm_keys: Vec<u64>,
    pub warm_lambda: Vec<[f64; 3]>,
    /// Health flags (`Data::bad_state`, `Data::bad_state_count`).
    pub bad_state: bool,
    pub bad_state_count: u64,
    /// The last step's contacts (capacity `max_contacts`) and how many were dropped.
    pub contacts: Vec<Contact>,
    pub contacts_dropped: usize,
    /// The last step's constraint-solve sweeps, whether it was warm-started, and its servo
    /// Newton iterations.
    pub solver_sweeps: usize,
    pub warm_started: bool,
    pub servo_newton_iterations: usize,
}

impl State {
    /// The state of a fresh [`Data`] (`qpos0`, at rest, time 0), its vectors with the
    /// capacities a step can need, so that saving into it never allocates.
    pub fn new(model: &Model) -> Self {
        let data = Data::new(model);
        let mut state = State {
            time: 0.0,
            q: Vec::with_capacity(model.nq),
            qd: Vec::with_capacity(model.nv),
            qacc: Vec::with_capacity(model.nv),
            qfrc_applied: Vec::with_capacity(model.nv),
            ctrl: Vec::with_capacity(model.nu()),
            warm_keys: Vec::with_capacity(data.efc.prev_keys.capacity()),
            warm_lambda: Vec::with_capacity(data.efc.prev_lambda.capacity()),
            bad_state: false,
            bad_state_count: 0,
            contacts: Vec::with_capacity(data.contacts.capacity()),
            contacts_dropped: 0,
            solver_sweeps: 0,
            warm_started: false,
            servo_newton_iterations: 0,
        };
        data.save_state(&mut state);
        state
    }

    /// Puts the state back at `qpos0`, at rest, time 0, with no warm start (keeps the health
    /// counter), as [`Data::reset`] does.
    pub fn reset(&mut self, model: &Model) {
        self.time = 0.0;
        self.q.copy_from_slice(&model.qpos0);
        self.qd.fill(0.0);
        self.qacc.fill(0.0);
        self.qfrc_applied.fill(0.0);
        self.ctrl.fill(0.0);
        self.warm_keys.clear();
        self.warm_lambda.clear();
        self.bad_state = false;
        self.contacts.clear();
        self.contacts_dropped = 0;
    }
}

impl Data {
    /// Makes this `Data` continue from `state`: after it, a step gives bit for bit what it gives
    /// on the `Data` that `state` was saved from.
    pub fn load_state(&mut self, state: &State) {
        self.time = state.time;
        self.q.copy_from_slice(&state.q);
        self.qd.copy_from_slice(&state.qd);
        self.qacc.copy_from_slice(&state.qacc);
        self.qfrc_applied.copy_from_slice(&state.qfrc_applied);
        self.ctrl.copy_from_slice(&state.ctrl);
        self.efc.prev_keys.clone_from(&state.warm_keys);
        self.efc.prev_lambda.clone_from(&state.warm_lambda);
        self.bad_state = state.bad_state;
        self.bad_state_count = state.bad_state_count;
        self.contacts.clone_from(&state.contacts);
        self.contacts_dropped = state.contacts_dropped;
        self.efc.iterations_used = state.solver_sweeps;
        self.efc.warm_started = state.warm_started;
        self.servo_newton_iterations = state.servo_newton_iterations;
    }

    /// Saves what the next step needs (and the last step's outputs) into `state`. Allocates
    /// only while `state`'s vectors are shorter than this model's sizes (`Vec::clone_from`
    /// keeps the destination's buffer).
    pub fn save_state(&self, state: &mut State) {
        state.time = self.time;
        state.q.clone_from(&self.q);
        state.qd.clone_from(&self.qd);
        state.qacc.clone_from(&self.qacc);
        state.qfrc_applied.clone_from(&self.qfrc_applied);
        state.ctrl.clone_from(&self.ctrl);
        state.warm_keys.clone_from(&self.efc.prev_keys);
        state.warm_lambda.clone_from(&self.efc.prev_lambda);
        state.bad_state = self.bad_state;
        state.bad_state_count = self.bad_state_count;
        state.contacts.clone_from(&self.contacts);
        state.contacts_dropped = self.contacts_dropped;
        state.solver_sweeps = self.efc.iterations_used;
        state.warm_started = self.efc.warm_started;
        state.servo_newton_iterations = self.servo_newton_iterations;
    }
}
