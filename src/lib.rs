//! # sperseus
//!
//! A solver for factored POMDPs and MDPs on algebraic decision diagrams, in the
//! spirit of Symbolic Perseus (Poupart 2005) and SPUDD (Hoey et al. 1999).
//!
//! - [`format`](mod@format): reading SPUDD and Symbolic Perseus model files (both dialects), with
//!   errors that name the file, line and column.
//! - [`model`]: the compiled factored model: one ADD per CPT, observation function
//!   and expected reward, in one [`add::Manager`].
//! - [`info`]: the summary printed by `sperseus info`.
//! - [`solve`]: symbolic value iteration for MDPs (SPUDD), symbolic Perseus for
//!   POMDPs, and what every long solve needs (limits, progress, reports).
//! - [`vectors`]: alpha vectors, the value function of a POMDP policy, shared by
//!   the solver and the policy file.
//! - [`policy`]: the portable policy file (RON), its summary and DOT export.
//! - [`run`]: execution: exact belief tracking, the [`run::Controller`],
//!   simulation, and the command protocol of the online loop.
//! - [`cli`]: the command line, a thin layer over the above.
//!
//! `ARCHITECTURE.md` at the top of the repository follows a model from bytes to
//! a running controller.
pub mod cli;
pub mod format;
pub mod info;
pub mod model;
pub mod plot;
pub mod policy;
pub mod run;
pub mod solve;
pub mod vectors;

pub use model::Model;
