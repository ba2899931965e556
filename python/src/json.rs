//! Values the CLI prints as JSON, given to Python as the same objects
//! `json.loads` makes of the CLI's output (so `Model.info()` equals
//! `json.loads(<info --json>)`, and so on).

use pyo3::prelude::*;
use serde::Serialize;

use crate::errors::internal_error;

/// `json.loads(serde_json::to_string(value))`.
pub(crate) fn to_py<'py>(py: Python<'py>, value: &impl Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| internal_error(&format!("cannot serialise to JSON: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}
