//! Featherstone rigid-body dynamics for humanoids loaded from MJCF, in MuJoCo's coordinates.
//!
//! # Model and Data
//! [`Model`] is immutable after loading and shared (`Arc<Model>`) by every env; [`Data`] holds
//! one env's state and all its scratch, sized once, so that the dynamics allocate nothing.
//! [`State`] is the part of `Data` a step carries to the next: [`batch`] keeps one `State` per
//! env and steps them in one `Data` per thread, in the env loop ([`batch::EnvLoop`]) that the
//! server's sessions step their envs in too.
//! `q` is MuJoCo's `qpos` (free joint: position, then quaternion w,x,y,z; ball: quaternion;
//! hinge: angle), `qd` is MuJoCo's `qvel` (free joint: world linear velocity of the body origin,
//! then angular velocity in the body frame; ball: angular velocity in the child frame).
//! Z up, SI units, f64.
//!
//! # The dof tree and the names used
//! Every degree of freedom is a link of a tree: dof `i` has a parent dof `λ(i)`
//! (`Model::dof_parent`), the previous dof of its body or the last dof of the nearest ancestor
//! body with joints. A hinge triple is three links in a chain, a ball joint three links whose
//! axes are the child frame's. A body's inertia is attached to the last dof it moves with
//! (`Body::motion_dof`); massless intermediate links are exact because only sums of forces
//! cross them. All spatial quantities are world-frame Plücker vectors at the world origin
//! ([`spatial`]), so Featherstone's link-to-link transforms `X_up` are the identity and do not
//! appear. The names follow Featherstone's *Rigid Body Dynamics Algorithms* (RBDA):
//! - `S_i` (`Data::cdof`): motion subspace column of dof `i`; `Ṡ_i` (`Data::cdof_dot`);
//! - `v_i`, `a_i`, `f_i`: link velocity, acceleration, force; `c_i = Ṡ_i q̇_i`;
//! - `I_i` (`Data::dof_inertia`): rigid inertia moving with dof `i`; `I^c_i`: composite inertia;
//! - ABA: `I^A_i` articulated inertia, `p^A_i` bias force, `U_i = I^A_i S_i`,
//!   `D_i = S_iᵀ U_i + armature_i`, `u_i = τ_i − S_iᵀ p^A_i`.
//!
//! # Stages
//! Smooth dynamics: [`kinematics`] → [`velocity`] → [`passive`] → [`rnea`] / [`crba`] /
//! [`aba`]; [`forward`] lists them in order. A time step ([`step`]): those, then
//! [`actuation`], [`collision`], [`constraint`] and [`integrate`]. [`batch`] steps many envs that
//! share one model on a rayon pool.

#![warn(missing_docs)]
// Index loops over several parallel arrays read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod aba;
pub mod actuation;
pub mod batch;
pub mod cli;
pub mod collision;
pub mod constraint;
pub mod crba;
pub mod data;
pub mod forward;
pub mod integrate;
pub mod jacobian;
pub mod kinematics;
pub mod mjcf;
pub mod model;
pub mod passive;
pub mod rnea;
pub mod servo_solve;
pub mod spatial;
pub mod state;
pub mod step;
pub mod velocity;

/// The default humanoid (`models/amp_humanoid.xml`), for the unit tests.
#[cfg(test)]
pub(crate) fn test_humanoid() -> Model {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");
    mjcf::load_file(path).expect("default humanoid")
}

pub use actuation::ControlMode;
pub use batch::Batch;
pub use constraint::Constraints;
pub use data::Data;
pub use model::Model;
pub use state::State;
