//! Symbolic Perseus: randomised point-based value iteration on ADD alpha vectors
//! over factored belief points.
//!
//! What differs from the reference implementation (solver.md):
//! - **No joint-observation enumeration.** For every action `a` and vector `k`
//!   of the current set the back-projection `g_ak(s, o) = sum_{s'} T_a O_a
//!   alpha_k(s')` is computed once per iteration, symbolically in the
//!   observation variables. At a belief point, `h_ak(o) = E_b[g_ak(., o)]` is one
//!   weighted sum-out (an ADD over observation variables); the observation
//!   strategy is their pointwise argmax, `Q(b, a)` sums the pointwise max over
//!   observations, and the new vector is `R_a + gamma * sum_o sum_k [sigma(o) = k]
//!   g_ak`, an exact symbolic backup. The cost scales with the diagrams, not with
//!   the product of observation domains. Small models take a dense shortcut
//!   with the same results up to rounding: up to [`TABLE_OBSERVATIONS`] joint
//!   observations `h_ak` is a table over them, and up to [`TABLE_ENTRIES`]
//!   states times joint observations `g_ak` itself is a dense table, computed by
//!   a compiled elimination on arrays ([`add::DenseEliminator`]), where the
//!   diagrams would barely compress.
//! - **The value function carries over** between rounds, and each iteration keeps
//!   the Perseus guarantee `V_{n+1}(b) >= V_n(b)` at every point (a point whose
//!   backup does not improve it keeps its old best vector).
//! - **A stated stopping rule**: a round ends when the largest improvement over
//!   the points stays below the tolerance for `patience` iterations; the solve
//!   ends after `rounds` rounds, `iterations` iterations in all, or the time limit.
//! - **Finite horizon**: one vector set per step to go, all points backed up at
//!   every step.
//! - **Vectors stay lower bounds**: leaf merging rounds down
//!   ([`add::Manager::approximate_down`]), so every vector is below the value of
//!   the conditional plan it stands for and `V(b0)` never overestimates.
//! - Every random choice comes from one seeded generator.
//!
//! ## Where things are
//! A solve ([`solve`], in `driver`) computes the QMDP bound (`qmdp`), builds
//! the backup context (`context`) and runs the rounds of an infinite horizon
//! (`infinite`) or a finite one (`finite`). A round samples belief points
//! (`sampling`) and runs Perseus iterations (`iteration`) on the values of the
//! vectors at the points (`point_values`); an iteration backs up points
//! (`point_backup`), whose observation strategies are searched exactly
//! (`strategy`, on the back-projections of `projections`) or by predicted
//! beliefs (`predictive`); information rewards are chosen in `ir`. The sets a
//! solve starts from are in `initial`; the result and its checkpoints in
//! `solution`; the phase timers in `profile`.

mod backup_workers;
mod completion;
mod compliance;
mod context;
mod driver;
mod exploration;
mod finite;
mod flat_tables;
mod floor;
mod infinite;
mod initial;
pub mod ir;
mod iteration;
mod joint_phase;
mod options;
mod point_backup;
mod point_values;
mod predictive;
mod prefix;
mod profile;
mod projections;
mod projectors;
mod qmdp;
mod sampling;
pub mod selection;
mod solution;
mod strategy;
mod table_backup;
mod upper;
pub mod written_value;

pub use crate::vectors::{initial_value, Vector};
pub use backup_workers::shared_steps;
pub use driver::solve;
pub use options::{
    PerseusOptions, StrategySearch, TargetGap, AUTO_EXACT_ENTRIES, AUTO_PREDICTIVE_OBSERVATIONS,
    AUTO_PREDICTIVE_STATES, TABLE_ENTRIES, TABLE_OBSERVATIONS,
};
pub use prefix::PrefixBound;
pub use selection::shared_runs;
pub use selection::{Estimate, Fill, LowerBound, Selection, Tried, CONFIDENCE};
pub use solution::{PerseusSolution, RoundSummary, WrittenBound};
pub use upper::UpperKind;
