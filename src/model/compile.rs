//! From a resolved [`ModelAst`] to ADDs: diagram compilation, the semantic checks of
//! format.md (normalisation, non-negativity, acyclic synchronic arcs), expected
//! rewards, the initial belief, the default tolerance and the fingerprint.

use add::{Add, AddError, Manager, Var};

use super::{Action, IrFactor, Model, ObsVar, StateVar};
use crate::format::{
    Diagnostic, ErrorKind, Expr, ExprKind, ModelAst, Severity, Span, VarKind, VarRef,
};

/// Probabilities must sum to 1 within this bound (format.md).
const SUM_TOLERANCE: f64 = 1e-6;

struct Ctx<'a> {
    ast: &'a ModelAst,
    mgr: Manager,
    state: Vec<StateVar>,
    obs: Vec<ObsVar>,
    named: Vec<Option<Add>>,
    in_progress: Vec<bool>,
    warnings: Vec<Diagnostic>,
}

type R<T> = Result<T, Diagnostic>;

impl Ctx<'_> {
    fn err(
        &self,
        kind: ErrorKind,
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        self.ast
            .diagnostic(Severity::Error, kind, span, message, label)
    }

    fn add_err(&self, e: AddError, span: Span) -> Diagnostic {
        self.err(
            ErrorKind::Semantic,
            span,
            format!("cannot build this diagram: {e}"),
            "while compiling this diagram",
        )
    }

    fn var(&self, v: VarRef) -> Var {
        match v.kind {
            VarKind::State if v.primed => self.state[v.index].next,
            VarKind::State => self.state[v.index].var,
            VarKind::Observation => self.obs[v.index].var,
        }
    }

    fn compile(&mut self, e: &Expr) -> R<Add> {
        let span = e.span;
        let r: Result<Add, AddError> = match &e.kind {
            ExprKind::Const(c) => self.mgr.constant(*c),
            ExprKind::Node { var, children } => {
                let v = self.var(*var);
                let mut kids = vec![self.mgr.zero(); self.mgr.arity(v)];
                for (j, child) in children {
                    kids[*j] = self.compile(child)?;
                }
                self.mgr.decision(v, &kids)
            }
            ExprKind::Product(xs) => self.fold(xs, span, |m, a, b| m.times(a, b))?,
            ExprKind::Sum(xs) => self.fold(xs, span, |m, a, b| m.plus(a, b))?,
            ExprKind::Difference(xs) => self.fold(xs, span, |m, a, b| m.minus(a, b))?,
            ExprKind::Quotient(xs) => {
                let r = self.fold(xs, span, |m, a, b| m.divide(a, b));
                match r {
                    Err(d) if d.kind == ErrorKind::Semantic => {
                        return Err(self.err(
                            ErrorKind::Semantic,
                            span,
                            "division by zero in `[$ ...]`",
                            "a divisor is 0 where the dividend is 0 too",
                        ))
                    }
                    r => r?,
                }
            }
            ExprKind::Normalize { var, expr } => {
                let f = self.compile(expr)?;
                let v = self.var(*var);
                safe_normalize(&mut self.mgr, f, &[v])
            }
            ExprKind::NormalizeState(expr) => {
                let f = self.compile(expr)?;
                let vars: Vec<Var> = self.state.iter().map(|s| s.var).collect();
                safe_normalize(&mut self.mgr, f, &vars)
            }
            ExprKind::Named(i) => return self.named(*i, span),
            ExprKind::Same(i) => {
                let (cur, next) = (self.state[*i].var, self.state[*i].next);
                let n = self.mgr.arity(cur);
                (|| {
                    let kids = (0..n)
                        .map(|j| self.mgr.indicator(next, j))
                        .collect::<Result<Vec<_>, _>>()?;
                    self.mgr.decision(cur, &kids)
                })()
            }
            ExprKind::Indicator { var, value } => {
                let v = self.var(*var);
                self.mgr.indicator(v, *value)
            }
        };
        r.map_err(|e| self.add_err(e, span))
    }

    fn fold(
        &mut self,
        xs: &[Expr],
        span: Span,
        op: impl Fn(&mut Manager, Add, Add) -> Result<Add, AddError>,
    ) -> R<Result<Add, AddError>> {
        let mut acc: Option<Add> = None;
        for x in xs {
            let f = self.compile(x)?;
            acc = Some(match acc {
                None => f,
                Some(a) => op(&mut self.mgr, a, f).map_err(|e| self.add_err(e, x.span))?,
            });
        }
        match acc {
            Some(a) => Ok(Ok(a)),
            None => Err(self.err(
                ErrorKind::Semantic,
                span,
                "empty operator",
                "expected at least one diagram",
            )),
        }
    }

    fn named(&mut self, i: usize, span: Span) -> R<Add> {
        if let Some(f) = self.named[i] {
            return Ok(f);
        }
        if self.in_progress[i] {
            return Err(self.err(
                ErrorKind::Semantic,
                span,
                format!("diagram `{}` refers to itself", self.ast.dds[i].name),
                "recursive reference",
            ));
        }
        self.in_progress[i] = true;
        let f = self.compile(&self.ast.dds[i].expr)?;
        self.in_progress[i] = false;
        self.named[i] = Some(f);
        Ok(f)
    }

    /// Describes an assignment as `var=value, ...` with model names.
    fn describe(&self, path: &[(Var, usize)]) -> String {
        if path.is_empty() {
            return "every assignment".to_string();
        }
        path.iter()
            .map(|&(v, j)| format!("{}={}", self.mgr.var_name(v), self.mgr.var_values(v)[j]))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Checks that `f >= 0` and that it sums to 1 over `var` (or divides by the sum
    /// when `unnormalized`). `what` names the function in messages.
    fn check_distribution(
        &mut self,
        f: Add,
        var: Var,
        unnormalized: bool,
        span: Span,
        what: &str,
    ) -> R<Add> {
        let m = &mut self.mgr;
        let min = m.leaf_min(f).map_err(|e| self.add_err(e, span))?;
        if min < 0.0 {
            let path = self
                .mgr
                .find_path(f, |x| x < 0.0)
                .map_err(|e| self.add_err(e, span))?;
            return Err(self.err(
                ErrorKind::NegativeProbability,
                span,
                format!(
                    "{what} has the negative probability {min} at {}",
                    self.describe(&path.unwrap_or_default())
                ),
                "expected probabilities in [0, 1]",
            ));
        }
        let sum = self
            .mgr
            .sum_out(f, &[var])
            .map_err(|e| self.add_err(e, span))?;
        if unnormalized {
            let zero = self
                .mgr
                .find_path(sum, |x| x == 0.0)
                .map_err(|e| self.add_err(e, span))?;
            let mut f = f;
            let mut sum = sum;
            if let Some(path) = zero {
                // Rows with no mass (e.g. counts estimated from data that never saw a
                // parent assignment) become uniform, with a warning.
                let w = self.ast.diagnostic(
                    Severity::Warning,
                    ErrorKind::NotNormalized,
                    span,
                    format!(
                        "{what} sums to 0 over `{}` at {} (and maybe elsewhere); using the uniform distribution there",
                        self.mgr.var_name(var),
                        self.describe(&path)
                    ),
                    "unnormalized function with an all-zero row",
                );
                self.warnings.push(w);
                let n = self.mgr.arity(var) as f64;
                let r: Result<(), AddError> = (|| {
                    let is_zero = self.mgr.unary(add::UnaryOp::Equal(0.0), sum)?;
                    let fill = self.mgr.scale(is_zero, 1.0 / n)?;
                    f = self.mgr.plus(f, fill)?;
                    sum = self.mgr.plus(sum, is_zero)?;
                    Ok(())
                })();
                r.map_err(|e| self.add_err(e, span))?;
            }
            return self.mgr.divide(f, sum).map_err(|e| self.add_err(e, span));
        }
        let bad = self
            .mgr
            .find_path(sum, |x| (x - 1.0).abs() > SUM_TOLERANCE)
            .map_err(|e| self.add_err(e, span))?;
        if let Some(path) = bad {
            let assignment: Vec<usize> = {
                let mut a = vec![0usize; self.mgr.var_count()];
                for &(v, j) in &path {
                    a[v.index()] = j;
                }
                a
            };
            let s = self.mgr.eval(sum, &assignment).unwrap_or(f64::NAN);
            let max_ = self.mgr.leaf_max(f).map_err(|e| self.add_err(e, span))?;
            let more = if max_ > 1.0 {
                format!(" (it has the probability {max_} > 1)")
            } else {
                String::new()
            };
            return Err(self.err(
                ErrorKind::NotNormalized,
                span,
                format!(
                    "{what} sums to {s} over `{}` at {}{more}",
                    self.mgr.var_name(var),
                    self.describe(&path)
                ),
                "expected a distribution summing to 1 (within 1e-6), or declare `unnormalized`",
            ));
        }
        Ok(f)
    }
}

/// `f / sum_vars f`, with 0 where the sum is 0.
fn safe_normalize(m: &mut Manager, f: Add, vars: &[Var]) -> Result<Add, AddError> {
    let s = m.sum_out(f, vars)?;
    let zero = m.unary(add::UnaryOp::Equal(0.0), s)?;
    let s = m.plus(s, zero)?;
    m.divide(f, s)
}

/// Compiles a resolved model into ADDs and checks it.
pub fn compile(ast: &ModelAst) -> Result<Model, Diagnostic> {
    let mut mgr = Manager::new();
    let mut ctx_err = None;
    let mut state = Vec::with_capacity(ast.state_vars.len());
    for d in &ast.state_vars {
        let values: Vec<&str> = d.values.iter().map(String::as_str).collect();
        let r = mgr.new_var_with_values(&d.name, &values).and_then(|var| {
            mgr.new_var_with_values(&format!("{}'", d.name), &values)
                .map(|next| (var, next))
        });
        match r {
            Ok((var, next)) => state.push(StateVar {
                name: d.name.clone(),
                values: d.values.clone(),
                var,
                next,
            }),
            Err(e) => {
                ctx_err = Some((e, d.span));
                break;
            }
        }
    }
    let mut obs = Vec::with_capacity(ast.obs_vars.len());
    if ctx_err.is_none() {
        for d in &ast.obs_vars {
            let values: Vec<&str> = d.values.iter().map(String::as_str).collect();
            match mgr.new_var_with_values(&format!("{}'", d.name), &values) {
                Ok(var) => obs.push(ObsVar {
                    name: d.name.clone(),
                    values: d.values.clone(),
                    var,
                }),
                Err(e) => {
                    ctx_err = Some((e, d.span));
                    break;
                }
            }
        }
    }
    let mut ctx = Ctx {
        ast,
        mgr,
        state,
        obs,
        named: vec![None; ast.dds.len()],
        in_progress: vec![false; ast.dds.len()],
        warnings: Vec::new(),
    };
    if let Some((e, span)) = ctx_err {
        return Err(ctx.err(
            ErrorKind::DuplicateVariable,
            span,
            format!("cannot declare this variable: {e}"),
            "here",
        ));
    }
    // Named diagrams are compiled on first use (in file order for the rest).
    for i in 0..ast.dds.len() {
        let span = ast.dds[i].span;
        ctx.named(i, span)?;
    }
    let next_vars: Vec<Var> = ctx.state.iter().map(|s| s.next).collect();
    let cur_vars: Vec<Var> = ctx.state.iter().map(|s| s.var).collect();
    let obs_vars: Vec<Var> = ctx.obs.iter().map(|o| o.var).collect();

    let reward = match &ast.reward {
        Some(e) => Some((ctx.compile(e)?, e.span)),
        None => None,
    };

    let mut actions = Vec::with_capacity(ast.actions.len());
    for a in &ast.actions {
        let mut cpts = Vec::with_capacity(a.cpts.len());
        for (i, e) in a.cpts.iter().enumerate() {
            let f = ctx.compile(e)?;
            let what = format!(
                "the CPT of `{}` in action `{}`",
                ast.state_vars[i].name, a.name
            );
            let f = ctx.check_distribution(f, next_vars[i], a.unnormalized, e.span, &what)?;
            cpts.push(f);
        }
        check_acyclic(&mut ctx, &cpts, &next_vars, a)?;
        for (i, &f) in cpts.iter().enumerate() {
            let sup = ctx
                .mgr
                .support_mask(f)
                .map_err(|e| ctx.add_err(e, a.cpts[i].span))?;
            if let Some(j) = obs_vars.iter().position(|o| sup[o.index()]) {
                return Err(ctx.err(
                    ErrorKind::Semantic,
                    a.cpts[i].span,
                    format!(
                        "in action `{}`, the CPT of `{}` depends on the observation variable `{}`",
                        a.name, ast.state_vars[i].name, ast.obs_vars[j].name
                    ),
                    "expected a function of state variables (observations come after the transition)",
                ));
            }
        }
        let mut obs_fns = Vec::with_capacity(a.observe.len());
        for (j, e) in a.observe.iter().enumerate() {
            let f = ctx.compile(e)?;
            let what = format!(
                "the observation function of `{}` in action `{}`",
                ast.obs_vars[j].name, a.name
            );
            let f = ctx.check_distribution(f, obs_vars[j], a.unnormalized, e.span, &what)?;
            obs_fns.push(f);
        }
        check_obs_acyclic(&mut ctx, &obs_fns, &obs_vars, a)?;
        // r(s, s') = reward - cost - |numeric cost|
        let span = a.span;
        let mut r = match reward {
            Some((f, _)) => f,
            None => ctx.mgr.zero(),
        };
        if let Some(c) = &a.cost {
            let cf = ctx.compile(c)?;
            r = ctx.mgr.minus(r, cf).map_err(|e| ctx.add_err(e, c.span))?;
        }
        if let Some(n) = a.numeric_cost {
            r = ctx
                .mgr
                .add_const(r, -n.abs())
                .map_err(|e| ctx.add_err(e, span))?;
        }
        let r = expected_reward(&mut ctx, r, &cpts, &next_vars, span)?;
        actions.push(Action {
            name: a.name.clone(),
            cpts,
            obs: obs_fns,
            reward: r,
        });
    }

    let mut ir_factors = Vec::with_capacity(ast.ir_actions.len());
    for ir in &ast.ir_actions {
        let mut rewards = Vec::with_capacity(ir.costs.len());
        for c in &ir.costs {
            let f = ctx.compile(c)?;
            let f = ctx
                .mgr
                .unary(add::UnaryOp::Neg, f)
                .map_err(|e| ctx.add_err(e, c.span))?;
            let sup = ctx
                .mgr
                .support_mask(f)
                .map_err(|e| ctx.add_err(e, c.span))?;
            if next_vars
                .iter()
                .chain(obs_vars.iter())
                .any(|v| sup[v.index()])
            {
                return Err(ctx.err(
                    ErrorKind::Semantic,
                    c.span,
                    format!(
                        "the cost of information action `{}` mentions a next-step variable",
                        ir.name
                    ),
                    "expected a function of the current state",
                ));
            }
            rewards.push(f);
        }
        ir_factors.push(IrFactor {
            name: ir.name.clone(),
            values: ir.values.clone(),
            rewards,
        });
    }

    let init_span = ast.spans.init.unwrap_or_default();
    let init = match &ast.init {
        Some(e) => {
            let f = ctx.compile(e)?;
            belief_from(&mut ctx, f, &cur_vars, e.span, "the initial belief")?
        }
        None => {
            let one = ctx.mgr.one();
            belief_from(&mut ctx, one, &cur_vars, init_span, "the initial belief")?
        }
    };
    let mut extra_inits = Vec::new();
    let mut adjuncts = Vec::new();
    for adj in &ast.adjunct_decls {
        let f = ctx.compile(&adj.expr)?;
        if adj.name.starts_with("init") {
            let b = belief_from(
                &mut ctx,
                f,
                &cur_vars,
                adj.expr.span,
                &format!("adjunct `{}`", adj.name),
            )?;
            extra_inits.push((adj.name.clone(), b));
        } else {
            adjuncts.push((adj.name.clone(), f));
        }
    }

    // Default tolerance: 1e-5 * (Rmax - Rmin) / (1 - min(0.95, discount)).
    let (mut rmin, mut rmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for a in &actions {
        let lo = ctx
            .mgr
            .leaf_min(a.reward)
            .map_err(|e| ctx.add_err(e, init_span))?;
        let hi = ctx
            .mgr
            .leaf_max(a.reward)
            .map_err(|e| ctx.add_err(e, init_span))?;
        rmin = rmin.min(lo);
        rmax = rmax.max(hi);
    }
    let spread = if rmax >= rmin { rmax - rmin } else { 0.0 };
    let default_tol = 1e-5 * spread / (1.0 - ast.discount.min(0.95));
    let tolerance = ast.tolerance.unwrap_or(default_tol);

    let mut warnings = ast.warnings.clone();
    warnings.append(&mut ctx.warnings);
    warnings.sort_by_key(|w| (w.line, w.column));

    let constraints = match &ast.constraints {
        Some(c) => {
            let obs: Vec<Var> = ctx.obs.iter().map(|o| o.var).collect();
            let compiled = super::constraints::compile(ast, c, &mut ctx.mgr, &obs)?;
            if compiled.is_vacuous() {
                // Nothing is restricted: the model is an ordinary POMDP (and
                // keeps the fingerprint it has without the block).
                warnings.push(ast.diagnostic(
                    crate::format::Severity::Warning,
                    crate::format::ErrorKind::Semantic,
                    c.span,
                    "the `constraints` block restricts nothing: every action is allowed after every action and observation",
                    "this block has no effect",
                ));
                warnings.sort_by_key(|w| (w.line, w.column));
                None
            } else {
                Some(compiled)
            }
        }
        None => None,
    };
    let mut model = Model {
        file: ast.file.clone(),
        mgr: ctx.mgr,
        state_vars: ctx.state,
        obs_vars: ctx.obs,
        actions,
        ir_factors,
        init,
        extra_inits,
        known_at_start: Vec::new(),
        adjuncts,
        discount: ast.discount,
        tolerance,
        tolerance_given: ast.tolerance.is_some(),
        horizon: ast.horizon,
        warnings,
        fingerprint: String::new(),
        constraints,
    };
    model.fingerprint = super::fingerprint::fingerprint(&model);
    Ok(model)
}

/// Rejects CPTs whose synchronic arcs (references to other next-step variables)
/// form a cycle: the product would not be a distribution.
fn check_acyclic(ctx: &mut Ctx, cpts: &[Add], next: &[Var], a: &crate::format::ActionAst) -> R<()> {
    let n = cpts.len();
    let mut deps: Vec<Vec<usize>> = Vec::with_capacity(n);
    for (i, &f) in cpts.iter().enumerate() {
        let sup = ctx
            .mgr
            .support_mask(f)
            .map_err(|e| ctx.add_err(e, a.span))?;
        deps.push((0..n).filter(|&k| k != i && sup[next[k].index()]).collect());
    }
    // Depth-first search for a cycle.
    let mut state = vec![0u8; n]; // 0 new, 1 on stack, 2 done
    for s in 0..n {
        if state[s] != 0 {
            continue;
        }
        let mut stack = vec![(s, 0usize)];
        state[s] = 1;
        while let Some(&mut (v, ref mut it)) = stack.last_mut() {
            if *it < deps[v].len() {
                let w = deps[v][*it];
                *it += 1;
                match state[w] {
                    0 => {
                        state[w] = 1;
                        stack.push((w, 0));
                    }
                    1 => {
                        return Err(ctx.err(
                            ErrorKind::Semantic,
                            a.cpts[v].span,
                            format!(
                                "in action `{}`, the CPTs of `{}` and `{}` depend on each other's next-step values",
                                a.name, ctx.state[v].name, ctx.state[w].name
                            ),
                            "synchronic arcs must not form a cycle",
                        ))
                    }
                    _ => {}
                }
            } else {
                state[v] = 2;
                stack.pop();
            }
        }
    }
    Ok(())
}

/// Rejects observation functions that depend on each other's values in a cycle
/// (their product would not be a distribution).
fn check_obs_acyclic(
    ctx: &mut Ctx,
    obs: &[Add],
    vars: &[Var],
    a: &crate::format::ActionAst,
) -> R<()> {
    let n = obs.len();
    let mut deps: Vec<Vec<usize>> = Vec::with_capacity(n);
    for (j, &f) in obs.iter().enumerate() {
        let sup = ctx
            .mgr
            .support_mask(f)
            .map_err(|e| ctx.add_err(e, a.span))?;
        deps.push((0..n).filter(|&k| k != j && sup[vars[k].index()]).collect());
    }
    if let Err((j, k)) = super::dependency_order(&deps) {
        return Err(ctx.err(
            ErrorKind::Semantic,
            a.observe[j].span,
            format!(
                "in action `{}`, the observation functions of `{}` and `{}` depend on each other",
                a.name, ctx.obs[j].name, ctx.obs[k].name
            ),
            "observation functions must not depend on each other in a cycle",
        ));
    }
    Ok(())
}

/// `R_a(s) = sum_{s'} r(s, s') prod_i P_a(s_i' | ...)`, or `r` itself when it does
/// not mention next-step variables.
fn expected_reward(ctx: &mut Ctx, r: Add, cpts: &[Add], next: &[Var], span: Span) -> R<Add> {
    super::sum_over_next(&mut ctx.mgr, &[r], cpts, next).map_err(|e| ctx.add_err(e, span))
}

/// Normalises a belief over the current state variables (primed references are
/// read as current ones); variables it does not mention become uniform.
fn belief_from(ctx: &mut Ctx, f: Add, cur: &[Var], span: Span, what: &str) -> R<Add> {
    let sup = ctx.mgr.support_mask(f).map_err(|e| ctx.add_err(e, span))?;
    let mut f = f;
    if ctx.state.iter().any(|s| sup[s.next.index()]) {
        let pairs: Vec<(Var, Var)> = ctx
            .state
            .iter()
            .filter(|s| !sup[s.var.index()])
            .map(|s| (s.next, s.var))
            .collect();
        if pairs.len() < ctx.state.iter().filter(|s| sup[s.next.index()]).count() {
            return Err(ctx.err(
                ErrorKind::Semantic,
                span,
                format!("{what} mentions both the current and the next-step copy of a variable"),
                "expected a distribution over the state variables",
            ));
        }
        f = ctx
            .mgr
            .rename(f, &pairs)
            .map_err(|e| ctx.add_err(e, span))?;
    }
    if ctx.obs.iter().any(|o| sup[o.var.index()]) {
        return Err(ctx.err(
            ErrorKind::Semantic,
            span,
            format!("{what} mentions an observation variable"),
            "expected a distribution over the state variables",
        ));
    }
    let min = ctx.mgr.leaf_min(f).map_err(|e| ctx.add_err(e, span))?;
    if min < 0.0 {
        return Err(ctx.err(
            ErrorKind::NegativeProbability,
            span,
            format!("{what} has the negative value {min}"),
            "expected probabilities in [0, 1]",
        ));
    }
    let total = ctx.mgr.sum_out(f, cur).map_err(|e| ctx.add_err(e, span))?;
    let t = ctx
        .mgr
        .constant_value(total)
        .map_err(|e| ctx.add_err(e, span))?
        .unwrap_or(0.0);
    if t.is_nan() || t <= 0.0 || !t.is_finite() {
        return Err(ctx.err(
            ErrorKind::NotNormalized,
            span,
            format!("{what} sums to {t} over the states"),
            "expected a positive total probability",
        ));
    }
    ctx.mgr.scale(f, 1.0 / t).map_err(|e| ctx.add_err(e, span))
}
