//! Helpers shared by the builders of models read from the flat and XML formats
//! ([`super::flat`], [`super::pomdpx`]): diagnostics for diagram failures, the default
//! tolerance of format.md, and the final assembly of a [`Model`].

use add::{Add, AddError, Manager};

use super::{Action, Model, ObsVar, StateVar};
use crate::format::{Diagnostic, ErrorKind, Severity, Span};

/// A diagram operation that failed while building a model (node limit, invalid input).
pub(super) fn add_err(file: &str, text: &[u8], e: AddError, span: Span) -> Diagnostic {
    Diagnostic::new(
        Severity::Error,
        ErrorKind::Semantic,
        file,
        text,
        span,
        format!("cannot build this diagram: {e}"),
        "while compiling this function",
    )
}

/// The parts of a model that a builder produces.
pub(super) struct Parts {
    pub file: String,
    pub mgr: Manager,
    pub state_vars: Vec<StateVar>,
    pub obs_vars: Vec<ObsVar>,
    pub actions: Vec<Action>,
    pub init: Add,
    /// State variables known before the first decision (see [`Model::known_at_start`]).
    pub known_at_start: Vec<usize>,
    pub discount: f64,
    pub warnings: Vec<Diagnostic>,
}

/// Assembles a model, with its fingerprint and the default tolerance of the flat formats, which
/// give none: `1e-5 * (Rmax - Rmin)`, format.md's default times `1 - min(0.95, discount)`. A
/// Bellman residual `e` bounds the loss by about `e / (1 - discount)`, so this keeps it near `1e-5`
/// of the range of discounted values; format.md's looser default stops Perseus on tiger.95 at
/// 19.12 (1.3% below the optimum 19.3714).
pub(super) fn assemble(p: Parts) -> Result<Model, AddError> {
    let Parts {
        file,
        mut mgr,
        state_vars,
        obs_vars,
        actions,
        init,
        known_at_start,
        discount,
        warnings,
    } = p;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for a in &actions {
        lo = lo.min(mgr.leaf_min(a.reward)?);
        hi = hi.max(mgr.leaf_max(a.reward)?);
    }
    let spread = if hi >= lo { hi - lo } else { 0.0 };
    let tolerance = 1e-5 * spread;
    let mut model = Model {
        file,
        mgr,
        state_vars,
        obs_vars,
        actions,
        ir_factors: Vec::new(),
        init,
        extra_inits: Vec::new(),
        known_at_start,
        adjuncts: Vec::new(),
        discount,
        tolerance,
        tolerance_given: false,
        horizon: None,
        warnings,
        fingerprint: String::new(),
        constraints: None,
    };
    model.fingerprint = super::fingerprint::fingerprint(&model);
    Ok(model)
}
