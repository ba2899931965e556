//! Writing any [`Model`] in the Symbolic Perseus dialect: variables, the initial belief, each
//! action's CPTs, observation functions and expected reward (as `cost`, negated), information
//! actions, adjuncts, discount, tolerance and horizon. Diagram nodes with more than one parent
//! become `dd` definitions, so the file grows with the number of nodes, not of paths. Leaves are
//! written in Rust's shortest round-trip form, so loading the file back gives the same diagrams
//! (and the same fingerprint).

use std::fmt::Write as _;

use add::{Add, AddResult, Var};
use hashbrown::HashMap;

use super::ExportError;
use crate::format::lexer::{lex, Interner, TokenKind};
use crate::format::Source;
use crate::model::Model;

/// True when `s` is read by the SP lexer as one token that names a value (a name without a
/// trailing prime, a number or a word starting like one).
fn is_value_token(s: &str) -> bool {
    token_kind(s).is_some_and(|k| {
        matches!(
            k,
            TokenKind::Name { primed: false, .. } | TokenKind::Number(_) | TokenKind::DigitWord
        )
    })
}

/// True when `s` can name a variable, an action or a diagram.
fn is_name_token(s: &str) -> bool {
    token_kind(s).is_some_and(|k| matches!(k, TokenKind::Name { primed: false, .. }))
        && !KEYWORDS.contains(&s)
}

const KEYWORDS: &[&str] = &[
    "variables",
    "observations",
    "init",
    "belief",
    "endbelief",
    "unnormalized",
    "unnormalised",
    "dd",
    "enddd",
    "action",
    "endaction",
    "observe",
    "endobserve",
    "cost",
    "reward",
    "discount",
    "tolerance",
    "horizon",
    "adjunct",
    "IRaction",
    "values",
];

fn token_kind(s: &str) -> Option<TokenKind> {
    let src = Source {
        file: "",
        text: s.as_bytes(),
    };
    let mut interner = Interner::new();
    let toks = lex(&src, &mut interner).ok()?;
    match toks.as_slice() {
        [t, _eof] if t.span.start == 0 && t.span.end == s.len() => Some(t.kind),
        _ => None,
    }
}

/// Writes `model` in the Symbolic Perseus dialect.
pub fn to_sp(model: &mut Model) -> Result<String, ExportError> {
    check_names(model)?;
    let mut w = Writer::new(model);
    w.run(model).map_err(ExportError::Diagram)?;
    Ok(w.out)
}

fn check_names(model: &Model) -> Result<(), ExportError> {
    let bad = |what: &str, name: &str| {
        Err(ExportError::Name(format!(
            "the {what} `{name}` cannot be written in the Symbolic Perseus dialect (names start with a letter or `_` and hold letters, digits, `_ - .`)"
        )))
    };
    for v in &model.state_vars {
        if !is_name_token(&v.name) {
            return bad("state variable", &v.name);
        }
        for x in &v.values {
            if !is_value_token(x) {
                return bad("value", x);
            }
        }
    }
    for v in &model.obs_vars {
        if !is_name_token(&v.name) {
            return bad("observation variable", &v.name);
        }
        for x in &v.values {
            if !is_value_token(x) {
                return bad("value", x);
            }
        }
    }
    for a in &model.actions {
        if !is_name_token(&a.name) {
            return bad("action", &a.name);
        }
    }
    for f in &model.ir_factors {
        if !is_name_token(&f.name) {
            return bad("information action", &f.name);
        }
        for x in &f.values {
            if !is_value_token(x) {
                return bad("value", x);
            }
        }
    }
    for (n, _) in model.extra_inits.iter().chain(&model.adjuncts) {
        if !is_name_token(n) {
            return bad("adjunct", n);
        }
    }
    Ok(())
}

struct Writer {
    out: String,
    /// The written name of each manager variable.
    names: Vec<String>,
    /// Names of shared nodes already defined.
    defined: HashMap<Add, String>,
    /// Reference counts of internal nodes over everything written.
    refs: HashMap<Add, u32>,
    prefix: String,
}

impl Writer {
    fn new(model: &Model) -> Writer {
        let mut names = vec![String::new(); model.mgr.var_count()];
        for v in &model.state_vars {
            names[v.var.index()] = v.name.clone();
            names[v.next.index()] = format!("{}'", v.name);
        }
        for o in &model.obs_vars {
            names[o.var.index()] = format!("{}'", o.name);
        }
        let mut prefix = String::from("_dd");
        while model
            .state_vars
            .iter()
            .map(|v| &v.name)
            .chain(model.obs_vars.iter().map(|v| &v.name))
            .any(|n| n.starts_with(&prefix) || format!("SAME{n}").starts_with(&prefix))
        {
            prefix.push('_');
        }
        Writer {
            out: String::new(),
            names,
            defined: HashMap::new(),
            refs: HashMap::new(),
            prefix,
        }
    }

    fn count(&mut self, model: &Model, f: Add) -> AddResult<()> {
        let mut stack = vec![f];
        while let Some(g) = stack.pop() {
            if model.mgr.top_var(g)?.is_none() {
                continue;
            }
            let c = self.refs.entry(g).or_insert(0);
            *c += 1;
            if *c == 1 {
                stack.extend(model.mgr.children(g)?);
            }
        }
        Ok(())
    }

    /// Defines (children first) every shared node under `f` not yet defined.
    fn define_shared(&mut self, model: &Model, f: Add) -> AddResult<()> {
        // Iterative post-order.
        let mut stack = vec![(f, false)];
        let mut seen: hashbrown::HashSet<Add> = hashbrown::HashSet::new();
        while let Some((g, expanded)) = stack.pop() {
            if model.mgr.top_var(g)?.is_none() || self.defined.contains_key(&g) {
                continue;
            }
            if expanded {
                if self.refs.get(&g).copied().unwrap_or(0) > 1 {
                    let name = format!("{}{}", self.prefix, self.defined.len());
                    let mut body = String::new();
                    self.expr(model, g, &mut body, true)?;
                    let _ = writeln!(self.out, "dd {name} {body} enddd");
                    self.defined.insert(g, name);
                }
                continue;
            }
            if !seen.insert(g) {
                continue;
            }
            stack.push((g, true));
            for k in model.mgr.children(g)? {
                stack.push((k, false));
            }
        }
        Ok(())
    }

    /// Writes `f`: a reference to a defined node, a constant or a decision node. `top`: `f`
    /// itself is being defined (so it is written out, not referenced).
    fn expr(&self, model: &Model, f: Add, out: &mut String, top: bool) -> AddResult<()> {
        if !top {
            if let Some(n) = self.defined.get(&f) {
                let _ = write!(out, "({n})");
                return Ok(());
            }
        }
        match model.mgr.top_var(f)? {
            None => {
                let v = model.mgr.constant_value(f)?.unwrap_or(0.0);
                let _ = write!(out, "({v:?})");
            }
            Some(var) => {
                let kids = model.mgr.children(f)?;
                let _ = write!(out, "({}", self.names[var.index()]);
                let values = model.mgr.var_values(var);
                for (j, k) in kids.iter().enumerate() {
                    if model.mgr.constant_value(*k)? == Some(0.0) {
                        continue;
                    }
                    let _ = write!(out, " ({} ", values[j]);
                    self.expr(model, *k, out, false)?;
                    out.push(')');
                }
                if kids
                    .iter()
                    .all(|&k| model.mgr.constant_value(k).ok().flatten() == Some(0.0))
                {
                    // Unreachable for a reduced diagram; keep the node well formed.
                    let _ = write!(out, " ({} (0.0))", values[0]);
                }
                out.push(')');
            }
        }
        Ok(())
    }

    fn diagram(&mut self, model: &Model, f: Add) -> AddResult<String> {
        let mut s = String::new();
        self.expr(model, f, &mut s, false)?;
        Ok(s)
    }

    fn run(&mut self, model: &mut Model) -> AddResult<()> {
        let neg: Vec<Add> = {
            let mut v = Vec::with_capacity(model.actions.len());
            for a in 0..model.actions.len() {
                let r = model.actions[a].reward;
                v.push(model.mgr.unary(add::UnaryOp::Neg, r)?);
            }
            v
        };
        let ir_costs: Vec<Vec<Add>> = {
            let mut out = Vec::new();
            for f in 0..model.ir_factors.len() {
                let mut v = Vec::new();
                for k in 0..model.ir_factors[f].rewards.len() {
                    let r = model.ir_factors[f].rewards[k];
                    v.push(model.mgr.unary(add::UnaryOp::Neg, r)?);
                }
                out.push(v);
            }
            out
        };
        let model: &Model = model;
        let mut roots = vec![model.init];
        for (a, act) in model.actions.iter().enumerate() {
            roots.extend_from_slice(&act.cpts);
            roots.extend_from_slice(&act.obs);
            roots.push(neg[a]);
        }
        roots.extend(ir_costs.iter().flatten().copied());
        roots.extend(model.extra_inits.iter().chain(&model.adjuncts).map(|x| x.1));
        for &r in &roots {
            self.count(model, r)?;
        }
        let _ = writeln!(
            self.out,
            "// Written by sperseus convert from {} (Symbolic Perseus dialect).",
            model.file
        );
        let _ = write!(self.out, "(variables");
        for v in &model.state_vars {
            let _ = write!(self.out, " ({} {})", v.name, v.values.join(" "));
        }
        self.out.push_str(")\n");
        if !model.obs_vars.is_empty() {
            let _ = write!(self.out, "(observations");
            for v in &model.obs_vars {
                let _ = write!(self.out, " ({} {})", v.name, v.values.join(" "));
            }
            self.out.push_str(")\n");
        }
        for &r in &roots {
            self.define_shared(model, r)?;
        }
        let init = self.diagram(model, model.init)?;
        let _ = writeln!(self.out, "init {init}");
        for (a, act) in model.actions.iter().enumerate() {
            let _ = writeln!(self.out, "action {}", act.name);
            for (i, v) in model.state_vars.iter().enumerate() {
                let d = self.diagram(model, act.cpts[i])?;
                let _ = writeln!(self.out, "  {} {d}", v.name);
            }
            if !model.obs_vars.is_empty() {
                self.out.push_str("  observe\n");
                for (j, o) in model.obs_vars.iter().enumerate() {
                    let d = self.diagram(model, act.obs[j])?;
                    let _ = writeln!(self.out, "    {} {d}", o.name);
                }
                self.out.push_str("  endobserve\n");
            }
            let c = self.diagram(model, neg[a])?;
            let _ = writeln!(self.out, "  cost {c}");
            self.out.push_str("endaction\n");
        }
        for (f, ir) in model.ir_factors.iter().enumerate() {
            let _ = write!(
                self.out,
                "IRaction {} values ({}) cost (",
                ir.name,
                ir.values.join(" ")
            );
            for (k, v) in ir.values.iter().enumerate() {
                let d = self.diagram(model, ir_costs[f][k])?;
                let _ = write!(self.out, " {v} {d}");
            }
            self.out.push_str(" ) endaction\n");
        }
        self.out.push_str("reward (0.0)\n");
        for (n, f) in model.extra_inits.iter().chain(&model.adjuncts) {
            let d = self.diagram(model, *f)?;
            let _ = writeln!(self.out, "adjunct {n} {d}");
        }
        let _ = writeln!(self.out, "discount {:?}", model.discount);
        if model.tolerance_given {
            let _ = writeln!(self.out, "tolerance {:?}", model.tolerance);
        }
        if let Some(h) = model.horizon {
            let _ = writeln!(self.out, "horizon {h}");
        }
        let constraints = model.constraint_statements();
        if !constraints.is_empty() {
            self.out.push_str("constraints\n");
            for c in constraints {
                let _ = writeln!(self.out, "  {c}");
            }
            self.out.push_str("endconstraints\n");
        }
        Ok(())
    }
}

/// The written name of a manager variable (for tests and messages).
pub fn var_name(model: &Model, v: Var) -> String {
    for s in &model.state_vars {
        if s.var == v {
            return s.name.clone();
        }
        if s.next == v {
            return format!("{}'", s.name);
        }
    }
    for o in &model.obs_vars {
        if o.var == v {
            return format!("{}'", o.name);
        }
    }
    model.mgr.var_name(v).to_string()
}
