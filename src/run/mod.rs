//! Execution: everything that runs a solved policy.
//!
//! - [`belief`]: exact belief tracking on joint ADD beliefs (updates,
//!   observation probabilities, marginals).
//! - [`factored`]: factored (product of marginals) belief tracking for large
//!   models, and the [`BeliefMode`] a controller runs with.
//! - [`controller`]: the [`Controller`], a policy and its model with the
//!   current belief: best action, IR choices, updates on observations.
//! - [`lookahead`]: online expectimax search from the current belief with a
//!   policy's vectors as leaf values.
//! - [`simulate`]: seeded simulation of a controller on its model.
//! - [`trace`]: simulation traces as JSON lines or CSV.
//! - [`scenario`]: scripted runs (scenario files: known initial values, held
//!   or replaced true transitions, end actions) and their per-episode counts.
//! - [`session`]: the command protocol of `sperseus run` (JSON lines or a
//!   readable prompt) over any reader and writer.
//!
//! The command line (`crate::cli`) only parses arguments and calls these.

pub mod belief;
pub mod controller;
pub mod factored;
pub mod lookahead;
pub mod scenario;
pub mod session;
pub mod simulate;
pub mod trace;

pub use controller::{ControlError, Controller, Decision};
pub use factored::BeliefMode;
