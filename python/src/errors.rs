//! The Python exceptions of the package and the mapping of the library's
//! errors to them.
//!
//! ```text
//! SperseusError (Exception)
//! ├── ModelError               a model that cannot be read: .file .line .column .kind ...
//! ├── PolicyError              a policy file that cannot be read, written or used
//! ├── SolveError               a solve that failed (diagram limits, memory)
//! └── ControlError             a controller command that cannot be carried out
//!     ├── ImpossibleObservation  probability zero under the belief: .action .observation
//!     ├── UnobservableObservation  an observation the model never delivers online
//!     ├── ActionNotAllowed       refused by the model's constraints: .action .allowed
//!     └── HorizonEnded           a finite-horizon policy's last decision was observed
//! ModelWarning (UserWarning)   the warnings of loading a model
//! ```
//!
//! Bad arguments (unknown names, invalid option values) raise `ValueError` or
//! `TypeError`, as Python functions do.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;

use sperseus::format::Diagnostic;
use sperseus::policy::PolicyError as LibPolicyError;
use sperseus::run::belief::BeliefError;
use sperseus::run::ControlError as LibControlError;

create_exception!(
    sperseus,
    SperseusError,
    PyException,
    "Base class of the errors sperseus raises."
);
create_exception!(
    sperseus,
    ModelError,
    SperseusError,
    "A model file that cannot be read. `str(e)` is the positioned diagnostic (file:line:column, \
     the source line and a caret); the attributes `file`, `line`, `column` (1-based), `kind`, \
     `message`, `label`, `notes` and `source_line` give its parts."
);
create_exception!(
    sperseus,
    PolicyError,
    SperseusError,
    "A policy file that cannot be read or written, or a policy solved for another model."
);
create_exception!(
    sperseus,
    SolveError,
    SperseusError,
    "A solve that failed: a diagram operation ran out of memory or failed."
);
create_exception!(
    sperseus,
    ControlError,
    SperseusError,
    "A controller command that cannot be carried out (the controller is unchanged)."
);
create_exception!(
    sperseus,
    ImpossibleObservation,
    ControlError,
    "An observation of probability zero under the belief and the last action; the belief is \
     unchanged. Attributes: `action`, `observation`."
);
create_exception!(
    sperseus,
    UnobservableObservation,
    ControlError,
    "An observation that the model marks unobservable online: a controller never receives it."
);
create_exception!(
    sperseus,
    ActionNotAllowed,
    ControlError,
    "An action that the model's constraints do not allow after the last action and \
     observation. Attributes: `action`, `after`, `allowed` (a list of action names)."
);
create_exception!(
    sperseus,
    HorizonEnded,
    ControlError,
    "The last decision of a finite-horizon policy has been made and observed: reset first."
);
create_exception!(
    sperseus,
    ModelWarning,
    PyUserWarning,
    "A warning of loading a model (the message is the positioned diagnostic)."
);

/// Adds the exception classes to the module.
pub(crate) fn register(py: Python<'_>, m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SperseusError", py.get_type::<SperseusError>())?;
    m.add("ModelError", py.get_type::<ModelError>())?;
    m.add("PolicyError", py.get_type::<PolicyError>())?;
    m.add("SolveError", py.get_type::<SolveError>())?;
    m.add("ControlError", py.get_type::<ControlError>())?;
    m.add(
        "ImpossibleObservation",
        py.get_type::<ImpossibleObservation>(),
    )?;
    m.add(
        "UnobservableObservation",
        py.get_type::<UnobservableObservation>(),
    )?;
    m.add("ActionNotAllowed", py.get_type::<ActionNotAllowed>())?;
    m.add("HorizonEnded", py.get_type::<HorizonEnded>())?;
    m.add("ModelWarning", py.get_type::<ModelWarning>())?;
    Ok(())
}

/// The text of a panic's payload.
pub(crate) fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// A `SperseusError` for a bug: a panic caught before it reached Python.
pub(crate) fn internal_error(message: &str) -> PyErr {
    SperseusError::new_err(format!(
        "internal error (a bug in sperseus, please report it): {message}"
    ))
}

/// `err` with attributes set by `set` on its value (plain instance attributes
/// of the exception object); the error of setting them if that fails.
fn with_attrs(
    py: Python<'_>,
    err: PyErr,
    set: impl FnOnce(&Bound<'_, pyo3::exceptions::PyBaseException>) -> PyResult<()>,
) -> PyErr {
    match set(err.value(py)) {
        Ok(()) => err,
        Err(e) => e,
    }
}

/// A `ModelError` from a loader's diagnostic.
pub(crate) fn model_error(py: Python<'_>, d: &Diagnostic) -> PyErr {
    with_attrs(py, ModelError::new_err(d.render()), |v| {
        v.setattr("file", d.file.as_ref())?;
        v.setattr("line", d.line)?;
        v.setattr("column", d.column)?;
        v.setattr("kind", format!("{:?}", d.kind))?;
        v.setattr("message", d.message.as_ref())?;
        v.setattr("label", d.label.as_ref())?;
        v.setattr("notes", PyList::new(py, &d.notes)?)?;
        v.setattr("source_line", d.source_line.as_ref())
    })
}

/// A `PolicyError`.
pub(crate) fn policy_error(e: &LibPolicyError) -> PyErr {
    PolicyError::new_err(e.to_string())
}

/// The exception of a failed controller command.
pub(crate) fn control_error(py: Python<'_>, e: &LibControlError) -> PyErr {
    let text = e.to_string();
    match e {
        LibControlError::Belief(BeliefError::ImpossibleObservation {
            action,
            observation,
        }) => with_attrs(py, ImpossibleObservation::new_err(text), |v| {
            v.setattr("action", action)?;
            v.setattr("observation", observation)
        }),
        LibControlError::NotAllowed {
            action,
            after,
            allowed,
        } => with_attrs(py, ActionNotAllowed::new_err(text), |v| {
            v.setattr("action", action)?;
            v.setattr("after", after)?;
            v.setattr("allowed", PyList::new(py, allowed.split_whitespace())?)
        }),
        LibControlError::Unobservable(_) => UnobservableObservation::new_err(text),
        LibControlError::HorizonEnded(_) => HorizonEnded::new_err(text),
        LibControlError::Policy(p) => policy_error(p),
        LibControlError::BadPolicy(_) => PolicyError::new_err(text),
        LibControlError::BadAction(_) | LibControlError::Belief(BeliefError::BadObservation(_)) => {
            PyValueError::new_err(text)
        }
        _ => ControlError::new_err(text),
    }
}
