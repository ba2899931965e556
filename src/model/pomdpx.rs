//! A [`PomdpxAst`] (a POMDPX file) as a [`Model`], factored as written: each `<StateVar>` is a
//! state variable named by its `vnamePrev` (its `vnameCurr` is the next-step copy), each `<ObsVar>`
//! an observation variable, the values of the `<ActionVar>` the actions, and the rewards of all
//! `<RewardVar>`s are summed.
//!
//! A fully observed state variable (`fullyObs="true"`) becomes a partially observed one plus an
//! observation variable named by its `vnameCurr` that shows its next value exactly. As in
//! SARSOP's MOMDPs, the agent also knows its value at step 0: when the initial belief leaves it
//! uncertain, it is one of the model's [`Model::known_at_start`] variables. When every state
//! variable is fully observed, the model is an MDP (declared observations are then ignored, with
//! a warning).
//!
//! Checks, each positioned: unknown variable or value names, instances of the wrong length, tables
//! of the wrong size, negative probabilities, distributions that do not sum to 1 within
//! [`SUM_TOLERANCE`] (those within it are rescaled, with one warning), missing or duplicate
//! functions, parents a function may not have, and cyclic dependencies between next-step values.

use add::{Add, AddError, Manager, Var};
use hashbrown::HashMap;

use super::build::{add_err, assemble, Parts};
use super::{Action, Model, ObsVar, StateVar};
use crate::format::pomdp::SUM_TOLERANCE;
use crate::format::pomdpx::{Dag, Entry, Function, Parameter, PomdpxAst, TableValues, Word};
use crate::format::{Diagnostic, ErrorKind, Severity, Span};

type R<T> = Result<T, Diagnostic>;

/// The most cells a `TBL` parameter may span (its parents' and variables' sizes multiplied).
pub const MAX_TABLE_CELLS: usize = 1 << 26;

/// Reads a POMDPX file held in memory and builds its model.
pub fn load(file: &str, text: &[u8]) -> R<Model> {
    let ast = crate::format::pomdpx::parse(file, text)?;
    build(&ast)
}

/// What a name in a function refers to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    Action,
    /// State variable `i` at the current step (`vnamePrev`).
    Cur(usize),
    /// State variable `i` at the next step (`vnameCurr`).
    Next(usize),
    /// Observation variable `j` (declared ones first, then those of fully observed states).
    Obs(usize),
    /// Reward variable `k`.
    Reward(usize),
}

struct Ctx<'a> {
    ast: &'a PomdpxAst,
    mgr: Manager,
    slots: HashMap<&'a str, Slot>,
    state: Vec<StateVar>,
    obs: Vec<ObsVar>,
    /// For each manager variable, the name the file uses.
    shown: Vec<String>,
    actions: Vec<String>,
    rescaled: Option<(usize, f64, Span, String)>,
    warnings: Vec<Diagnostic>,
}

impl<'a> Ctx<'a> {
    fn err(
        &self,
        kind: ErrorKind,
        span: Span,
        msg: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        Diagnostic::new(
            Severity::Error,
            kind,
            &self.ast.file,
            &self.ast.source,
            span,
            msg,
            label,
        )
    }

    fn add(&self, e: AddError, span: Span) -> Diagnostic {
        add_err(&self.ast.file, &self.ast.source, e, span)
    }

    fn slot(&self, w: &Word) -> R<Slot> {
        self.slots.get(w.text.as_str()).copied().ok_or_else(|| {
            self.err(
                ErrorKind::UnknownVariable,
                w.span,
                format!("unknown variable `{}`", w.text),
                "expected a variable declared in <Variable>",
            )
        })
    }

    /// The manager variable and the values of a slot (`None` for the action and reward slots).
    fn var_of(&self, s: Slot) -> Option<(Var, &[String])> {
        match s {
            Slot::Cur(i) => Some((self.state[i].var, &self.state[i].values)),
            Slot::Next(i) => Some((self.state[i].next, &self.state[i].values)),
            Slot::Obs(j) => Some((self.obs[j].var, &self.obs[j].values)),
            Slot::Action | Slot::Reward(_) => None,
        }
    }

    fn values_of(&self, s: Slot) -> &[String] {
        match s {
            Slot::Action => &self.actions,
            Slot::Reward(_) => &[],
            _ => self.var_of(s).map_or(&[], |x| x.1),
        }
    }

    fn name_of(&self, s: Slot) -> String {
        match s {
            Slot::Action => self.ast.action.name.text.clone(),
            Slot::Cur(i) => self.ast.state_vars[i].prev.text.clone(),
            Slot::Next(i) => self.ast.state_vars[i].curr.text.clone(),
            Slot::Obs(j) => self.obs[j].name.clone(),
            Slot::Reward(k) => self.ast.reward_vars[k].name.text.clone(),
        }
    }

    /// A value token of variable `s`: a name or a value number.
    fn value(&self, s: Slot, w: &Word) -> R<usize> {
        let values = self.values_of(s);
        if let Some(i) = values.iter().position(|v| *v == w.text) {
            return Ok(i);
        }
        if let Ok(i) = w.text.parse::<usize>() {
            if i < values.len() {
                return Ok(i);
            }
        }
        let mut d = self.err(
            if s == Slot::Action {
                ErrorKind::UnknownAction
            } else {
                ErrorKind::UnknownValue
            },
            w.span,
            format!("`{}` is not a value of `{}`", w.text, self.name_of(s)),
            format!(
                "expected a value of `{}` (a name, a value number, `*` or `-`)",
                self.name_of(s)
            ),
        );
        if values.len() <= 12 {
            d = d.with_note(format!("its values are: {}", values.join(" ")));
        }
        Err(d)
    }

    fn describe(&self, path: &[(Var, usize)], action: Option<usize>) -> String {
        let mut parts: Vec<String> = Vec::new();
        if let Some(a) = action {
            parts.push(format!("{}={}", self.ast.action.name.text, self.actions[a]));
        }
        for &(v, j) in path {
            parts.push(format!(
                "{}={}",
                self.shown[v.index()],
                self.mgr.var_values(v)[j]
            ));
        }
        if parts.is_empty() {
            "every assignment".into()
        } else {
            parts.join(", ")
        }
    }
}

/// A function's diagrams: one per action, or one for all when the action is not a parent.
enum PerAction {
    All(Add),
    Each(Vec<Add>),
}

impl PerAction {
    fn get(&self, a: usize) -> Add {
        match self {
            PerAction::All(f) => *f,
            PerAction::Each(v) => v[a],
        }
    }
}

/// Builds the model of a parsed POMDPX file.
pub fn build(ast: &PomdpxAst) -> R<Model> {
    let mut mgr = Manager::new();
    let mut slots: HashMap<&str, Slot> = HashMap::new();
    let mut state = Vec::new();
    let mut shown = Vec::new();
    let all_observed = ast.state_vars.iter().all(|s| s.fully_observed);
    let mut warnings = ast.warnings.clone();
    let e = |ast: &PomdpxAst, e: AddError, span: Span| add_err(&ast.file, &ast.source, e, span);
    for (i, d) in ast.state_vars.iter().enumerate() {
        let values: Vec<&str> = d.values.iter().map(String::as_str).collect();
        let var = mgr
            .new_var_with_values(&d.prev.text, &values)
            .map_err(|x| e(ast, x, d.span))?;
        let next = mgr
            .new_var_with_values(&format!("{}'", d.prev.text), &values)
            .map_err(|x| e(ast, x, d.span))?;
        shown.push(d.prev.text.clone());
        shown.push(d.curr.text.clone());
        slots.insert(&d.prev.text, Slot::Cur(i));
        slots.insert(&d.curr.text, Slot::Next(i));
        state.push(StateVar {
            name: d.prev.text.clone(),
            values: d.values.clone(),
            var,
            next,
        });
    }
    let mut obs = Vec::new();
    if !all_observed {
        for d in &ast.obs_vars {
            let values: Vec<&str> = d.values.iter().map(String::as_str).collect();
            let var = mgr
                .new_var_with_values(&format!("{}'", d.name.text), &values)
                .map_err(|x| e(ast, x, d.span))?;
            slots.insert(&d.name.text, Slot::Obs(obs.len()));
            shown.push(d.name.text.clone());
            obs.push(ObsVar {
                name: d.name.text.clone(),
                values: d.values.clone(),
                var,
            });
        }
        for d in ast.state_vars.iter().filter(|d| d.fully_observed) {
            let values: Vec<&str> = d.values.iter().map(String::as_str).collect();
            let var = mgr
                .new_var_with_values(&format!("{}'", d.curr.text), &values)
                .map_err(|x| e(ast, x, d.span))?;
            shown.push(format!("{} (observed)", d.curr.text));
            obs.push(ObsVar {
                name: d.curr.text.clone(),
                values: d.values.clone(),
                var,
            });
        }
    } else if let Some(d) = ast.obs_vars.first() {
        warnings.push(Diagnostic::new(
            Severity::Warning,
            ErrorKind::FullyObservedStart,
            &ast.file,
            &ast.source,
            d.span,
            "every state variable is fully observed: the model is an MDP and its observations are ignored",
            "ignored",
        ));
    }
    for (k, d) in ast.reward_vars.iter().enumerate() {
        slots.insert(&d.name.text, Slot::Reward(k));
    }
    slots.insert(&ast.action.name.text, Slot::Action);
    let mut ctx = Ctx {
        ast,
        mgr,
        slots,
        state,
        obs,
        shown,
        actions: ast.action.values.clone(),
        rescaled: None,
        warnings,
    };
    let n_actions = ctx.actions.len();
    let n_state = ctx.state.len();

    // Transitions.
    let tsec = ast.transition.1.unwrap_or(ast.root_span);
    let mut cpts: Vec<Option<PerAction>> = (0..n_state).map(|_| None).collect();
    let mut cpt_spans = vec![Span::default(); n_state];
    for f in &ast.transition.0 {
        let [v] = f.vars.as_slice() else {
            return Err(ctx.err(
                ErrorKind::Unsupported,
                f.vars[1].span,
                "a transition <CondProb> over several variables",
                "expected one next-step state variable per <CondProb>",
            ));
        };
        let i = match ctx.slot(v)? {
            Slot::Next(i) => i,
            other => {
                return Err(ctx.err(
                    ErrorKind::UnknownVariable,
                    v.span,
                    format!("<Var>{}</Var> in <StateTransitionFunction> is not a next-step state variable", v.text),
                    match other {
                        Slot::Cur(i) => format!("expected `{}` (the vnameCurr of this state variable)", ast.state_vars[i].curr.text),
                        _ => "expected the vnameCurr of a state variable".into(),
                    },
                ));
            }
        };
        if cpts[i].is_some() {
            return Err(ctx
                .err(
                    ErrorKind::DuplicateDefinition,
                    v.span,
                    format!("a second transition function of `{}`", v.text),
                    "expected one <CondProb> per state variable",
                )
                .with_note(format!("the first is at {}", line_col(&ctx, cpt_spans[i]))));
        }
        for p in &f.parents {
            match ctx.slot(p)? {
                Slot::Action | Slot::Cur(_) => {}
                Slot::Next(k) if k != i => {}
                _ => {
                    return Err(ctx.err(
                        ErrorKind::Semantic,
                        p.span,
                        format!("`{}` as a parent of a transition function", p.text),
                        "expected the action variable or state variables",
                    ))
                }
            }
        }
        cpt_spans[i] = f.span;
        cpts[i] = Some(function(&mut ctx, f, true)?);
    }
    let mut cpt_list = Vec::with_capacity(n_state);
    for (i, c) in cpts.into_iter().enumerate() {
        match c {
            Some(c) => cpt_list.push(c),
            None => {
                return Err(ctx.err(
                    ErrorKind::MissingCpt,
                    tsec,
                    format!(
                        "no transition function for `{}`",
                        ast.state_vars[i].curr.text
                    ),
                    format!(
                        "expected a <CondProb> with <Var>{}</Var> in <StateTransitionFunction>",
                        ast.state_vars[i].curr.text
                    ),
                ))
            }
        }
    }

    // Observations.
    let n_declared = if all_observed { 0 } else { ast.obs_vars.len() };
    let osec = ast.observation.1.unwrap_or(ast.root_span);
    let mut obs_fns: Vec<Option<PerAction>> = (0..ctx.obs.len()).map(|_| None).collect();
    let mut obs_spans = vec![Span::default(); ctx.obs.len()];
    if !all_observed {
        for f in &ast.observation.0 {
            let [v] = f.vars.as_slice() else {
                return Err(ctx.err(
                    ErrorKind::Unsupported,
                    f.vars[1].span,
                    "an observation <CondProb> over several variables",
                    "expected one observation variable per <CondProb>",
                ));
            };
            let j = match ctx.slot(v)? {
                Slot::Obs(j) if j < n_declared => j,
                _ => {
                    return Err(ctx.err(
                        ErrorKind::UnknownVariable,
                        v.span,
                        format!(
                            "<Var>{}</Var> in <ObsFunction> is not an observation variable",
                            v.text
                        ),
                        "expected the vname of an <ObsVar>",
                    ))
                }
            };
            if obs_fns[j].is_some() {
                return Err(ctx
                    .err(
                        ErrorKind::DuplicateDefinition,
                        v.span,
                        format!("a second observation function of `{}`", v.text),
                        "expected one <CondProb> per observation variable",
                    )
                    .with_note(format!("the first is at {}", line_col(&ctx, obs_spans[j]))));
            }
            for p in &f.parents {
                match ctx.slot(p)? {
                    Slot::Action | Slot::Cur(_) | Slot::Next(_) => {}
                    Slot::Obs(k) if k != j && k < n_declared => {}
                    _ => {
                        return Err(ctx.err(
                            ErrorKind::Semantic,
                            p.span,
                            format!("`{}` as a parent of an observation function", p.text),
                            "expected the action variable, state variables or other observation variables",
                        ))
                    }
                }
            }
            obs_spans[j] = f.span;
            obs_fns[j] = Some(function(&mut ctx, f, true)?);
        }
        // Fully observed state variables: an exact observation of the next value.
        let mut j = n_declared;
        for (i, d) in ast.state_vars.iter().enumerate() {
            if !d.fully_observed {
                continue;
            }
            let (next, o) = (ctx.state[i].next, ctx.obs[j].var);
            let n = ctx.mgr.arity(next);
            let f = (|| {
                let kids = (0..n)
                    .map(|k| ctx.mgr.indicator(o, k))
                    .collect::<Result<Vec<_>, _>>()?;
                ctx.mgr.decision(next, &kids)
            })()
            .map_err(|x| ctx.add(x, d.span))?;
            obs_fns[j] = Some(PerAction::All(f));
            j += 1;
        }
    }
    let mut obs_list = Vec::with_capacity(obs_fns.len());
    for (j, o) in obs_fns.into_iter().enumerate() {
        match o {
            Some(o) => obs_list.push(o),
            None => {
                return Err(ctx.err(
                    ErrorKind::MissingObservation,
                    osec,
                    format!("no observation function for `{}`", ctx.obs[j].name),
                    format!(
                        "expected a <CondProb> with <Var>{}</Var> in <ObsFunction>",
                        ctx.obs[j].name
                    ),
                ))
            }
        }
    }

    // Initial belief: a product of factors covering every state variable once.
    let isec = ast.initial.1.unwrap_or(ast.root_span);
    let mut covered: Vec<Option<Span>> = vec![None; n_state];
    let mut init = ctx.mgr.one();
    for f in &ast.initial.0 {
        for v in &f.vars {
            let i = match ctx.slot(v)? {
                Slot::Cur(i) | Slot::Next(i) => i,
                _ => {
                    return Err(ctx.err(
                        ErrorKind::UnknownVariable,
                        v.span,
                        format!(
                            "<Var>{}</Var> in <InitialStateBelief> is not a state variable",
                            v.text
                        ),
                        "expected the vnamePrev of a state variable",
                    ))
                }
            };
            if let Some(first) = covered[i] {
                return Err(ctx
                    .err(
                        ErrorKind::DuplicateDefinition,
                        v.span,
                        format!("a second initial belief of `{}`", v.text),
                        "expected each state variable in one <CondProb> of <InitialStateBelief>",
                    )
                    .with_note(format!("the first is at {}", line_col(&ctx, first))));
            }
            covered[i] = Some(v.span);
        }
        for p in &f.parents {
            if !matches!(ctx.slot(p)?, Slot::Cur(_)) {
                return Err(ctx.err(
                    ErrorKind::Semantic,
                    p.span,
                    format!("`{}` as a parent of an initial belief", p.text),
                    "expected `null` or state variables (vnamePrev)",
                ));
            }
        }
        let g = match function(&mut ctx, f, true)? {
            PerAction::All(g) => g,
            PerAction::Each(v) => v[0],
        };
        // Read next-step names as current ones.
        let pairs: Vec<(Var, Var)> = ctx.state.iter().map(|s| (s.next, s.var)).collect();
        let g = ctx.mgr.rename(g, &pairs).map_err(|x| ctx.add(x, f.span))?;
        init = ctx.mgr.times(init, g).map_err(|x| ctx.add(x, f.span))?;
    }
    if let Some(i) = covered.iter().position(Option::is_none) {
        return Err(ctx.err(
            ErrorKind::MissingCpt,
            isec,
            format!("no initial belief for `{}`", ast.state_vars[i].prev.text),
            format!(
                "expected a <CondProb> with <Var>{}</Var> in <InitialStateBelief>",
                ast.state_vars[i].prev.text
            ),
        ));
    }
    let cur: Vec<Var> = ctx.state.iter().map(|s| s.var).collect();
    let total = ctx
        .mgr
        .sum_out(init, &cur)
        .and_then(|t| ctx.mgr.constant_value(t))
        .map_err(|x| ctx.add(x, isec))?
        .unwrap_or(0.0);
    if !(total > 0.0 && total.is_finite()) {
        return Err(ctx.err(
            ErrorKind::NotNormalized,
            isec,
            format!("the initial belief sums to {total}"),
            "expected a distribution over the states",
        ));
    }
    if total != 1.0 {
        init = ctx
            .mgr
            .scale(init, 1.0 / total)
            .map_err(|x| ctx.add(x, isec))?;
    }
    // Fully observed variables that the start leaves uncertain are known at step 0.
    let mut known_at_start = Vec::new();
    for (i, d) in ast.state_vars.iter().enumerate() {
        if !d.fully_observed || all_observed {
            continue;
        }
        let others: Vec<Var> = cur
            .iter()
            .copied()
            .filter(|&v| v != ctx.state[i].var)
            .collect();
        let marginal = ctx
            .mgr
            .sum_out(init, &others)
            .map_err(|x| ctx.add(x, isec))?;
        let hi = ctx.mgr.leaf_max(marginal).map_err(|x| ctx.add(x, isec))?;
        if hi < 1.0 - 1e-12 {
            known_at_start.push(i);
        }
    }
    let joint_values = known_at_start.iter().try_fold(1usize, |acc, &i| {
        acc.checked_mul(ast.state_vars[i].values.len())
    });
    if joint_values.is_none_or(|n| n > crate::model::MAX_KNOWN_STARTS) {
        // Too many joint values to split the start into: the agent learns them
        // from the first observation, which the warning says.
        for i in known_at_start.drain(..) {
            ctx.warnings.push(Diagnostic::new(
                Severity::Warning,
                ErrorKind::FullyObservedStart,
                &ast.file,
                &ast.source,
                covered[i].unwrap_or(isec),
                format!(
                    "`{}` is fully observed but its initial value is uncertain, and the fully \
                     observed variables have more than {} joint values: sperseus reveals it \
                     from the first observation on, SARSOP knows it at step 0",
                    ast.state_vars[i].prev.text,
                    crate::model::MAX_KNOWN_STARTS
                ),
                "an uncertain start of a fully observed variable",
            ));
        }
    }

    // Rewards: every reward variable's functions, summed.
    let rsec = ast.reward.1.unwrap_or(ast.root_span);
    let mut has_fn = vec![false; ast.reward_vars.len()];
    let mut reward_fns = Vec::new();
    for f in &ast.reward.0 {
        let [v] = f.vars.as_slice() else {
            return Err(ctx.err(
                ErrorKind::Unsupported,
                f.vars[1].span,
                "a <Func> over several variables",
                "expected one reward variable per <Func>",
            ));
        };
        let Slot::Reward(k) = ctx.slot(v)? else {
            return Err(ctx.err(
                ErrorKind::UnknownVariable,
                v.span,
                format!(
                    "<Var>{}</Var> in <RewardFunction> is not a reward variable",
                    v.text
                ),
                "expected the vname of a <RewardVar>",
            ));
        };
        has_fn[k] = true;
        for p in &f.parents {
            if let Slot::Reward(_) = ctx.slot(p)? {
                return Err(ctx.err(
                    ErrorKind::Semantic,
                    p.span,
                    format!("the reward variable `{}` as a parent", p.text),
                    "expected the action, state or observation variables",
                ));
            }
            if let Slot::Obs(j) = ctx.slot(p)? {
                if j >= n_declared {
                    return Err(ctx.err(
                        ErrorKind::UnknownVariable,
                        p.span,
                        format!("unknown variable `{}`", p.text),
                        "expected a variable declared in <Variable>",
                    ));
                }
            }
        }
        reward_fns.push((function(&mut ctx, f, false)?, f.span));
    }
    if let Some(k) = has_fn.iter().position(|&h| !h) {
        return Err(ctx.err(
            ErrorKind::MissingCpt,
            rsec,
            format!("no reward function for `{}`", ast.reward_vars[k].name.text),
            format!(
                "expected a <Func> with <Var>{}</Var> in <RewardFunction>",
                ast.reward_vars[k].name.text
            ),
        ));
    }

    // Synchronic arcs must not form a cycle.
    let next: Vec<Var> = ctx.state.iter().map(|s| s.next).collect();
    for a in 0..n_actions {
        let mut deps = Vec::with_capacity(n_state);
        for (i, c) in cpt_list.iter().enumerate() {
            let sup = ctx
                .mgr
                .support_mask(c.get(a))
                .map_err(|x| ctx.add(x, cpt_spans[i]))?;
            deps.push(
                (0..n_state)
                    .filter(|&k| k != i && sup[next[k].index()])
                    .collect(),
            );
        }
        if let Err((i, k)) = super::dependency_order(&deps) {
            return Err(ctx.err(
                ErrorKind::Semantic,
                cpt_spans[i],
                format!(
                    "for action `{}`, the transitions of `{}` and `{}` depend on each other's next values",
                    ctx.actions[a], ast.state_vars[i].curr.text, ast.state_vars[k].curr.text
                ),
                "dependencies between next-step values must not form a cycle",
            ));
        }
    }

    // Assemble the actions.
    let obs_vars: Vec<Var> = ctx.obs.iter().map(|o| o.var).collect();
    let mut actions = Vec::with_capacity(n_actions);
    for a in 0..n_actions {
        let cpts: Vec<Add> = cpt_list.iter().map(|c| c.get(a)).collect();
        let obsf: Vec<Add> = obs_list.iter().map(|o| o.get(a)).collect();
        let mut total = ctx.mgr.zero();
        for (f, span) in &reward_fns {
            let mut r = f.get(a);
            let sup = ctx.mgr.support_mask(r).map_err(|x| ctx.add(x, *span))?;
            if obs_vars.iter().any(|v| sup[v.index()]) {
                // Expected over the observations: multiply by every observation function.
                let mut factors = vec![r];
                factors.extend_from_slice(&obsf);
                r = ctx
                    .mgr
                    .multiply_sum_out(&factors, &obs_vars)
                    .map_err(|x| ctx.add(x, *span))?;
            }
            let r = super::sum_over_next(&mut ctx.mgr, &[r], &cpts, &next)
                .map_err(|x| ctx.add(x, *span))?;
            total = ctx.mgr.plus(total, r).map_err(|x| ctx.add(x, *span))?;
        }
        actions.push(Action {
            name: ctx.actions[a].clone(),
            cpts,
            obs: obsf,
            reward: total,
        });
    }
    if let Some((count, dev, span, what)) = ctx.rescaled.take() {
        ctx.warnings.push(Diagnostic::new(
            Severity::Warning,
            ErrorKind::Rescaled,
            &ast.file,
            &ast.source,
            span,
            format!(
                "{count} function(s) sum to 1 only within 1e-5 and were rescaled (the largest deviation, {dev:.2e}, is in {what})"
            ),
            "rescaled to sum to 1",
        ));
    }
    let mut warnings = std::mem::take(&mut ctx.warnings);
    warnings.sort_by_key(|w| (w.line, w.column));
    let Ctx {
        mgr, state, obs, ..
    } = ctx;
    let obs = if all_observed { Vec::new() } else { obs };
    assemble(Parts {
        file: ast.file.clone(),
        mgr,
        state_vars: state,
        obs_vars: obs,
        actions,
        init,
        known_at_start,
        discount: ast.discount,
        warnings,
    })
    .map_err(|x| add_err(&ast.file, &ast.source, x, ast.root_span))
}

fn line_col(ctx: &Ctx, span: Span) -> String {
    let d = ctx.err(ErrorKind::Io, span, "", "");
    format!("{}:{}", d.line, d.column)
}

/// The diagrams of a `<CondProb>` (`probability`: checked to be a distribution over its `<Var>`s,
/// rescaled when within the tolerance) or a `<Func>`.
fn function(ctx: &mut Ctx, f: &Function, probability: bool) -> R<PerAction> {
    // The dimensions: parents, then (for a CondProb) the variables.
    let mut dims: Vec<(Slot, Span)> = Vec::new();
    for w in f
        .parents
        .iter()
        .chain(if f.is_func { [].iter() } else { f.vars.iter() })
    {
        let s = ctx.slot(w)?;
        if let Some(&(_, first)) = dims.iter().find(|d| d.0 == s) {
            return Err(ctx
                .err(
                    ErrorKind::DuplicateVariable,
                    w.span,
                    format!("`{}` appears twice in this function", w.text),
                    "expected each variable once among <Parent> and <Var>",
                )
                .with_note(format!("first at {}", line_col(ctx, first))));
        }
        if let Slot::Reward(_) = s {
            return Err(ctx.err(
                ErrorKind::Semantic,
                w.span,
                format!(
                    "the reward variable `{}` in a conditional probability",
                    w.text
                ),
                "expected a state or observation variable",
            ));
        }
        dims.push((s, w.span));
    }
    let n_actions = ctx.actions.len();
    let per_action = match &f.parameter {
        Parameter::Table(entries) => table(ctx, f, &dims, entries)?,
        Parameter::Dd { dag, templates } => {
            let mut v = Vec::with_capacity(n_actions);
            for a in 0..n_actions {
                v.push(dd(ctx, dag, templates, a, 0)?);
            }
            if v.windows(2).all(|w| w[0] == w[1]) {
                PerAction::All(v[0])
            } else {
                PerAction::Each(v)
            }
        }
    };
    if !probability {
        return Ok(per_action);
    }
    let over: Vec<Var> = f
        .vars
        .iter()
        .filter_map(|w| ctx.slot(w).ok().and_then(|s| ctx.var_of(s)).map(|x| x.0))
        .collect();
    let check = |ctx: &mut Ctx, g: Add, action: Option<usize>| -> R<Add> {
        let what = || {
            let names: Vec<&str> = f.vars.iter().map(|w| w.text.as_str()).collect();
            format!("the distribution of `{}`", names.join(" "))
        };
        let min = ctx.mgr.leaf_min(g).map_err(|x| ctx.add(x, f.span))?;
        if min < 0.0 {
            let path = ctx
                .mgr
                .find_path(g, |x| x < 0.0)
                .map_err(|x| ctx.add(x, f.span))?
                .unwrap_or_default();
            return Err(ctx.err(
                ErrorKind::NegativeProbability,
                f.span,
                format!(
                    "{} has the negative probability {min} at {}",
                    what(),
                    ctx.describe(&path, action)
                ),
                "expected probabilities in [0, 1]",
            ));
        }
        let sum = ctx.mgr.sum_out(g, &over).map_err(|x| ctx.add(x, f.span))?;
        let bad = ctx
            .mgr
            .find_path(sum, |x| (x - 1.0).abs() > SUM_TOLERANCE)
            .map_err(|x| ctx.add(x, f.span))?;
        if let Some(path) = bad {
            let mut assign = vec![0usize; ctx.mgr.var_count()];
            for &(v, j) in &path {
                assign[v.index()] = j;
            }
            let s = ctx.mgr.eval(sum, &assign).unwrap_or(f64::NAN);
            return Err(ctx.err(
                ErrorKind::NotNormalized,
                f.span,
                format!("{} sums to {s} at {}", what(), ctx.describe(&path, action)),
                "expected a distribution summing to 1 (within 1e-5) at every parent assignment",
            ));
        }
        let (lo, hi) = ctx.mgr.leaf_range(sum).map_err(|x| ctx.add(x, f.span))?;
        let dev = (lo - 1.0).abs().max((hi - 1.0).abs());
        if dev > 1e-12 {
            let r = ctx.rescaled.get_or_insert((0, 0.0, f.span, String::new()));
            r.0 += 1;
            if dev >= r.1 {
                r.1 = dev;
                r.2 = f.span;
                r.3 = what();
            }
            return ctx.mgr.divide(g, sum).map_err(|x| ctx.add(x, f.span));
        }
        Ok(g)
    };
    Ok(match per_action {
        PerAction::All(g) => PerAction::All(check(ctx, g, None)?),
        PerAction::Each(v) => {
            let mut out = Vec::with_capacity(v.len());
            for (a, g) in v.into_iter().enumerate() {
                out.push(check(ctx, g, Some(a))?);
            }
            PerAction::Each(out)
        }
    })
}

/// The value an entry gives a cell, from the cell's indices.
type CellValue = Box<dyn Fn(&[usize]) -> f64>;

/// One instance token.
#[derive(Clone, Copy)]
enum Tok {
    Value(usize),
    Star,
    Dash,
}

/// A `TBL` parameter: a dense table over the dimensions, entries written in order.
fn table(ctx: &mut Ctx, f: &Function, dims: &[(Slot, Span)], entries: &[Entry]) -> R<PerAction> {
    let sizes: Vec<usize> = dims.iter().map(|d| ctx.values_of(d.0).len()).collect();
    let mut cells: usize = 1;
    for &s in &sizes {
        cells = cells.saturating_mul(s);
    }
    if cells > MAX_TABLE_CELLS {
        return Err(ctx.err(
            ErrorKind::Unsupported,
            f.span,
            format!("a table of {cells} cells"),
            format!("expected at most {MAX_TABLE_CELLS} cells (a DD parameter can describe larger functions)"),
        ));
    }
    let var_dims = if f.is_func { 0 } else { f.vars.len() };
    let mut data = vec![0.0; cells];
    let mut strides = vec![1usize; dims.len()];
    for k in (0..dims.len().saturating_sub(1)).rev() {
        strides[k] = strides[k + 1] * sizes[k + 1];
    }
    for e in entries {
        if e.instance.len() != dims.len() {
            let span = match (e.instance.first(), e.instance.last()) {
                (Some(a), Some(b)) => a.span.to(b.span),
                _ => e.span,
            };
            let names: Vec<String> = dims.iter().map(|d| ctx.name_of(d.0)).collect();
            return Err(ctx.err(
                ErrorKind::EntryCount,
                span,
                format!("an instance of {} token(s)", e.instance.len()),
                format!(
                    "expected {} tokens, one for each of: {}",
                    dims.len(),
                    names.join(" ")
                ),
            ));
        }
        let mut toks = Vec::with_capacity(dims.len());
        for (k, w) in e.instance.iter().enumerate() {
            toks.push(match w.text.as_str() {
                "*" => Tok::Star,
                "-" => Tok::Dash,
                _ => Tok::Value(ctx.value(dims[k].0, w)?),
            });
        }
        let dashes: Vec<usize> = (0..dims.len())
            .filter(|&k| matches!(toks[k], Tok::Dash))
            .collect();
        let needed: usize = dashes.iter().map(|&k| sizes[k]).product();
        let value_at: CellValue = match &e.values {
            TableValues::Numbers(v) => {
                if v.len() != needed {
                    return Err(ctx.err(
                        ErrorKind::EntryCount,
                        e.values_span,
                        format!("{} number(s) for this instance", v.len()),
                        format!(
                            "expected {needed}: one for each combination of the `-` positions' values, the last varying fastest"
                        ),
                    ));
                }
                let v = v.clone();
                let dashes = dashes.clone();
                let sizes = sizes.clone();
                Box::new(move |idx: &[usize]| {
                    let mut i = 0;
                    for &k in &dashes {
                        i = i * sizes[k] + idx[k];
                    }
                    v[i]
                })
            }
            TableValues::Identity => {
                if dashes.len() != 2 || sizes[dashes[0]] != sizes[dashes[1]] {
                    return Err(ctx.err(
                        ErrorKind::EntryCount,
                        e.values_span,
                        "`identity` for this instance",
                        "expected exactly two `-` positions over variables with the same number of values",
                    ));
                }
                let (p, q) = (dashes[0], dashes[1]);
                Box::new(move |idx: &[usize]| if idx[p] == idx[q] { 1.0 } else { 0.0 })
            }
            TableValues::Uniform => {
                let n: usize = sizes[dims.len() - var_dims..].iter().product();
                let u = 1.0 / n as f64;
                Box::new(move |_| u)
            }
        };
        // Every covered cell: `*` and `-` positions vary.
        let free: Vec<usize> = (0..dims.len())
            .filter(|&k| !matches!(toks[k], Tok::Value(_)))
            .collect();
        let mut idx: Vec<usize> = toks
            .iter()
            .map(|t| match t {
                Tok::Value(v) => *v,
                _ => 0,
            })
            .collect();
        loop {
            let cell: usize = idx.iter().zip(&strides).map(|(i, s)| i * s).sum();
            data[cell] = value_at(&idx);
            // Next combination of the free positions (last fastest).
            let mut k = free.len();
            loop {
                if k == 0 {
                    break;
                }
                k -= 1;
                let d = free[k];
                idx[d] += 1;
                if idx[d] < sizes[d] {
                    break;
                }
                idx[d] = 0;
                if k == 0 {
                    k = usize::MAX;
                    break;
                }
            }
            if k == usize::MAX || free.is_empty() {
                break;
            }
        }
    }
    // Split by action.
    let action_dim = dims.iter().position(|d| d.0 == Slot::Action);
    let vars: Vec<Var> = dims
        .iter()
        .filter(|d| d.0 != Slot::Action)
        .filter_map(|d| ctx.var_of(d.0).map(|x| x.0))
        .collect();
    match action_dim {
        None => {
            let g = ctx
                .mgr
                .from_dense(&vars, &data)
                .map_err(|x| ctx.add(x, f.span))?;
            Ok(PerAction::All(g))
        }
        Some(k) => {
            let n_a = sizes[k];
            let outer: usize = sizes[..k].iter().product();
            let inner: usize = sizes[k + 1..].iter().product();
            let mut out = Vec::with_capacity(n_a);
            for a in 0..n_a {
                let mut sub = Vec::with_capacity(outer * inner);
                for o in 0..outer {
                    let base = (o * n_a + a) * inner;
                    sub.extend_from_slice(&data[base..base + inner]);
                }
                out.push(
                    ctx.mgr
                        .from_dense(&vars, &sub)
                        .map_err(|x| ctx.add(x, f.span))?,
                );
            }
            Ok(PerAction::Each(out))
        }
    }
}

/// A `DD` parameter's diagram for action `a`.
fn dd(ctx: &mut Ctx, dag: &Dag, templates: &[(Word, Dag)], a: usize, depth: usize) -> R<Add> {
    if depth > 1000 {
        return Err(ctx.err(
            ErrorKind::TooDeep,
            dag.span(),
            "templates refer to each other too deeply (a cycle?)",
            "expected templates that do not refer to themselves",
        ));
    }
    let span = dag.span();
    let r: Result<Add, AddError> = match dag {
        Dag::Terminal(v, _) => ctx.mgr.constant(*v),
        Dag::Node { var, edges, .. } => {
            let s = ctx.slot(var)?;
            if s == Slot::Action {
                let mut chosen = None;
                for (val, child) in edges {
                    if val.text == "*" {
                        chosen = chosen.or(Some(child));
                    } else if ctx.value(s, val)? == a {
                        chosen = Some(child);
                    }
                }
                return match chosen {
                    Some(c) => dd(ctx, c, templates, a, depth + 1),
                    None => Ok(ctx.mgr.zero()),
                };
            }
            let Some((v, values)) = ctx.var_of(s) else {
                return Err(ctx.err(
                    ErrorKind::Semantic,
                    var.span,
                    format!("the reward variable `{}` in a diagram node", var.text),
                    "expected an action, state or observation variable",
                ));
            };
            let n = values.len();
            let mut kids = vec![ctx.mgr.zero(); n];
            for (val, child) in edges.iter().filter(|e| e.0.text == "*") {
                let _ = val;
                let c = dd(ctx, child, templates, a, depth + 1)?;
                kids.iter_mut().for_each(|k| *k = c);
            }
            for (val, child) in edges.iter().filter(|e| e.0.text != "*") {
                let j = ctx.value(s, val)?;
                kids[j] = dd(ctx, child, templates, a, depth + 1)?;
            }
            ctx.mgr.decision(v, &kids)
        }
        Dag::Deterministic { var, val, .. } => {
            let s = ctx.slot(var)?;
            let j = ctx.value(s, val)?;
            match ctx.var_of(s) {
                Some((v, _)) => ctx.mgr.indicator(v, j),
                None if s == Slot::Action => Ok(if j == a {
                    ctx.mgr.one()
                } else {
                    ctx.mgr.zero()
                }),
                None => Ok(ctx.mgr.zero()),
            }
        }
        Dag::Persistent { var, .. } => {
            let i = match ctx.slot(var)? {
                Slot::Cur(i) | Slot::Next(i) => i,
                _ => {
                    return Err(ctx.err(
                        ErrorKind::Semantic,
                        var.span,
                        format!(
                            "`persistent` on `{}`, which is not a state variable",
                            var.text
                        ),
                        "expected a state variable",
                    ))
                }
            };
            let (cur, next) = (ctx.state[i].var, ctx.state[i].next);
            let n = ctx.mgr.arity(cur);
            (|| {
                let kids = (0..n)
                    .map(|j| ctx.mgr.indicator(next, j))
                    .collect::<Result<Vec<_>, _>>()?;
                ctx.mgr.decision(cur, &kids)
            })()
        }
        Dag::Uniform { var, .. } => {
            let s = ctx.slot(var)?;
            let n = ctx.values_of(s).len().max(1);
            ctx.mgr.constant(1.0 / n as f64)
        }
        Dag::Template { id, .. } => {
            let Some((_, t)) = templates.iter().find(|t| t.0.text == id.text) else {
                return Err(ctx.err(
                    ErrorKind::UnknownDd,
                    id.span,
                    format!("unknown template `{}`", id.text),
                    "expected the id of a <SubDAGTemplate> of this parameter",
                ));
            };
            return dd(ctx, t, templates, a, depth + 1);
        }
    };
    r.map_err(|x| ctx.add(x, span))
}
