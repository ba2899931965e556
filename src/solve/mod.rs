//! Solvers: SPUDD-style symbolic value iteration for MDPs ([`mdp`]), Symbolic
//! Perseus for POMDPs ([`perseus`], on [`factored`] beliefs), the Bellman backup
//! they share ([`backup`]), the states reachable from the initial state that
//! `--reachable` restricts an MDP solve to ([`reach`]), plus what every long
//! solve needs: a stop flag (Ctrl-C, time limit), progress events and the JSON
//! report.

pub mod backup;
pub mod dense_backup;
pub mod factored;
mod limits;
pub mod mdp;
mod parallel_backup;
pub mod perseus;

pub mod reach;
mod report;
mod workers;

pub use limits::{parse_bytes, resident_memory, Clock, Limits, StopFlag, StopReason, MEMORY_POLL};
pub use report::{peak_memory_bytes, ProgressEvent, Report, SeriesPoint};

/// The discount and horizon of a solve: the options' overrides, else the
/// model's. An options error when the discount is outside (0, 1], or is 1
/// without a finite horizon.
pub(crate) fn discount_and_horizon(
    model: &crate::model::Model,
    discount: Option<f64>,
    horizon: Option<Option<u32>>,
) -> Result<(f64, Option<u32>), SolveError> {
    let gamma = discount.unwrap_or(model.discount);
    if !(gamma > 0.0 && gamma <= 1.0) {
        return Err(SolveError::Options(format!(
            "discount {gamma} is not in (0, 1]"
        )));
    }
    let horizon = horizon.unwrap_or(model.horizon);
    if gamma >= 1.0 && horizon.is_none() {
        return Err(SolveError::Options(
            "discount 1 needs a finite horizon (give --horizon H or --discount G < 1)".into(),
        ));
    }
    Ok((gamma, horizon))
}

/// Errors of a solve.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    /// The diagrams grew past the node limit or memory.
    #[error("diagram operation failed: {0}")]
    Add(#[from] add::AddError),
    /// The options do not fit the model.
    #[error("{0}")]
    Options(String),
}

/// Maps an interrupted diagram operation, or one that reached the node limit, to
/// `None` (the caller discards the unfinished work and stops with the best
/// result so far), passing every other result through.
pub fn unless_interrupted<T>(r: add::AddResult<T>) -> add::AddResult<Option<T>> {
    match r {
        Ok(x) => Ok(Some(x)),
        Err(add::AddError::Interrupted | add::AddError::NodeLimit { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// Default node limit of a solve (nodes plus leaves): about 1-2 GB of tables.
pub const DEFAULT_MAX_NODES: usize = 60_000_000;
