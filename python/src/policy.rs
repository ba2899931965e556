//! The `Policy` class and `sperseus.load_policy`.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use sperseus::policy::{PolicyBody, PolicyFile};
use sperseus::solve::Report;

use crate::errors::policy_error;
use crate::{guarded, json};

/// A solved policy: the content of a policy file, with the solve's report
/// when it comes from `sperseus.solve`.
///
/// Save it with `save(path)` (the file `sperseus simulate` and `sperseus run`
/// read); read one with `sperseus.load_policy(path)`.
#[pyclass(name = "Policy", module = "sperseus", frozen)]
pub struct PyPolicy {
    pub(crate) file: PolicyFile,
    pub(crate) report: Option<Report>,
}

impl PyPolicy {
    /// A policy and, for a fresh solve, its report.
    pub(crate) fn new(file: PolicyFile, report: Option<Report>) -> PyPolicy {
        PyPolicy { file, report }
    }
}

/// Reads a policy file written by `sperseus solve` or `Policy.save`. Raises
/// `PolicyError` when it cannot be read or is not a valid policy file.
#[pyfunction]
pub fn load_policy(py: Python<'_>, path: PathBuf) -> PyResult<PyPolicy> {
    match py.detach(|| guarded(|| PolicyFile::read(&path)))? {
        Ok(f) => Ok(PyPolicy::new(f, None)),
        Err(e) => Err(policy_error(&e)),
    }
}

#[pymethods]
impl PyPolicy {
    /// Writes the policy file atomically (a temporary file, then a rename).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| guarded(|| self.file.write(&path)))?
            .map_err(|e| policy_error(&e))
    }

    /// `"MDP"` (value and policy diagrams) or `"POMDP"` (alpha vectors).
    #[getter]
    fn kind(&self) -> &'static str {
        match self.file.body {
            PolicyBody::Mdp { .. } => "MDP",
            PolicyBody::Pomdp { .. } => "POMDP",
        }
    }

    /// The model file the policy was solved for (as given to the solver).
    #[getter]
    fn model_file(&self) -> &str {
        &self.file.model.file
    }

    /// The fingerprint of the model it was solved for.
    #[getter]
    fn fingerprint(&self) -> &str {
        &self.file.model.fingerprint
    }

    /// Action names (the model's).
    #[getter]
    fn actions(&self) -> Vec<String> {
        self.file.model.actions.clone()
    }

    /// The discount solved for.
    #[getter]
    fn discount(&self) -> f64 {
        self.file.model.discount
    }

    /// The horizon solved for (`None`: infinite).
    #[getter]
    fn horizon(&self) -> Option<u32> {
        self.file.model.horizon
    }

    /// Decision steps stored: 1 for a stationary policy.
    #[getter]
    fn steps(&self) -> usize {
        match &self.file.body {
            PolicyBody::Mdp { steps } => steps.len(),
            PolicyBody::Pomdp { steps } => steps.len(),
        }
    }

    /// POMDP policies: the number of alpha vectors of the first step.
    #[getter]
    fn vectors(&self) -> Option<usize> {
        match &self.file.body {
            PolicyBody::Mdp { .. } => None,
            PolicyBody::Pomdp { steps } => steps.first().map(Vec::len),
        }
    }

    /// `"spudd"` (value iteration) or `"perseus"`.
    #[getter]
    fn algorithm(&self) -> &str {
        &self.file.solver.algorithm
    }

    /// Iterations (backups) performed.
    #[getter]
    fn iterations(&self) -> u64 {
        self.file.solver.iterations
    }

    /// Whether the stopping criterion was met (False: stopped by a limit or
    /// by Ctrl-C; the policy is the best one so far).
    #[getter]
    fn converged(&self) -> bool {
        self.file.solver.converged
    }

    /// Why the solver stopped, e.g. `"converged"`, `"interrupted"`.
    #[getter]
    fn stop_reason(&self) -> &str {
        &self.file.solver.stop_reason
    }

    /// The solve's options as recorded in the file (`name -> value` text, as
    /// the CLI records them).
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.file.solver.options {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The JSON summary of the solve (what `sperseus solve --report FILE`
    /// writes), as a dict; `None` for a policy read from a file.
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.report.as_ref().map(|r| json::to_py(py, r)).transpose()
    }

    /// `V(b0)` reported by the solve (`report["initial_value"]`); `None` for a
    /// policy read from a file.
    #[getter]
    fn initial_value(&self) -> Option<f64> {
        self.report.as_ref().map(|r| r.initial_value)
    }

    /// The readable summary of `sperseus policy show`.
    fn show(&self) -> String {
        sperseus::policy::show(&self.file)
    }

    fn __repr__(&self) -> String {
        let size = match self.vectors() {
            Some(n) => format!("{n} vectors"),
            None => format!("{} step(s)", self.steps()),
        };
        let value = match self.initial_value() {
            Some(v) => format!(", V(b0) {v:.6}"),
            None => String::new(),
        };
        format!(
            "<sperseus.Policy {} for {}: {size}, {}{value}>",
            self.kind(),
            crate::quote(&self.file.model.file),
            self.file.solver.stop_reason
        )
    }
}
