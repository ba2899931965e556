//! `sperseus._sperseus`, the native module of the `sperseus` Python package
//! (PyO3, abi3 for CPython >= 3.9).
//!
//! It wraps the `sperseus` library: [`model`] loads models (`sperseus.load`,
//! `sperseus.loads`, `Model`), [`solve`] solves them on a worker thread with
//! the GIL released (`sperseus.solve`, with Ctrl-C returning the best policy
//! so far), [`policy`] holds policy files (`Policy`, `sperseus.load_policy`),
//! [`control`] runs them step by step (`Controller`, `Decision`) and
//! [`simulate`] simulates them (`sperseus.simulate`). [`errors`] maps the
//! library's errors to Python exceptions; no Rust panic crosses into Python
//! ([`guarded`]).
//!
//! The Python package (`sperseus/__init__.py`) re-exports everything; its
//! typed interface is `sperseus/_sperseus.pyi`.

use pyo3::prelude::*;

mod control;
mod errors;
mod json;
mod model;
mod policy;
mod simulate;
mod solve;
mod worker;

use errors::internal_error;

/// Runs `f`, turning a Rust panic (a bug) into a `sperseus.SperseusError`
/// instead of letting it unwind into Python.
pub(crate) fn guarded<T>(f: impl FnOnce() -> T) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .map_err(|panic| internal_error(&errors::panic_message(panic.as_ref())))
}

/// Locks a mutex, recovering its data when a panic (caught by [`guarded`])
/// poisoned it.
pub(crate) fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `s` as Python's `repr` writes a str (single quotes unless `s` has one
/// and no double quote), for the `__repr__`s.
pub(crate) fn quote(s: &str) -> String {
    let q = if s.contains('\'') && !s.contains('"') {
        '"'
    } else {
        '\''
    };
    let mut out = String::with_capacity(s.len() + 2);
    out.push(q);
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c == q => {
                out.push('\\');
                out.push(c);
            }
            c if c.is_control() => out.push_str(&format!("\\x{:02x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push(q);
    out
}

/// The module `sperseus._sperseus`.
#[pymodule]
fn _sperseus(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<model::PyModel>()?;
    m.add_class::<policy::PyPolicy>()?;
    m.add_class::<control::PyController>()?;
    m.add_class::<control::PyDecision>()?;
    m.add_function(wrap_pyfunction!(model::load, m)?)?;
    m.add_function(wrap_pyfunction!(model::loads, m)?)?;
    m.add_function(wrap_pyfunction!(policy::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(solve::solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve::solve_options, m)?)?;
    m.add_function(wrap_pyfunction!(simulate::simulate, m)?)?;
    errors::register(py, m)?;
    Ok(())
}
