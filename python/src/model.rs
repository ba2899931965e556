//! `sperseus.load`, `sperseus.loads` and the `Model` class.

use std::ffi::CString;
use std::path::PathBuf;
use std::sync::Mutex;

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyString};

use sperseus::format::Diagnostic;
use sperseus::info::Info;
use sperseus::Model;

use crate::errors::{model_error, ModelWarning, SperseusError};
use crate::{guarded, json, lock};

/// What a `Model` tells without its diagrams (copied at load time, so the
/// getters never wait for a lock).
pub(crate) struct Meta {
    pub file: String,
    pub kind: &'static str,
    pub state_vars: Vec<(String, Vec<String>)>,
    pub obs_vars: Vec<(String, Vec<String>)>,
    pub actions: Vec<String>,
    pub ir_factors: Vec<(String, Vec<String>)>,
    pub discount: f64,
    pub horizon: Option<u32>,
    pub tolerance: f64,
    pub fingerprint: String,
    pub warnings: Vec<String>,
    pub constraints: Vec<String>,
    pub states: u128,
    pub joint_observations: u128,
}

impl Meta {
    fn of(m: &Model) -> Meta {
        let kind = match (m.is_pomdp(), m.ir_factors.is_empty()) {
            (false, _) => "MDP",
            (true, true) => "POMDP",
            (true, false) => "POMDP-IR",
        };
        Meta {
            file: m.file.clone(),
            kind,
            state_vars: m
                .state_vars
                .iter()
                .map(|v| (v.name.clone(), v.values.clone()))
                .collect(),
            obs_vars: m
                .obs_vars
                .iter()
                .map(|v| (v.name.clone(), v.values.clone()))
                .collect(),
            actions: m.actions.iter().map(|a| a.name.clone()).collect(),
            ir_factors: m
                .ir_factors
                .iter()
                .map(|f| (f.name.clone(), f.values.clone()))
                .collect(),
            discount: m.discount,
            horizon: m.horizon,
            tolerance: m.tolerance,
            fingerprint: m.fingerprint.clone(),
            warnings: m.warnings.iter().map(Diagnostic::render).collect(),
            constraints: m.constraint_statements(),
            states: m.state_count(),
            joint_observations: m.joint_observation_count(),
        }
    }
}

/// A dict of variable names to their value names, in declaration order.
pub(crate) fn var_dict<'py>(
    py: Python<'py>,
    vars: &[(String, Vec<String>)],
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, values) in vars {
        d.set_item(name, values)?;
    }
    Ok(d)
}

/// A compiled factored MDP or POMDP (any dialect the CLI reads).
///
/// Made by `sperseus.load(path)` or `sperseus.loads(text)`. Solving it, or
/// running a policy on it, works on copies of its diagrams, so a `Model` never
/// changes and can be shared between threads.
#[pyclass(name = "Model", module = "sperseus", frozen)]
pub struct PyModel {
    inner: Mutex<Model>,
    pub(crate) meta: Meta,
}

impl PyModel {
    fn new(py: Python<'_>, m: Model) -> PyResult<PyModel> {
        let meta = Meta::of(&m);
        let category = py.get_type::<ModelWarning>();
        for w in &meta.warnings {
            let text = CString::new(w.replace('\0', " ")).unwrap_or_default();
            PyErr::warn(py, &category, &text, 2)?;
        }
        Ok(PyModel {
            inner: Mutex::new(m),
            meta,
        })
    }

    /// A copy of the model in a manager of its own (for a solve or a
    /// controller). Call it with the GIL released: it waits for the lock.
    pub(crate) fn replica(&self) -> PyResult<Model> {
        guarded(|| lock(&self.inner).replica())?
            .map_err(|e| SperseusError::new_err(format!("cannot copy the model's diagrams: {e}")))
    }
}

/// Reads, parses and compiles a model file: the SPUDD and Symbolic Perseus
/// dialects, Cassandra's `.pomdp` and POMDPX (by the extension, else by the
/// content). Raises `ModelError` with the positioned diagnostic; the warnings of
/// loading are issued as `ModelWarning`s.
#[pyfunction]
pub fn load(py: Python<'_>, path: PathBuf) -> PyResult<PyModel> {
    match py.detach(|| guarded(|| Model::load(&path)))? {
        Ok(m) => PyModel::new(py, m),
        Err(d) => Err(model_error(py, &d)),
    }
}

/// Parses and compiles a model held in a string or bytes; `name` stands for
/// the file name in diagnostics and chooses the dialect by its extension
/// (`.pomdp`, `.pomdpx`; else the content decides).
#[pyfunction]
#[pyo3(signature = (text, name = "<string>"))]
pub fn loads(py: Python<'_>, text: &Bound<'_, PyAny>, name: &str) -> PyResult<PyModel> {
    let bytes: Vec<u8> = if let Ok(b) = text.cast::<PyBytes>() {
        b.as_bytes().to_vec()
    } else if let Ok(s) = text.cast::<PyString>() {
        s.extract::<String>()?.into_bytes()
    } else {
        return Err(PyTypeError::new_err("loads() expects a str or bytes"));
    };
    let name = name.to_string();
    match py.detach(|| guarded(|| Model::from_bytes(&name, &bytes)))? {
        Ok(m) => PyModel::new(py, m),
        Err(d) => Err(model_error(py, &d)),
    }
}

#[pymethods]
impl PyModel {
    /// The file the model was read from (as given).
    #[getter]
    fn file(&self) -> &str {
        &self.meta.file
    }

    /// `"MDP"`, `"POMDP"` or `"POMDP-IR"`.
    #[getter]
    fn kind(&self) -> &str {
        self.meta.kind
    }

    /// Whether the model has observation variables.
    #[getter]
    fn is_pomdp(&self) -> bool {
        !self.meta.obs_vars.is_empty()
    }

    /// State variables: name -> value names, in declaration order.
    #[getter]
    fn state_vars<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        var_dict(py, &self.meta.state_vars)
    }

    /// Observation variables: name -> value names (empty for an MDP).
    #[getter]
    fn observation_vars<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        var_dict(py, &self.meta.obs_vars)
    }

    /// Action names, in declaration order.
    #[getter]
    fn actions(&self) -> Vec<String> {
        self.meta.actions.clone()
    }

    /// Information-reward factors (POMDP-IR): name -> value names.
    #[getter]
    fn ir_factors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        var_dict(py, &self.meta.ir_factors)
    }

    /// The file's discount factor.
    #[getter]
    fn discount(&self) -> f64 {
        self.meta.discount
    }

    /// The file's horizon (`None`: infinite).
    #[getter]
    fn horizon(&self) -> Option<u32> {
        self.meta.horizon
    }

    /// The convergence tolerance in force (the file's, else the default).
    #[getter]
    fn tolerance(&self) -> f64 {
        self.meta.tolerance
    }

    /// A stable hash of the compiled model; policies record it.
    #[getter]
    fn fingerprint(&self) -> &str {
        &self.meta.fingerprint
    }

    /// Number of states (the product of the state variables' domain sizes).
    #[getter]
    fn states(&self) -> u128 {
        self.meta.states
    }

    /// Number of joint observations (1 for an MDP).
    #[getter]
    fn joint_observations(&self) -> u128 {
        self.meta.joint_observations
    }

    /// The warnings of loading, each the positioned diagnostic.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.meta.warnings.clone()
    }

    /// The action constraints, as statements of the model's `constraints`
    /// block (empty without one).
    #[getter]
    fn constraints(&self) -> Vec<String> {
        self.meta.constraints.clone()
    }

    /// The summary of `sperseus info --json` as a dict (the same keys and
    /// values). With `reachable=True`, also the states reachable from the
    /// initial state (`info --json --reachable`).
    #[pyo3(signature = (reachable = false))]
    fn info<'py>(&self, py: Python<'py>, reachable: bool) -> PyResult<Bound<'py, PyAny>> {
        let info = py.detach(|| {
            guarded(|| {
                let mut m = lock(&self.inner);
                Info::of(&mut m).and_then(|i| {
                    if reachable {
                        i.with_reachable(&mut m)
                    } else {
                        Ok(i)
                    }
                })
            })
        })?;
        match info {
            Ok(i) => json::to_py(py, &i),
            Err(e) => Err(SperseusError::new_err(format!("decision diagram: {e}"))),
        }
    }

    fn __repr__(&self) -> String {
        let m = &self.meta;
        let obs = if m.obs_vars.is_empty() {
            String::new()
        } else {
            format!(", {} joint observations", m.joint_observations)
        };
        format!(
            "<sperseus.Model {}: {}, {} states over {} variables, {} actions{obs}>",
            crate::quote(&m.file),
            m.kind,
            m.states,
            m.state_vars.len(),
            m.actions.len()
        )
    }
}
