//! The `Controller` and `Decision` classes: a policy run step by step on its
//! model, with exact belief tracking (the library's `run::Controller`).

use std::sync::Mutex;

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use sperseus::run::{ControlError, Controller, Decision};

use crate::errors::control_error;
use crate::model::PyModel;
use crate::policy::PyPolicy;
use crate::{guarded, lock};

/// What to do now: the action, its information-reward choices, the policy's
/// value of the belief, and whether the model's constraints hold the action.
#[pyclass(name = "Decision", module = "sperseus", frozen, eq)]
#[derive(Clone, Debug, PartialEq)]
pub struct PyDecision {
    /// The action's name.
    #[pyo3(get)]
    action: String,
    /// The action's index in `Model.actions`.
    #[pyo3(get)]
    action_index: usize,
    /// `(factor, value)` of each information-reward factor.
    ir: Vec<(String, String)>,
    /// The policy's value of the belief (NaN when unknown).
    #[pyo3(get)]
    value: f64,
    /// Whether the constraints allow only the previous action now.
    #[pyo3(get)]
    held: bool,
}

impl PyDecision {
    fn of(c: &Controller, d: &Decision) -> PyDecision {
        let m = c.model();
        PyDecision {
            action: m.actions[d.action].name.clone(),
            action_index: d.action,
            ir: m
                .ir_factors
                .iter()
                .zip(&d.ir)
                .map(|(f, &x)| {
                    let v = f.values.get(x).cloned().unwrap_or_default();
                    (f.name.clone(), v)
                })
                .collect(),
            value: d.value,
            held: d.held,
        }
    }
}

#[pymethods]
impl PyDecision {
    /// The information-reward choices (POMDP-IR): factor -> value (empty
    /// without IR factors).
    #[getter]
    fn ir<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.ir {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let ir: Vec<String> = self
            .ir
            .iter()
            .map(|(k, v)| format!("{}: {}", crate::quote(k), crate::quote(v)))
            .collect();
        format!(
            "Decision(action={}, value={}, ir={{{}}}, held={})",
            crate::quote(&self.action),
            if self.value.is_nan() {
                "nan".to_string()
            } else {
                format!("{:?}", self.value)
            },
            ir.join(", "),
            if self.held { "True" } else { "False" }
        )
    }
}

/// Maps `{"var": "value"}` to value indices in the order of `vars`; every
/// variable once (the messages of `sperseus run`).
fn indices(
    what: &str,
    vars: &[(String, Vec<String>)],
    given: &[(String, String)],
) -> Result<Vec<usize>, String> {
    let mut out = vec![usize::MAX; vars.len()];
    for (k, x) in given {
        let i = vars
            .iter()
            .position(|(n, _)| n == k)
            .ok_or_else(|| format!("unknown {what} variable `{k}`"))?;
        let j = vars[i].1.iter().position(|v| v == x).ok_or_else(|| {
            format!(
                "unknown value `{x}` of `{k}` (values: {})",
                vars[i].1.join(", ")
            )
        })?;
        out[i] = j;
    }
    let missing: Vec<&str> = vars
        .iter()
        .zip(&out)
        .filter(|(_, &j)| j == usize::MAX)
        .map(|((n, _), _)| n.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing {what} variable(s): {}",
            missing.join(", ")
        ));
    }
    Ok(out)
}

/// `{"var": "value", ...}` as pairs.
fn pairs(d: &Bound<'_, PyDict>) -> PyResult<Vec<(String, String)>> {
    d.iter()
        .map(|(k, v)| {
            let k: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err("variable names must be str"))?;
            let v: String = v.extract().map_err(|_| {
                PyTypeError::new_err(format!("the value of `{k}` must be a value name (a str)"))
            })?;
            Ok((k, v))
        })
        .collect()
}

/// A failed command: a library error or a bad name.
enum Fail {
    Control(ControlError),
    Name(String),
}

impl From<ControlError> for Fail {
    fn from(e: ControlError) -> Self {
        Fail::Control(e)
    }
}

/// A policy run step by step on its model: belief tracking, the policy's
/// decisions, and overrides.
///
/// `Controller(model, policy, belief="auto")` checks that the policy was
/// solved for the model; `belief` is `"exact"` (the joint belief),
/// `"factored"` (a product of marginals, approximate, for large models) or
/// `"auto"` (exact on small models, factored on large ones), as
/// `sperseus run --belief` takes it. `reset()` starts an episode and returns the first decision; after
/// the action is carried out, `observe({"var": "value", ...})` updates the
/// belief and returns the next decision (`None` once a finite horizon has
/// ended). MDP policies observe the next state: a value for every state
/// variable. A failed command (an impossible observation, a refused action)
/// raises and leaves the controller unchanged. The model's diagrams are
/// copied, so several controllers can run one model. Methods release the GIL;
/// one controller serves one thread at a time (others wait for it).
#[pyclass(name = "Controller", module = "sperseus", frozen)]
pub struct PyController {
    inner: Mutex<Controller>,
    state_vars: Vec<(String, Vec<String>)>,
    obs_vars: Vec<(String, Vec<String>)>,
    actions: Vec<String>,
}

impl PyController {
    /// Runs `f` on the controller with the GIL released; maps its errors.
    fn with<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Controller) -> Result<T, Fail> + Send,
    ) -> PyResult<T> {
        match py.detach(|| guarded(|| f(&mut lock(&self.inner))))? {
            Ok(x) => Ok(x),
            Err(Fail::Control(e)) => Err(control_error(py, &e)),
            Err(Fail::Name(m)) => Err(PyValueError::new_err(m)),
        }
    }

    /// The decision now, or `None` when a finite horizon has ended.
    fn next(c: &mut Controller) -> Result<Option<PyDecision>, Fail> {
        if c.is_done() {
            return Ok(None);
        }
        let d = c.action()?;
        Ok(Some(PyDecision::of(c, &d)))
    }
}

#[pymethods]
impl PyController {
    #[new]
    #[pyo3(signature = (model, policy, belief = "auto"))]
    fn new(py: Python<'_>, model: &PyModel, policy: &PyPolicy, belief: &str) -> PyResult<Self> {
        let mode: sperseus::run::BeliefMode = belief.parse().map_err(PyValueError::new_err)?;
        let replica = py.detach(|| model.replica())?;
        let file = &policy.file;
        let ctrl = py
            .detach(|| guarded(|| Controller::with_belief(replica, file, mode)))?
            .map_err(|e| control_error(py, &e))?;
        Ok(PyController {
            inner: Mutex::new(ctrl),
            state_vars: model.meta.state_vars.clone(),
            obs_vars: model.meta.obs_vars.clone(),
            actions: model.meta.actions.clone(),
        })
    }

    /// Starts an episode from the model's initial belief, or, with `state`
    /// (`{"var": "value"}` for every state variable), at that known state.
    /// Returns the first decision.
    #[pyo3(signature = (state = None))]
    fn reset(&self, py: Python<'_>, state: Option<&Bound<'_, PyDict>>) -> PyResult<PyDecision> {
        let given = state.map(pairs).transpose()?;
        let vars = &self.state_vars;
        self.with(py, |c| {
            match &given {
                None => c.reset()?,
                Some(p) => {
                    let s = indices("state", vars, p).map_err(Fail::Name)?;
                    c.reset_to_state(&s)?
                }
            }
            let d = c.action()?;
            Ok(PyDecision::of(c, &d))
        })
    }

    /// Reports what was observed after the current decision's action (POMDP
    /// policies: every observation variable; MDP policies: the next state,
    /// every state variable) and returns the next decision, or `None` when a
    /// finite horizon has ended. An impossible observation raises
    /// `ImpossibleObservation` and leaves the belief unchanged.
    fn observe(
        &self,
        py: Python<'_>,
        observation: &Bound<'_, PyDict>,
    ) -> PyResult<Option<PyDecision>> {
        let given = pairs(observation)?;
        let (obs, states) = (&self.obs_vars, &self.state_vars);
        self.with(py, |c| {
            if !c.is_started() {
                return Err(ControlError::NotStarted.into());
            }
            let values = if c.is_mdp() {
                indices("state", states, &given)
            } else {
                indices("observation", obs, &given)
            }
            .map_err(Fail::Name)?;
            c.observe(&values)?;
            Self::next(c)
        })
    }

    /// Overrides the action of the current step; returns the decision with it
    /// (its value is that of the best vector with this action, NaN if none).
    /// Raises `ActionNotAllowed` when the model's constraints refuse it.
    fn act(&self, py: Python<'_>, action: &str) -> PyResult<PyDecision> {
        let Some(a) = self.actions.iter().position(|x| x == action) else {
            return Err(PyValueError::new_err(format!(
                "unknown action `{action}` (actions: {})",
                self.actions.join(", ")
            )));
        };
        self.with(py, |c| {
            let d = c.act(a)?;
            Ok(PyDecision::of(c, &d))
        })
    }

    /// The decision of the current step (the policy's, or the one set by
    /// `act`).
    fn decision(&self, py: Python<'_>) -> PyResult<PyDecision> {
        self.with(py, |c| {
            let d = c.action()?;
            Ok(PyDecision::of(c, &d))
        })
    }

    /// The policy's value of the current belief (the current decision's value).
    fn value(&self, py: Python<'_>) -> PyResult<f64> {
        self.with(py, |c| Ok(c.action()?.value))
    }

    /// The marginal distribution of every state variable under the current
    /// belief: name -> probabilities in the order of the variable's values
    /// (`Model.state_vars`), as numpy arrays when numpy is installed, else as
    /// lists.
    fn belief<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let marginals = self.with(py, |c| Ok(c.belief_marginals()?))?;
        let numpy = py.import("numpy").ok();
        let d = PyDict::new(py);
        for ((name, _), m) in self.state_vars.iter().zip(marginals) {
            let list = PyList::new(py, m)?;
            match &numpy {
                Some(np) => d.set_item(name, np.call_method1("array", (list, "float64"))?)?,
                None => d.set_item(name, list)?,
            }
        }
        Ok(d)
    }

    /// The actions the model's constraints allow now (every action when
    /// unconstrained).
    fn allowed_actions(&self, py: Python<'_>) -> PyResult<Vec<String>> {
        let actions = &self.actions;
        self.with(py, |c| {
            Ok(c.allowed_actions()
                .into_iter()
                .map(|a| actions[a].clone())
                .collect())
        })
    }

    /// Decisions observed so far in this episode.
    #[getter]
    fn step(&self, py: Python<'_>) -> PyResult<usize> {
        self.with(py, |c| Ok(c.step()))
    }

    /// Whether a finite horizon has ended (reset to start again).
    #[getter]
    fn done(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |c| Ok(c.is_done()))
    }

    /// The number of decisions of a finite-horizon policy (`None`: stationary).
    #[getter]
    fn horizon(&self, py: Python<'_>) -> PyResult<Option<usize>> {
        self.with(py, |c| Ok(c.horizon()))
    }

    /// Whether the policy is an MDP policy (it observes the next state).
    #[getter]
    fn is_mdp(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |c| Ok(c.is_mdp()))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let (file, step, started) = self.with(py, |c| {
            Ok((c.model().file.clone(), c.step(), c.is_started()))
        })?;
        Ok(if started {
            format!(
                "<sperseus.Controller for {}: step {step}>",
                crate::quote(&file)
            )
        } else {
            format!(
                "<sperseus.Controller for {}: not started>",
                crate::quote(&file)
            )
        })
    }
}
