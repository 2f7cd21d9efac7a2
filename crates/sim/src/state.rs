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
//!
//! The carried fields are listed once, in the `carried!` invocation below, which generates
//! [`State`], [`Data::load_state`], [`Data::save_state`] and both resets ([`State::reset`],
//! [`Data::reset`]) from that list. A field added to `Data` that a step reads before writing
//! it gets a line there.

use crate::collision::Contact;
use crate::data::Data;
use crate::model::Model;

/// Generates [`State`] and its copies to and from [`Data`] from one list of fields. Each entry
/// is doc comments, then `name: Type = kind data.path [, reset |field, model| expression];`:
///
/// - `name: Type` is the field of [`State`], `data.path` the field of [`Data`] it mirrors
///   (same type);
/// - `kind` says how it is copied: `value` (a `Copy` scalar, assigned), `fixed` (a vector of a
///   length fixed by the model: `copy_from_slice` into `Data`, so a `State` of another model
///   panics), `list` (a vector whose length varies from step to step: `Vec::clone_from` both
///   ways, which keeps the destination's buffer, so nothing allocates once the capacities
///   fit). `Data` → `State` uses `clone_from` for both vector kinds;
/// - `reset` (optional) is what both resets do to the field, with `field` bound to `&mut` it
///   and `model` to the [`Model`]; a field without one keeps its value through a reset.
macro_rules! carried {
    (@new value $src:expr) => { $src };
    (@new fixed $src:expr) => { Vec::with_capacity($src.capacity()) };
    (@new list $src:expr) => { Vec::with_capacity($src.capacity()) };
    (@load value $dst:expr, $src:expr) => { $dst = $src };
    (@load fixed $dst:expr, $src:expr) => { $dst.copy_from_slice(&$src) };
    (@load list $dst:expr, $src:expr) => { $dst.clone_from(&$src) };
    (@reset $model:ident, $dst:expr, |$x:ident, $m:ident| $reset:expr) => {{
        let $x = &mut $dst;
        let $m = $model;
        $reset;
    }};
    (@reset $model:ident, $dst:expr,) => {};
    ($(
        $(#[$doc:meta])*
        $field:ident: $ty:ty = $kind:ident data.$($path:ident).+
            $(, reset |$x:ident, $m:ident| $reset:expr)?;
    )*) => {
        /// What a step carries over: the integration state, its inputs, the warm start of the
        /// constraint solve and the health flags, plus the last step's outputs that callers
        /// read (contacts and solver diagnostics). Field meanings as in [`Data`].
        #[derive(Clone, Debug, PartialEq)]
        pub struct State {
            $($(#[$doc])* pub $field: $ty,)*
        }

        impl State {
            /// Empty vectors with the capacities of `data`'s, and `data`'s scalars.
            fn with_capacities_of(data: &Data) -> Self {
                State {
                    $($field: carried!(@new $kind data.$($path).+),)*
                }
            }

            /// Puts the state back at `qpos0`, at rest, time 0, with no contacts and no warm
            /// start (keeps the health counter and the last step's diagnostics), as
            /// [`Data::reset`] does.
            pub fn reset(&mut self, model: &Model) {
                $(carried!(@reset model, self.$field, $(|$x, $m| $reset)?);)*
            }
        }

        impl Data {
            /// Makes this `Data` continue from `state`: after it, a step gives bit for bit
            /// what it gives on the `Data` that `state` was saved from.
            pub fn load_state(&mut self, state: &State) {
                $(carried!(@load $kind self.$($path).+, state.$field);)*
            }

            /// Saves what the next step needs (and the last step's outputs) into `state`.
            /// Allocates only while `state`'s vectors are shorter than this model's sizes
            /// (`Vec::clone_from` keeps the destination's buffer).
            pub fn save_state(&self, state: &mut State) {
                $(state.$field.clone_from(&self.$($path).+);)*
            }

            /// Puts the state back at `qpos0`, at rest, time 0, with no contacts and no warm
            /// start (keeps the health counter and the last step's diagnostics), as
            /// [`State::reset`] does.
            pub fn reset(&mut self, model: &Model) {
                $(carried!(@reset model, self.$($path).+, $(|$x, $m| $reset)?);)*
            }
        }
    };
}

carried! {
    /// Simulation time (s).
    time: f64 = value data.time, reset |t, _model| *t = 0.0;
    /// Generalized positions (nq), MuJoCo's `qpos`.
    q: Vec<f64> = fixed data.q, reset |q, model| q.copy_from_slice(&model.qpos0);
    /// Generalized velocities (nv), MuJoCo's `qvel`.
    qd: Vec<f64> = fixed data.qd, reset |v, _model| v.fill(0.0);
    /// Generalized accelerations of the last step (nv).
    qacc: Vec<f64> = fixed data.qacc, reset |v, _model| v.fill(0.0);
    /// Applied generalized force (nv), an input kept until changed.
    qfrc_applied: Vec<f64> = fixed data.qfrc_applied, reset |v, _model| v.fill(0.0);
    /// Controls of the last step (nu).
    ctrl: Vec<f64> = fixed data.ctrl, reset |v, _model| v.fill(0.0);
    /// Warm start: keys of the last step's constraint blocks (`ConstraintRows::prev_keys`).
    warm_keys: Vec<u64> = list data.efc.prev_keys, reset |v, _model| v.clear();
    /// Warm start: impulses of the last step's constraint blocks
    /// (`ConstraintRows::prev_lambda`).
    warm_lambda: Vec<[f64; 3]> = list data.efc.prev_lambda, reset |v, _model| v.clear();
    /// Health flag: the state went non-finite or ran away (`Data::bad_state`).
    bad_state: bool = value data.bad_state, reset |b, _model| *b = false;
    /// How many times the state went bad (`Data::bad_state_count`); kept through resets.
    bad_state_count: u64 = value data.bad_state_count;
    /// The last step's contacts (capacity `max_contacts`).
    contacts: Vec<Contact> = list data.contacts, reset |v, _model| v.clear();
    /// Contacts the last step found beyond capacity.
    contacts_dropped: usize = value data.contacts_dropped, reset |n, _model| *n = 0;
    /// The last step's constraint-solve sweeps (`ConstraintRows::iterations_used`).
    solver_sweeps: usize = value data.efc.iterations_used;
    /// Whether the last step's constraint solve was warm-started.
    warm_started: bool = value data.efc.warm_started;
    /// The last step's servo Newton iterations.
    servo_newton_iterations: usize = value data.servo_newton_iterations;
}

impl State {
    /// The state of a fresh [`Data`] (`qpos0`, at rest, time 0), its vectors with the
    /// capacities a step can need, so that saving into it never allocates.
    pub fn new(model: &Model) -> Self {
        let data = Data::new(model);
        let mut state = State::with_capacities_of(&data);
        data.save_state(&mut state);
        state
    }
}
