//! The `.pomdp` grammar: the preamble, the start belief and the `T:`/`O:`/`R:` entries, written
//! into sparse rows (later entries override earlier ones) and a list of reward entries.

use super::entries::{Fill, RewardSpec, RewardValues, Target};
use super::lexer::{lex, Tok, Token};
use super::semantics::{finish, Tables};
use super::{FlatPomdp, ValueKind};
use crate::format::diagnostic::{Diagnostic, ErrorKind, Source, Span};

type R<T> = Result<T, Diagnostic>;

/// Words that cannot name a state, action or observation.
const RESERVED: &[&str] = &[
    "discount",
    "values",
    "states",
    "actions",
    "observations",
    "T",
    "O",
    "R",
    "uniform",
    "identity",
    "reward",
    "cost",
    "start",
    "include",
    "exclude",
    "reset",
];

/// True for the words of [`RESERVED`].
pub fn is_reserved(name: &str) -> bool {
    RESERVED.contains(&name)
}

/// The three kinds of named elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    State,
    Action,
    Observation,
}

impl Kind {
    fn noun(self) -> &'static str {
        match self {
            Kind::State => "state",
            Kind::Action => "action",
            Kind::Observation => "observation",
        }
    }
    fn prefix(self) -> &'static str {
        match self {
            Kind::State => "s",
            Kind::Action => "a",
            Kind::Observation => "o",
        }
    }
}

/// A declared list of elements.
#[derive(Debug, Clone, Default)]
pub(super) struct Names {
    pub names: Vec<String>,
    /// Whether the file gave names (else a count).
    pub named: bool,
    pub span: Span,
}

struct Parser<'a, 's> {
    src: Source<'a>,
    toks: &'s [Token<'a>],
    pos: usize,
}

/// Reads a `.pomdp` file held in memory (`file` names it in diagnostics).
pub fn parse(file: &str, text: &[u8]) -> R<FlatPomdp> {
    let src = Source { file, text };
    let toks = lex(&src)?;
    let mut p = Parser {
        src,
        toks: &toks,
        pos: 0,
    };
    p.file()
}

impl<'a> Parser<'a, '_> {
    fn peek(&self) -> Token<'a> {
        self.toks[self.pos.min(self.toks.len() - 1)]
    }

    fn peek2(&self) -> Token<'a> {
        self.toks[(self.pos + 1).min(self.toks.len() - 1)]
    }

    fn bump(&mut self) -> Token<'a> {
        let t = self.peek();
        if self.pos < self.toks.len() - 1 {
            self.pos += 1;
        }
        t
    }

    fn unexpected(&self, t: Token<'a>, label: impl Into<String>) -> Diagnostic {
        let kind = if t.tok == Tok::Eof {
            ErrorKind::Truncated
        } else {
            ErrorKind::UnexpectedToken
        };
        self.src.error(
            kind,
            t.span,
            format!("unexpected {}", t.describe(self.src.text)),
            label,
        )
    }

    fn colon(&mut self, after: &str) -> R<()> {
        let t = self.peek();
        if t.tok == Tok::Colon {
            self.bump();
            Ok(())
        } else {
            Err(self.unexpected(t, format!("expected `:` after `{after}`")))
        }
    }

    fn is_word(t: Token<'_>, w: &str) -> bool {
        t.tok == Tok::Name(w)
    }

    fn file(&mut self) -> R<FlatPomdp> {
        let mut discount: Option<(f64, Span)> = None;
        let mut values: Option<(ValueKind, Span)> = None;
        let mut lists: [Option<Names>; 3] = [None, None, None];
        let mut warnings = Vec::new();
        // Preamble.
        loop {
            let t = self.peek();
            let Tok::Name(w) = t.tok else { break };
            let slot = match w {
                "discount" => {
                    self.bump();
                    self.colon(w)?;
                    if let Some((_, s)) = discount {
                        return Err(self.duplicate(t.span, w, s));
                    }
                    let (d, span) = self.number()?;
                    if !(d > 0.0 && d <= 1.0) {
                        return Err(self.src.error(
                            ErrorKind::DiscountOutOfRange,
                            span,
                            format!("discount {d} is outside (0, 1]"),
                            "expected a discount factor greater than 0 and at most 1",
                        ));
                    }
                    discount = Some((d, t.span.to(span)));
                    continue;
                }
                "values" => {
                    self.bump();
                    self.colon(w)?;
                    if let Some((_, s)) = values {
                        return Err(self.duplicate(t.span, w, s));
                    }
                    let v = self.bump();
                    let kind = match v.tok {
                        Tok::Name("reward") => ValueKind::Reward,
                        Tok::Name("cost") => ValueKind::Cost,
                        Tok::Name(x @ ("rewards" | "costs")) => {
                            let k = if x == "rewards" {
                                ValueKind::Reward
                            } else {
                                ValueKind::Cost
                            };
                            warnings.push(self.src.warning(
                                ErrorKind::Lenient,
                                v.span,
                                format!("`values: {x}` read as `values: {}`", &x[..x.len() - 1]),
                                "the format's words are `reward` and `cost`",
                            ));
                            k
                        }
                        _ => {
                            return Err(
                                self.unexpected(v, "expected `reward` or `cost` after `values:`")
                            )
                        }
                    };
                    values = Some((kind, t.span.to(v.span)));
                    continue;
                }
                "states" => 0,
                "actions" => 1,
                "observations" => 2,
                _ => break,
            };
            self.bump();
            self.colon(w)?;
            if let Some(old) = &lists[slot] {
                return Err(self.duplicate(t.span, w, old.span));
            }
            let kind = [Kind::State, Kind::Action, Kind::Observation][slot];
            lists[slot] = Some(self.names(kind, t.span)?);
        }
        // The preamble must be complete before anything else.
        let here = self.peek();
        let missing = |what: &str, example: &str| -> Diagnostic {
            let label = if here.tok == Tok::Eof {
                format!("expected `{what}: {example}` in the preamble")
            } else {
                format!("expected `{what}: {example}` in the preamble, before this")
            };
            self.src.error(
                ErrorKind::MissingDiscount,
                here.span,
                format!("the preamble has no `{what}:` line"),
                label,
            )
        };
        let Some((discount, discount_span)) = discount else {
            return Err(missing("discount", "0.95"));
        };
        let states = match lists[0].take() {
            Some(s) => s,
            None => {
                let mut d = missing("states", "<count or names>");
                d.kind = ErrorKind::MissingVariables;
                return Err(d);
            }
        };
        let actions = match lists[1].take() {
            Some(s) => s,
            None => {
                let mut d = missing("actions", "<count or names>");
                d.kind = ErrorKind::NoActions;
                return Err(d);
            }
        };
        let observations = lists[2].take().unwrap_or_default();
        let values = match values {
            Some((v, _)) => v,
            None => {
                warnings.push(self.src.warning(
                    ErrorKind::Lenient,
                    here.span,
                    "the preamble has no `values:` line; reading the values as rewards",
                    "expected `values: reward` or `values: cost` in the preamble",
                ));
                ValueKind::Reward
            }
        };
        if discount == 1.0 {
            warnings.push(self.src.warning(
                ErrorKind::UndiscountedWithoutHorizon,
                discount_span,
                "discount 1, and a `.pomdp` file cannot give a horizon",
                "`sperseus solve` needs `--horizon H` (or `--discount G` below 1) for this model",
            ));
        }
        let pairs = states.names.len() as u64 * actions.names.len() as u64;
        if pairs > MAX_STATE_ACTIONS {
            return Err(self.src.error(
                ErrorKind::BadNumber,
                actions.span,
                format!(
                    "{} states times {} actions: {pairs} rows of each table",
                    states.names.len(),
                    actions.names.len()
                ),
                format!("expected at most {MAX_STATE_ACTIONS} state-action pairs"),
            ));
        }
        let mut t = Tables::new(
            states.names.len(),
            actions.names.len(),
            observations.names.len(),
        );
        t.warnings = warnings;
        let ctx = Ctx {
            states: &states,
            actions: &actions,
            observations: &observations,
        };
        // Start belief.
        if Self::is_word(self.peek(), "start") {
            self.start(&ctx, &mut t)?;
        }
        // Entries.
        loop {
            let t0 = self.peek();
            match t0.tok {
                Tok::Eof => break,
                Tok::Name("T") => {
                    self.bump();
                    self.colon("T")?;
                    self.transition(&ctx, &mut t, t0.span)?;
                }
                Tok::Name("O") => {
                    self.bump();
                    self.colon("O")?;
                    if observations.names.is_empty() {
                        return Err(self.src.error(
                            ErrorKind::MissingObservation,
                            t0.span,
                            "an `O:` entry in a file without `observations:`",
                            "expected no observation probabilities in an MDP (add `observations:` to the preamble for a POMDP)",
                        ));
                    }
                    self.observation(&ctx, &mut t, t0.span)?;
                }
                Tok::Name("R") => {
                    self.bump();
                    self.colon("R")?;
                    self.reward(&ctx, &mut t, t0.span)?;
                }
                Tok::Name(w @ ("discount" | "values" | "states" | "actions" | "observations")) => {
                    return Err(self.src.error(
                        ErrorKind::UnexpectedToken,
                        t0.span,
                        format!("`{w}:` after the start of the entries"),
                        "expected the preamble lines before any `start:`, `T:`, `O:` or `R:`",
                    ))
                }
                Tok::Name("start") => {
                    return Err(self.src.error(
                        ErrorKind::UnexpectedToken,
                        t0.span,
                        "`start:` after the first `T:`, `O:` or `R:` entry",
                        "expected the start belief right after the preamble",
                    ))
                }
                _ => return Err(self.unexpected(t0, "expected a `T:`, `O:` or `R:` entry")),
            }
        }
        let end = self.peek().span;
        finish(
            &self.src,
            t,
            end,
            discount,
            values,
            states.names,
            actions.names,
            observations.names,
        )
    }

    fn duplicate(&self, span: Span, what: &str, first: Span) -> Diagnostic {
        self.src
            .error(
                ErrorKind::DuplicateDefinition,
                span,
                format!("a second `{what}:` line"),
                format!("expected one `{what}:` line"),
            )
            .with_note(format!(
                "the first is at {}",
                self.src.line_col(first.start)
            ))
    }

    /// `%d` or a list of names.
    fn names(&mut self, kind: Kind, keyword: Span) -> R<Names> {
        let t = self.peek();
        if let Tok::Int(n) = t.tok {
            self.bump();
            if n == 0 {
                return Err(self.src.error(
                    ErrorKind::TooFewValues,
                    t.span,
                    format!("0 {}s", kind.noun()),
                    format!("expected at least one {}", kind.noun()),
                ));
            }
            if n > MAX_ELEMENTS {
                return Err(self.src.error(
                    ErrorKind::BadNumber,
                    t.span,
                    format!("{n} {}s", kind.noun()),
                    format!("expected at most {MAX_ELEMENTS}"),
                ));
            }
            return Ok(Names {
                names: (0..n).map(|i| format!("{}{i}", kind.prefix())).collect(),
                named: false,
                span: keyword.to(t.span),
            });
        }
        let mut names: Vec<String> = Vec::new();
        let mut seen = hashbrown::HashMap::new();
        let mut span = keyword;
        while let Tok::Name(w) = self.peek().tok {
            if is_reserved(w) {
                break;
            }
            let t = self.bump();
            if let Some(first) = seen.insert(w, t.span) {
                return Err(self
                    .src
                    .error(
                        ErrorKind::DuplicateValue,
                        t.span,
                        format!("duplicate {} `{w}`", kind.noun()),
                        "expected distinct names",
                    )
                    .with_note(format!(
                        "first declared at {}",
                        self.src.line_col(first.start)
                    )));
            }
            names.push(w.to_string());
            span = span.to(t.span);
        }
        if names.is_empty() {
            return Err(self.unexpected(
                self.peek(),
                format!("expected a number of {}s or a list of names", kind.noun()),
            ));
        }
        Ok(Names {
            names,
            named: true,
            span,
        })
    }

    /// An unsigned or signed number.
    fn number(&mut self) -> R<(f64, Span)> {
        let t = self.peek();
        let (neg, start) = match t.tok {
            Tok::Minus => {
                self.bump();
                (true, Some(t.span))
            }
            Tok::Plus => {
                self.bump();
                (false, Some(t.span))
            }
            _ => (false, None),
        };
        let n = self.peek();
        let v = match n.tok {
            Tok::Int(i) => i as f64,
            Tok::Real(r) => r,
            _ => return Err(self.unexpected(n, "expected a number")),
        };
        self.bump();
        let span = start.map_or(n.span, |s| s.to(n.span));
        Ok((if neg { -v } else { v }, span))
    }

    fn at_number(&self) -> bool {
        match self.peek().tok {
            Tok::Int(_) | Tok::Real(_) => true,
            Tok::Minus | Tok::Plus => matches!(self.peek2().tok, Tok::Int(_) | Tok::Real(_)),
            _ => false,
        }
    }

    /// Numbers up to the next token that is not one; exactly `count` of them (`what` names the
    /// shape in messages). Probabilities must lie in [0, 1].
    fn numbers(&mut self, count: usize, what: &str, probability: bool, head: Span) -> R<Vec<f64>> {
        let mut out = Vec::with_capacity(count.min(1 << 20));
        let mut last = head;
        while self.at_number() {
            let (v, span) = self.number()?;
            if out.len() == count {
                return Err(self
                    .src
                    .error(
                        ErrorKind::EntryCount,
                        span,
                        format!("more than {count} numbers for {what}"),
                        format!("expected {count} numbers"),
                    )
                    .with_note(format!(
                        "the entry starts at {}",
                        self.src.line_col(head.start)
                    )));
            }
            if probability {
                self.check_probability(v, span)?;
            }
            out.push(v);
            last = span;
        }
        if out.len() < count {
            let t = self.peek();
            let found = if out.is_empty() {
                format!(
                    "{} instead of the numbers of {what}",
                    t.describe(self.src.text)
                )
            } else {
                format!("{} numbers for {what}", out.len())
            };
            let span = if out.is_empty() { t.span } else { last };
            let kind = if out.is_empty() && t.tok != Tok::Eof {
                ErrorKind::UnexpectedToken
            } else {
                ErrorKind::EntryCount
            };
            return Err(self
                .src
                .error(kind, span, found, format!("expected {count} numbers"))
                .with_note(format!(
                    "the entry starts at {}",
                    self.src.line_col(head.start)
                )));
        }
        Ok(out)
    }

    fn check_probability(&self, v: f64, span: Span) -> R<()> {
        if v < 0.0 {
            return Err(self.src.error(
                ErrorKind::NegativeProbability,
                span,
                format!("negative probability {v}"),
                "expected a probability in [0, 1]",
            ));
        }
        if v > 1.0 {
            return Err(self.src.error(
                ErrorKind::NotNormalized,
                span,
                format!("probability {v} is greater than 1"),
                "expected a probability in [0, 1]",
            ));
        }
        Ok(())
    }

    /// A state, action or observation reference: a name, a number or `*` (`None`).
    fn element(&mut self, kind: Kind, names: &Names, wildcard: bool) -> R<Option<usize>> {
        let t = self.peek();
        match t.tok {
            Tok::Star if wildcard => {
                self.bump();
                Ok(None)
            }
            Tok::Int(i) => {
                self.bump();
                if (i as usize) < names.names.len() && i <= MAX_ELEMENTS {
                    Ok(Some(i as usize))
                } else {
                    Err(self.src.error(
                        ErrorKind::UnknownValue,
                        t.span,
                        format!("{} number {i} does not exist", kind.noun()),
                        format!(
                            "expected a {} number from 0 to {}",
                            kind.noun(),
                            names.names.len() - 1
                        ),
                    ))
                }
            }
            Tok::Name(w) if !is_reserved(w) => {
                self.bump();
                match names
                    .names
                    .iter()
                    .position(|n| n == w)
                    .filter(|_| names.named)
                {
                    Some(i) => Ok(Some(i)),
                    None => {
                        let kind_err = if kind == Kind::Action {
                            ErrorKind::UnknownAction
                        } else {
                            ErrorKind::UnknownValue
                        };
                        let mut d = self.src.error(
                            kind_err,
                            t.span,
                            format!("unknown {} `{w}`", kind.noun()),
                            format!(
                                "expected a declared {} (a name, a number or `*`)",
                                kind.noun()
                            ),
                        );
                        if !names.named {
                            d = d.with_note(format!(
                                "the {}s were declared as a count, so they are referred to by number",
                                kind.noun()
                            ));
                        } else if names.names.len() <= 12 {
                            d = d.with_note(format!(
                                "the {}s are: {}",
                                kind.noun(),
                                names.names.join(" ")
                            ));
                        }
                        Err(d)
                    }
                }
            }
            _ => Err(self.unexpected(
                t,
                format!(
                    "expected {} (a name, a number{})",
                    match kind {
                        Kind::Action => "an action",
                        Kind::State => "a state",
                        Kind::Observation => "an observation",
                    },
                    if wildcard { " or `*`" } else { "" }
                ),
            )),
        }
    }

    fn start(&mut self, ctx: &Ctx, t: &mut Tables) -> R<()> {
        let kw = self.bump();
        let n = ctx.states.names.len();
        let mode = self.peek();
        match mode.tok {
            Tok::Name(w @ ("include" | "exclude")) => {
                self.bump();
                self.colon(w)?;
                let include = w == "include";
                let mut b = vec![if include { 0.0 } else { 1.0 }; n];
                let mut any = false;
                while matches!(self.peek().tok, Tok::Int(_))
                    || matches!(self.peek().tok, Tok::Name(x) if !is_reserved(x))
                {
                    let s = self
                        .element(Kind::State, ctx.states, false)?
                        .expect("no wildcard");
                    b[s] = if include { 1.0 } else { 0.0 };
                    any = true;
                }
                if !any {
                    return Err(self.unexpected(self.peek(), format!("expected the states to {w}")));
                }
                let total: f64 = b.iter().sum();
                if total == 0.0 {
                    return Err(self.src.error(
                        ErrorKind::NotNormalized,
                        kw.span.to(self.toks[self.pos - 1].span),
                        "`start exclude:` excludes every state",
                        "expected at least one state left for the start belief",
                    ));
                }
                t.set_start(b.iter().map(|x| x / total).collect(), kw.span, false);
            }
            Tok::Colon => {
                self.bump();
                let v = self.peek();
                match v.tok {
                    Tok::Name("uniform") => {
                        self.bump();
                        t.set_start(vec![1.0 / n as f64; n], kw.span, false);
                    }
                    Tok::Name(w) if !is_reserved(w) => {
                        let s = self
                            .element(Kind::State, ctx.states, false)?
                            .expect("no wildcard");
                        let mut b = vec![0.0; n];
                        b[s] = 1.0;
                        t.set_start(b, kw.span.to(v.span), false);
                    }
                    _ => {
                        let b = self.numbers(n, "the start belief", true, kw.span)?;
                        let span = kw.span.to(self.toks[self.pos - 1].span);
                        t.set_start(b, span, true);
                    }
                }
            }
            _ => {
                return Err(self.unexpected(
                    mode,
                    "expected `start:`, `start include:` or `start exclude:`",
                ))
            }
        }
        Ok(())
    }

    fn transition(&mut self, ctx: &Ctx, t: &mut Tables, head: Span) -> R<()> {
        let n = ctx.states.names.len();
        let a = self.element(Kind::Action, ctx.actions, true)?;
        if self.peek().tok != Tok::Colon {
            // Whole matrix.
            let v = self.peek();
            let span = head.to(v.span);
            match v.tok {
                Tok::Name("uniform") => {
                    self.bump();
                    t.transition_rows(a, Target::Matrix, Fill::Uniform, span);
                }
                Tok::Name("identity") => {
                    self.bump();
                    t.transition_rows(a, Target::Matrix, Fill::Identity, span);
                }
                _ => {
                    let m = self.numbers(n * n, "a transition matrix", true, head)?;
                    let span = head.to(self.toks[self.pos - 1].span);
                    t.transition_rows(a, Target::Matrix, Fill::Matrix(m), span);
                }
            }
            return Ok(());
        }
        self.bump();
        let s = self.element(Kind::State, ctx.states, true)?;
        if self.peek().tok == Tok::Colon {
            self.bump();
            let s2 = self.element(Kind::State, ctx.states, true)?;
            let (p, span) = self.probability()?;
            t.transition_entry(a, s, s2, p, head.to(span));
            return Ok(());
        }
        let v = self.peek();
        let span = head.to(v.span);
        match v.tok {
            Tok::Name("uniform") => {
                self.bump();
                t.transition_rows(a, Target::Row(s), Fill::Uniform, span);
            }
            Tok::Name("reset") => {
                self.bump();
                t.transition_rows(a, Target::Row(s), Fill::Reset, span);
            }
            Tok::Name("identity") => {
                return Err(self.src.error(
                    ErrorKind::UnexpectedToken,
                    v.span,
                    "`identity` for a single row",
                    "expected a row of probabilities, `uniform` or `reset` (`identity` is for a whole matrix, `T: <action> identity`)",
                ))
            }
            _ => {
                let row = self.numbers(n, "a transition row", true, head)?;
                let span = head.to(self.toks[self.pos - 1].span);
                t.transition_rows(a, Target::Row(s), Fill::Matrix(row), span);
            }
        }
        Ok(())
    }

    fn probability(&mut self) -> R<(f64, Span)> {
        let (v, span) = self.number()?;
        self.check_probability(v, span)?;
        Ok((v, span))
    }

    fn observation(&mut self, ctx: &Ctx, t: &mut Tables, head: Span) -> R<()> {
        let n = ctx.states.names.len();
        let m = ctx.observations.names.len();
        let a = self.element(Kind::Action, ctx.actions, true)?;
        if self.peek().tok != Tok::Colon {
            let v = self.peek();
            let span = head.to(v.span);
            match v.tok {
                Tok::Name("uniform") => {
                    self.bump();
                    t.observation_rows(a, Target::Matrix, Fill::Uniform, span);
                }
                Tok::Name(w @ ("identity" | "reset")) => {
                    return Err(self.src.error(
                        ErrorKind::UnexpectedToken,
                        v.span,
                        format!("`{w}` in an observation entry"),
                        "expected a matrix of probabilities or `uniform`",
                    ))
                }
                _ => {
                    let mat = self.numbers(n * m, "an observation matrix", true, head)?;
                    let span = head.to(self.toks[self.pos - 1].span);
                    t.observation_rows(a, Target::Matrix, Fill::Matrix(mat), span);
                }
            }
            return Ok(());
        }
        self.bump();
        let s2 = self.element(Kind::State, ctx.states, true)?;
        if self.peek().tok == Tok::Colon {
            self.bump();
            let o = self.element(Kind::Observation, ctx.observations, true)?;
            let (p, span) = self.probability()?;
            t.observation_entry(a, s2, o, p, head.to(span));
            return Ok(());
        }
        let v = self.peek();
        let span = head.to(v.span);
        match v.tok {
            Tok::Name("uniform") => {
                self.bump();
                t.observation_rows(a, Target::Row(s2), Fill::Uniform, span);
            }
            Tok::Name(w @ ("identity" | "reset")) => {
                return Err(self.src.error(
                    ErrorKind::UnexpectedToken,
                    v.span,
                    format!("`{w}` in an observation entry"),
                    "expected a row of probabilities or `uniform`",
                ))
            }
            _ => {
                let row = self.numbers(m, "an observation row", true, head)?;
                let span = head.to(self.toks[self.pos - 1].span);
                t.observation_rows(a, Target::Row(s2), Fill::Matrix(row), span);
            }
        }
        Ok(())
    }

    fn reward(&mut self, ctx: &Ctx, t: &mut Tables, head: Span) -> R<()> {
        let n = ctx.states.names.len();
        let m = ctx.observations.names.len();
        let pomdp = m > 0;
        let action = self.element(Kind::Action, ctx.actions, true)?;
        let mut spec = RewardSpec {
            action,
            from: None,
            to: None,
            obs: None,
            values: RewardValues::One(0.0),
        };
        if self.peek().tok != Tok::Colon {
            if pomdp {
                return Err(self.unexpected(
                    self.peek(),
                    "expected `:` and a start state (`R: <action> : <state> ...`; a whole reward matrix per action is for MDPs only)",
                ));
            }
            spec.values =
                RewardValues::Full(self.numbers(n * n, "an MDP reward matrix", false, head)?);
            t.rewards.push(spec);
            return Ok(());
        }
        self.bump();
        spec.from = self.element(Kind::State, ctx.states, true)?;
        if self.peek().tok != Tok::Colon {
            let count = if pomdp { n * m } else { n };
            spec.values =
                RewardValues::Matrix(self.numbers(count, "a reward matrix", false, head)?);
            t.rewards.push(spec);
            return Ok(());
        }
        self.bump();
        spec.to = self.element(Kind::State, ctx.states, true)?;
        if self.peek().tok != Tok::Colon {
            let count = if pomdp { m } else { 1 };
            spec.values = RewardValues::Row(self.numbers(count, "a reward row", false, head)?);
            t.rewards.push(spec);
            return Ok(());
        }
        let colon = self.bump();
        if !pomdp {
            return Err(self.src.error(
                ErrorKind::UnexpectedToken,
                colon.span,
                "an observation in a reward entry of an MDP",
                "expected `R: <action> : <state> : <state> <value>` (the file has no observations)",
            ));
        }
        spec.obs = self.element(Kind::Observation, ctx.observations, true)?;
        let (v, _) = self.number()?;
        spec.values = RewardValues::One(v);
        t.rewards.push(spec);
        Ok(())
    }
}

/// The most states, actions or observations a file may declare.
pub const MAX_ELEMENTS: u64 = 1 << 20;

/// The most states times actions a file may declare: every pair is a row of
/// the transition (and observation) table, built before the entries fill it
/// (a 252-byte file declaring 361,363 actions of 92 states ran a fuzzer out of
/// its 2 GiB). 12,800 states may have 163 actions.
pub const MAX_STATE_ACTIONS: u64 = 1 << 21;

/// The declared elements, for lookups.
pub(super) struct Ctx<'n> {
    pub states: &'n Names,
    pub actions: &'n Names,
    pub observations: &'n Names,
}
