//! Scripted runs (`sperseus simulate --scenario FILE`): a scenario file fixes
//! the robot's initial belief where the designer knows a value, scripts the
//! *true* state (variables held at a value for a range of steps, or a
//! variable's transition replaced by given probabilities), ends episodes on
//! named actions, and names the beliefs and actions to measure.
//!
//! The file is RON (the default) or JSON (a name ending in `.json`, or text
//! starting with `{`), one [`Scenario`]:
//!
//! ```ron
//! (
//!     description: "an extroverted, athletic patient who tires at step 10",
//!     known: {"Pers": "Extroverted"},   // the robot's initial belief is conditioned on it
//!     initial: {"Exer": "Correct"},     // more of the true initial state
//!     script: [
//!         (var: "Fat", hold: "Energized", until: 10),
//!         (var: "Fat", hold: "Tired", from: 10),
//!         (var: "Exer", transition: [
//!             (actions: ["None", "QueryPatient"], probs: {"Correct": 0.5, "Incorrect": 0.5}),
//!         ]),
//!     ],
//!     end: ["EndTherapy"],
//!     detect: [(var: "Fat", value: "Tired", threshold: 0.8, then: "EndTherapy")],
//!     groups: {"motivation": ["Nurture", "Challenge"]},
//!     steps: 40,
//!     step_seconds: 5.0,                 // durations also in seconds
//! )
//! ```
//!
//! A script entry applies to the true state of steps `from <= t < until`
//! (`from` 0 and no `until` by default). `hold` sets the variable's value at
//! those steps (step 0 is the initial state); `transition` replaces the
//! model's distribution of its value at step `t >= 1` by the first row whose
//! `actions` (empty: all) hold the action of step `t - 1` and whose `when`
//! matches the state of step `t - 1`; where no row matches, the model's CPT
//! applies. Every other variable follows the model (seeing the scripted
//! values through its CPT's parents), and observations are drawn from the
//! model's observation functions at the scripted states. The initial true
//! state is drawn from the model's initial belief conditioned on `known`,
//! `initial` and the values held at step 0. An episode ends once an `end`
//! action has been taken, or after `steps` decisions (`--steps` overrides it).
//!
//! Errors (unknown variables, values or actions, steps out of range,
//! probabilities that do not sum to 1, syntax) are [`Diagnostic`]s with the
//! file, line and column, the line and a caret. A scenario works on every
//! model, MDP or POMDP.

use std::collections::BTreeMap;
use std::path::Path;

use add::Var;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::format::{Diagnostic, ErrorKind, Severity, Span};
use crate::model::Model;
use crate::run::belief::Belief;
use crate::run::simulate::{Script, SimError, World};

pub mod spans;
pub mod stats;

use spans::{locate, Step};
pub use stats::{Detection, RunStats};

/// A scenario file (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Free text.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// Values the robot knows at the start: its initial belief is the model's
    /// conditioned on them (and so is the true initial state).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub known: BTreeMap<String, String>,
    /// More of the true initial state (not known to the robot).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub initial: BTreeMap<String, String>,
    /// Scripted variables.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub script: Vec<ScriptEntry>,
    /// Actions that end an episode once taken.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub end: Vec<String>,
    /// Beliefs to watch: the steps from a switch of the true value until the
    /// belief on it exceeds a threshold, and from there to an action.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub detect: Vec<DetectSpec>,
    /// Named groups of actions whose counts are summed (e.g. `motivation`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub groups: BTreeMap<String, Vec<String>>,
    /// Decisions per episode at most (`--steps` overrides it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u64>,
    /// Seconds per decision step: the per-episode counts also give durations
    /// in seconds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_seconds: Option<f64>,
}

/// One scripted variable over a range of steps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptEntry {
    /// The state variable.
    pub var: String,
    /// First step it applies to.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub from: u64,
    /// First step it no longer applies to (`None`: to the end).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<u64>,
    /// The value held at these steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold: Option<String>,
    /// The replaced transition (rows tried in order).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transition: Option<Vec<TransitionRow>>,
}

fn is_zero(x: &u64) -> bool {
    *x == 0
}

/// One row of a replaced transition.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransitionRow {
    /// The actions (of the step before) it applies to; empty: every action.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub actions: Vec<String>,
    /// Values of the state of the step before it applies to.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub when: BTreeMap<String, String>,
    /// The distribution of the variable's value (values left out: 0).
    pub probs: BTreeMap<String, f64>,
}

/// A belief to watch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectSpec {
    /// The state variable.
    pub var: String,
    /// The value it switches to.
    pub value: String,
    /// Detected once the belief on the value exceeds this.
    pub threshold: f64,
    /// The action whose first choice after the detection is timed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub then: Option<String>,
}

/// A scenario file's name and text, for positioned errors.
#[derive(Clone, Debug)]
pub struct ScenarioSource {
    /// The file name shown in errors.
    pub file: String,
    /// The text.
    pub text: String,
    /// Whether the text is JSON (else RON).
    pub json: bool,
}

impl ScenarioSource {
    /// Reads a file; an unreadable one is a diagnostic.
    pub fn read(path: &Path) -> Result<ScenarioSource, Diagnostic> {
        let file = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| {
            Diagnostic::new(
                Severity::Error,
                ErrorKind::Io,
                &file,
                b"",
                Span::default(),
                format!("cannot read the scenario: {e}"),
                "",
            )
        })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let at = e.utf8_error().valid_up_to();
            Diagnostic::new(
                Severity::Error,
                ErrorKind::InvalidCharacter,
                &file,
                e.as_bytes(),
                Span::new(at, at + 1),
                "the scenario is not valid UTF-8",
                "expected UTF-8 text",
            )
        })?;
        let json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        Ok(ScenarioSource::new(&file, text, json))
    }

    /// A source from text; `json` is also set when the text starts with `{`.
    pub fn new(file: &str, text: String, json: bool) -> ScenarioSource {
        let json = json || text.trim_start().starts_with('{');
        ScenarioSource {
            file: file.to_string(),
            text,
            json,
        }
    }

    /// An error at `span`.
    pub fn error(
        &self,
        kind: ErrorKind,
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        Diagnostic::new(
            Severity::Error,
            kind,
            &self.file,
            self.text.as_bytes(),
            span,
            message,
            label,
        )
    }

    /// An error at the value `path` leads to.
    fn error_at(
        &self,
        path: &[Step<'_>],
        kind: ErrorKind,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        let span = locate(&self.text, path).unwrap_or_default();
        self.error(kind, span, message, label)
    }

    /// The byte offset of a 1-based line and column (in characters).
    fn offset(&self, line: usize, column: usize) -> usize {
        let mut off = 0;
        for (i, l) in self.text.split_inclusive('\n').enumerate() {
            if i + 1 == line {
                let col: usize = l
                    .chars()
                    .take(column.saturating_sub(1))
                    .map(char::len_utf8)
                    .sum();
                return off + col;
            }
            off += l.len();
        }
        self.text.len()
    }

    /// Deserialises the scenario (syntax and type errors positioned by serde).
    pub fn parse(&self) -> Result<Scenario, Diagnostic> {
        if self.json {
            serde_json::from_str(&self.text).map_err(|e| {
                let at = self.offset(e.line(), e.column());
                let msg = e.to_string();
                let msg = msg.split(" at line ").next().unwrap_or(&msg).to_string();
                self.error(
                    ErrorKind::UnexpectedToken,
                    Span::new(at, at + 1),
                    format!("scenario: {msg}"),
                    "expected a scenario in JSON (see README: scenario files)",
                )
            })
        } else {
            ron_options().from_str(&self.text).map_err(|e| {
                let at = self.offset(e.position.line, e.position.col);
                self.error(
                    ErrorKind::UnexpectedToken,
                    Span::new(at, at + 1),
                    format!("scenario: {}", e.code),
                    "expected a scenario in RON (see README: scenario files)",
                )
            })
        }
    }
}

fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

impl Scenario {
    /// Reads and parses a scenario file (not yet checked against a model).
    pub fn load(path: &Path) -> Result<(Scenario, ScenarioSource), Diagnostic> {
        let src = ScenarioSource::read(path)?;
        let s = src.parse()?;
        Ok((s, src))
    }

    /// The scenario as RON text (what [`ScenarioSource::parse`] reads back).
    pub fn to_ron(&self) -> String {
        let pretty = ron::ser::PrettyConfig::default()
            .extensions(ron::extensions::Extensions::IMPLICIT_SOME);
        ron_options()
            .to_string_pretty(self, pretty)
            .expect("a scenario serialises")
    }

    /// The scenario as JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a scenario serialises")
    }
}

/// A script entry resolved against a model.
#[derive(Clone, Debug)]
struct Entry {
    var: usize,
    arity: usize,
    from: u64,
    until: u64,
    kind: EntryKind,
}

/// A resolved transition row: action mask, conditions on the state before
/// (variable, value), the distribution of the variable's value.
type Row = (Vec<bool>, Vec<(usize, usize)>, Vec<f64>);

#[derive(Clone, Debug)]
enum EntryKind {
    Hold(usize),
    /// Rows tried in order.
    Transition(Vec<Row>),
}

/// A resolved belief watch: state variable, value, threshold, timed action.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectRule {
    /// State variable index.
    pub var: usize,
    /// Value index.
    pub value: usize,
    /// Threshold on the belief.
    pub threshold: f64,
    /// The action timed after the detection.
    pub then: Option<usize>,
}

/// A scenario checked against a model: what [`crate::run::simulate::simulate_with`]
/// runs ([`Script`]) and what [`RunStats`] measures.
#[derive(Clone, Debug)]
pub struct Scripted {
    known: Vec<(usize, usize)>,
    initial: Vec<(usize, usize)>,
    entries: Vec<Entry>,
    end: Vec<bool>,
    /// The belief watches.
    pub detect: Vec<DetectRule>,
    /// The action groups (name, action indices).
    pub groups: Vec<(String, Vec<usize>)>,
    /// The step limit of an episode.
    pub steps: u64,
    /// Seconds per decision step, when the scenario gives it.
    pub step_seconds: Option<f64>,
}

/// Probabilities must sum to 1 within this.
const SUM_TOLERANCE: f64 = 1e-6;

fn names(xs: &[String]) -> String {
    xs.join(", ")
}

struct Resolver<'a> {
    src: &'a ScenarioSource,
    model: &'a Model,
}

impl Resolver<'_> {
    fn var(&self, name: &str, path: &[Step<'_>]) -> Result<usize, Diagnostic> {
        self.model
            .state_vars
            .iter()
            .position(|v| v.name == name)
            .ok_or_else(|| {
                let all: Vec<String> = self
                    .model
                    .state_vars
                    .iter()
                    .map(|v| v.name.clone())
                    .collect();
                self.src.error_at(
                    path,
                    ErrorKind::UnknownVariable,
                    format!("unknown state variable `{name}`"),
                    format!("expected a state variable of the model: {}", names(&all)),
                )
            })
    }

    fn value(&self, var: usize, name: &str, path: &[Step<'_>]) -> Result<usize, Diagnostic> {
        let v = &self.model.state_vars[var];
        v.values.iter().position(|x| x == name).ok_or_else(|| {
            self.src.error_at(
                path,
                ErrorKind::UnknownValue,
                format!("`{name}` is not a value of `{}`", v.name),
                format!("expected one of {}", names(&v.values)),
            )
        })
    }

    fn action(&self, name: &str, path: &[Step<'_>]) -> Result<usize, Diagnostic> {
        self.model.action_index(name).ok_or_else(|| {
            let all: Vec<String> = self.model.actions.iter().map(|a| a.name.clone()).collect();
            self.src.error_at(
                path,
                ErrorKind::UnknownAction,
                format!("unknown action `{name}`"),
                format!("expected an action of the model: {}", names(&all)),
            )
        })
    }

    fn assignment(
        &self,
        map: &BTreeMap<String, String>,
        field: &str,
        prefix: &[Step<'_>],
    ) -> Result<Vec<(usize, usize)>, Diagnostic> {
        let mut out = Vec::with_capacity(map.len());
        for (k, v) in map {
            let mut kp = prefix.to_vec();
            kp.extend([Step::Field(field), Step::Key(k)]);
            let var = self.var(k, &kp)?;
            let mut vp = prefix.to_vec();
            vp.extend([Step::Field(field), Step::Field(k)]);
            out.push((var, self.value(var, v, &vp)?));
        }
        Ok(out)
    }
}

impl Scripted {
    /// Checks `scenario` (read from `src`) against `model`. `steps`: the step
    /// limit given on the command line, which overrides the scenario's (100
    /// when neither gives one).
    pub fn new(
        scenario: &Scenario,
        src: &ScenarioSource,
        model: &Model,
        steps: Option<u64>,
    ) -> Result<Scripted, Diagnostic> {
        let r = Resolver { src, model };
        let steps = match (steps, scenario.steps) {
            (Some(0), _) => {
                return Err(src.error_at(
                    &[],
                    ErrorKind::Semantic,
                    "an episode of 0 steps (the step limit given with the scenario)",
                    "a step limit of at least 1",
                ))
            }
            (Some(s), _) => s,
            (None, Some(0)) => {
                return Err(src.error_at(
                    &[Step::Field("steps")],
                    ErrorKind::Semantic,
                    "an episode of 0 steps",
                    "expected at least 1",
                ))
            }
            (None, Some(s)) => s,
            (None, None) => 100,
        };
        let known = r.assignment(&scenario.known, "known", &[])?;
        let initial = r.assignment(&scenario.initial, "initial", &[])?;
        let na = model.actions.len();
        let mut entries: Vec<Entry> = Vec::with_capacity(scenario.script.len());
        for (i, e) in scenario.script.iter().enumerate() {
            let at = |f: &'static str| [Step::Field("script"), Step::Index(i), Step::Field(f)];
            let var = r.var(&e.var, &at("var"))?;
            let until = e.until.unwrap_or(u64::MAX);
            if let Some(u) = e.until {
                if u <= e.from {
                    return Err(src.error_at(
                        &at("until"),
                        ErrorKind::Semantic,
                        format!(
                            "step out of range: `until` {u} is not after `from` {}",
                            e.from
                        ),
                        format!("expected a step after {}", e.from),
                    ));
                }
                if u > steps {
                    return Err(src.error_at(
                        &at("until"),
                        ErrorKind::Semantic,
                        format!(
                            "step out of range: an episode has {steps} steps (0 to {})",
                            steps - 1
                        ),
                        format!("expected a step up to {steps}"),
                    ));
                }
            }
            if e.from >= steps {
                return Err(src.error_at(
                    &at("from"),
                    ErrorKind::Semantic,
                    format!(
                        "step out of range: an episode has {steps} steps (0 to {})",
                        steps - 1
                    ),
                    format!("expected a step below {steps}"),
                ));
            }
            let kind = match (&e.hold, &e.transition) {
                (Some(h), None) => EntryKind::Hold(r.value(var, h, &at("hold"))?),
                (None, Some(rows)) => {
                    let mut out = Vec::with_capacity(rows.len());
                    for (j, row) in rows.iter().enumerate() {
                        let base = [Step::Field("script"), Step::Index(i)];
                        let mut rp = base.to_vec();
                        rp.extend([Step::Field("transition"), Step::Index(j)]);
                        let mut mask = vec![row.actions.is_empty(); na];
                        for (k, a) in row.actions.iter().enumerate() {
                            let mut p = rp.clone();
                            p.extend([Step::Field("actions"), Step::Index(k)]);
                            mask[r.action(a, &p)?] = true;
                        }
                        let when = r.assignment(&row.when, "when", &rp)?;
                        let vals = &model.state_vars[var].values;
                        let mut probs = vec![0.0; vals.len()];
                        for (k, &p) in &row.probs {
                            let mut kp = rp.clone();
                            kp.extend([Step::Field("probs"), Step::Key(k)]);
                            let x = r.value(var, k, &kp)?;
                            if !(0.0..=1.0).contains(&p) {
                                let mut vp = rp.clone();
                                vp.extend([Step::Field("probs"), Step::Field(k)]);
                                return Err(src.error_at(
                                    &vp,
                                    ErrorKind::NegativeProbability,
                                    format!("probability {p} outside [0, 1]"),
                                    "expected a probability",
                                ));
                            }
                            probs[x] = p;
                        }
                        let sum: f64 = probs.iter().sum();
                        if (sum - 1.0).abs() > SUM_TOLERANCE {
                            let mut pp = rp.clone();
                            pp.push(Step::Field("probs"));
                            return Err(src.error_at(
                                &pp,
                                ErrorKind::NotNormalized,
                                format!("the probabilities of `{}` sum to {sum}", e.var),
                                "expected probabilities summing to 1",
                            ));
                        }
                        out.push((mask, when, probs));
                    }
                    EntryKind::Transition(out)
                }
                _ => {
                    return Err(src.error_at(
                        &[Step::Field("script"), Step::Index(i)],
                        ErrorKind::Semantic,
                        format!(
                            "script entry for `{}` needs exactly one of `hold` and `transition`",
                            e.var
                        ),
                        "expected `hold: \"VALUE\"` or `transition: [...]`",
                    ))
                }
            };
            if let Some(o) = entries
                .iter()
                .find(|o| o.var == var && o.from < until && e.from < o.until)
            {
                return Err(src.error_at(
                    &at("var"),
                    ErrorKind::Semantic,
                    format!(
                        "two script entries for `{}` at step {}",
                        e.var,
                        o.from.max(e.from)
                    ),
                    "expected the entries of one variable to cover disjoint steps",
                ));
            }
            entries.push(Entry {
                var,
                arity: model.state_vars[var].values.len(),
                from: e.from,
                until,
                kind,
            });
        }
        let mut end = vec![false; na];
        for (i, a) in scenario.end.iter().enumerate() {
            end[r.action(a, &[Step::Field("end"), Step::Index(i)])?] = true;
        }
        let mut detect = Vec::with_capacity(scenario.detect.len());
        for (i, d) in scenario.detect.iter().enumerate() {
            let at = |f: &'static str| [Step::Field("detect"), Step::Index(i), Step::Field(f)];
            let var = r.var(&d.var, &at("var"))?;
            let value = r.value(var, &d.value, &at("value"))?;
            if !(d.threshold > 0.0 && d.threshold < 1.0) {
                return Err(src.error_at(
                    &at("threshold"),
                    ErrorKind::Semantic,
                    format!("threshold {} outside (0, 1)", d.threshold),
                    "expected a belief threshold strictly between 0 and 1",
                ));
            }
            let then = match &d.then {
                Some(a) => Some(r.action(a, &at("then"))?),
                None => None,
            };
            detect.push(DetectRule {
                var,
                value,
                threshold: d.threshold,
                then,
            });
        }
        let mut groups = Vec::with_capacity(scenario.groups.len());
        for (g, acts) in &scenario.groups {
            let mut idx = Vec::with_capacity(acts.len());
            for (k, a) in acts.iter().enumerate() {
                idx.push(r.action(a, &[Step::Field("groups"), Step::Field(g), Step::Index(k)])?);
            }
            groups.push((g.clone(), idx));
        }
        if let Some(x) = scenario.step_seconds {
            if !(x > 0.0 && x.is_finite()) {
                return Err(src.error_at(
                    &[Step::Field("step_seconds")],
                    ErrorKind::Semantic,
                    format!("{x} seconds per step"),
                    "expected a positive number of seconds",
                ));
            }
        }
        Ok(Scripted {
            known,
            initial,
            entries,
            end,
            detect,
            groups,
            steps,
            step_seconds: scenario.step_seconds,
        })
    }

    /// A script with only a step limit, watches and end actions (for runs
    /// without a scenario file: `--detect`, `--end`).
    pub fn plain(model: &Model, steps: u64) -> Scripted {
        Scripted {
            known: Vec::new(),
            initial: Vec::new(),
            entries: Vec::new(),
            end: vec![false; model.actions.len()],
            detect: Vec::new(),
            groups: Vec::new(),
            steps,
            step_seconds: None,
        }
    }

    /// Adds an action that ends episodes.
    pub fn add_end(&mut self, action: usize) {
        if let Some(e) = self.end.get_mut(action) {
            *e = true;
        }
    }

    /// The entry of `var` at `step`.
    fn entry(&self, var: usize, step: u64) -> Option<&Entry> {
        self.entries
            .iter()
            .find(|e| e.var == var && e.from <= step && step < e.until)
    }
}

/// Parses a `--detect` argument: `VAR=VALUE:THRESHOLD[:ACTION]`.
pub fn parse_detect(model: &Model, arg: &str) -> Result<DetectRule, String> {
    let bad = || format!("--detect {arg}: expected VAR=VALUE:THRESHOLD[:ACTION]");
    let (var, rest) = arg.split_once('=').ok_or_else(bad)?;
    let mut parts = rest.split(':');
    let value = parts.next().ok_or_else(bad)?;
    let threshold: f64 = parts.next().ok_or_else(bad)?.parse().map_err(|_| bad())?;
    let then = parts.next();
    if parts.next().is_some() || !(threshold > 0.0 && threshold < 1.0) {
        return Err(bad());
    }
    let vi = model
        .state_vars
        .iter()
        .position(|v| v.name == var)
        .ok_or_else(|| format!("--detect {arg}: no state variable `{var}`"))?;
    let xi = model.state_vars[vi]
        .values
        .iter()
        .position(|x| x == value)
        .ok_or_else(|| format!("--detect {arg}: `{value}` is not a value of `{var}`"))?;
    let then = match then {
        Some(a) => Some(
            model
                .action_index(a)
                .ok_or_else(|| format!("--detect {arg}: no action `{a}`"))?,
        ),
        None => None,
    };
    Ok(DetectRule {
        var: vi,
        value: xi,
        threshold,
        then,
    })
}

impl Script for Scripted {
    fn initial_state(
        &mut self,
        model: &mut Model,
        world: &World,
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        let mut fixed: Vec<(usize, usize)> = Vec::new();
        let held = self.entries.iter().filter_map(|e| match e.kind {
            EntryKind::Hold(x) if e.from == 0 => Some((e.var, x)),
            _ => None,
        });
        for (v, x) in self.known.iter().chain(&self.initial).copied().chain(held) {
            match fixed.iter_mut().find(|f| f.0 == v) {
                Some(f) => f.1 = x,
                None => fixed.push((v, x)),
            }
        }
        world.initial_state_given(model, &fixed, rng)
    }

    fn initial_belief(&mut self, model: &mut Model) -> Result<Option<Belief>, SimError> {
        if self.known.is_empty() {
            return Ok(None);
        }
        let at: Vec<(Var, usize)> = self
            .known
            .iter()
            .map(|&(i, x)| (model.state_vars[i].var, x))
            .collect();
        let mut b = model.init;
        for &(v, x) in &at {
            let mut ind = vec![0.0; model.mgr.arity(v)];
            ind[x] = 1.0;
            let t = model.mgr.var_table(v, &ind)?;
            b = model.mgr.times(b, t)?;
        }
        match Belief::from_add(model, b) {
            Ok(b) => Ok(Some(b)),
            Err(_) => Err(SimError::NoMass(
                "the initial belief conditioned on the scenario's `known` values".into(),
            )),
        }
    }

    fn replaced(&self, step: u64, state: &[usize], action: usize) -> Vec<Option<Vec<f64>>> {
        let mut out = vec![None; state.len()];
        for (i, o) in out.iter_mut().enumerate() {
            let Some(e) = self.entry(i, step) else {
                continue;
            };
            *o = match &e.kind {
                EntryKind::Hold(x) => {
                    let mut p = vec![0.0; e.arity];
                    p[*x] = 1.0;
                    Some(p)
                }
                EntryKind::Transition(rows) => rows
                    .iter()
                    .find(|(mask, when, _)| {
                        mask[action] && when.iter().all(|&(v, x)| state[v] == x)
                    })
                    .map(|r| r.2.clone()),
            };
        }
        out
    }

    fn ends(&self, action: usize) -> bool {
        self.end.get(action).copied().unwrap_or(false)
    }
}
