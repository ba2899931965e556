//! `sperseus.simulate`: the CLI's `simulate --json`.

use std::path::PathBuf;

use pyo3::prelude::*;

use sperseus::run::scenario::RunStats;
use sperseus::run::simulate::{self as sim, SimError, SimOptions};
use sperseus::run::trace::TraceWriter;
use sperseus::run::Controller;

use crate::errors::{control_error, SperseusError};
use crate::json;
use crate::model::PyModel;
use crate::policy::PyPolicy;
use crate::worker::{self, Reporter};

/// Why a simulation failed.
enum Failure {
    Control(sperseus::run::ControlError),
    Sim(String),
}

/// Simulates `episodes` episodes of `steps` steps of the policy on its model
/// with the random seed `seed`, as `sperseus simulate --json` does, and
/// returns the same summary as a dict (`episodes`, `steps`, `discount`,
/// `mean_discounted`, `sd_discounted`, `ci95_low`, `ci95_high`,
/// `mean_undiscounted`, `action_counts`, `seed`, and for POMDP-IR models
/// `per_episode`, the per-episode counts of actions and IR choices). With `trace`, every step is
/// written to that file (CSV if it ends in `.csv`, else JSON lines). `belief`
/// is `"exact"`, `"factored"` or `"auto"`, as `sperseus simulate --belief`.
///
/// The GIL is released; Ctrl-C stops the simulation (at its next diagram
/// operation check) and raises `KeyboardInterrupt`.
#[pyfunction]
#[pyo3(signature = (model, policy, episodes = 1000, steps = 100, seed = 1, *, trace = None, belief = "auto"))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    model: &PyModel,
    policy: &PyPolicy,
    episodes: u64,
    steps: u64,
    seed: u64,
    trace: Option<PathBuf>,
    belief: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let mode: sperseus::run::BeliefMode = belief
        .parse()
        .map_err(pyo3::exceptions::PyValueError::new_err)?;
    let replica = py.detach(|| model.replica())?;
    let stop = sperseus::solve::StopFlag::new();
    let flag = stop.flag();
    let file = &policy.file;
    let trace = trace.as_ref();
    let opts = SimOptions {
        episodes,
        steps,
        seed,
    };
    let waited = worker::run(
        py,
        &stop,
        move |_: &Reporter<()>| -> Result<serde_json::Value, Failure> {
            let mut ctrl =
                Controller::with_belief(replica, file, mode).map_err(Failure::Control)?;
            ctrl.model_mut().mgr.set_interrupt(None, Some(flag));
            let mut writer = match trace {
                Some(p) => Some(
                    TraceWriter::create(p)
                        .map_err(|e| Failure::Sim(format!("{}: {e}", p.display())))?,
                ),
                None => None,
            };
            // Per-episode counts for POMDP-IR models, as the CLI gives them.
            let mut stats = (!ctrl.model().ir_factors.is_empty())
                .then(|| RunStats::new(ctrl.model(), Vec::new(), Vec::new(), Vec::new()));
            let traced = writer.is_some() || stats.is_some();
            let mut sink = |m: &sperseus::Model, st: &sim::TraceStep| {
                if let Some(s) = stats.as_mut() {
                    s.record(st);
                }
                match writer.as_mut() {
                    Some(w) => w.write(m, st),
                    None => Ok(()),
                }
            };
            let result = sim::simulate(&mut ctrl, &opts, traced.then_some(&mut sink));
            let result = result.and_then(|r| {
                if let Some(w) = writer.as_mut() {
                    w.finish()?;
                }
                Ok::<_, SimError>(r)
            });
            match result {
                Ok(r) => {
                    let mut j = r.to_json(ctrl.model());
                    j["seed"] = seed.into();
                    if let Some(s) = stats.as_mut() {
                        s.finish();
                        j["per_episode"] = s.to_json(ctrl.model());
                    }
                    Ok(j)
                }
                Err(e) => Err(Failure::Sim(e.to_string())),
            }
        },
        |_, ()| Ok(()),
    )?;
    if let Some(e) = waited.error {
        return Err(e);
    }
    match waited.result {
        Ok(j) => json::to_py(py, &j),
        Err(Failure::Control(e)) => Err(control_error(py, &e)),
        Err(Failure::Sim(m)) => Err(SperseusError::new_err(m)),
    }
}
