//! The command protocol of `sperseus run`: an online decision loop over any
//! reader and writer ([`serve`]).
//!
//! With `--json`, one JSON object per input line and one reply per line:
//!
//! | input | reply |
//! |---|---|
//! | `{"cmd":"reset"}` (optionally `"state":{"<var>":"<value>",...}` to start at a known state) | `{"action":"<name>","ir":{"<factor>":"<value>"},"value":<f64>}` |
//! | `{"cmd":"observe","observation":{"<obs var>":"<value>",...}}` | the next action, same shape, or `{"done":true,"steps":<n>}` when a finite horizon has ended |
//! | `{"cmd":"act","action":"<name>"}` | `{"ok":true,"action":"<name>","ir":{...}}` |
//! | `{"cmd":"belief"}` | `{"marginals":{"<var>":{"<value>":p,...},...}}` |
//! | `{"cmd":"quit"}` | none; the loop ends (as at end of input) |
//!
//! With `--lookahead D` a decision also carries `"lookahead_depth":<d>`, the
//! depth its search completed (0: the policy's own action, the time budget
//! ran out before depth 1).
//!
//! `observe` updates the belief with the last action (the policy's, or the one set
//! by `act`) and the observation, which must give every observation variable.
//! **MDP policies** observe the next state instead:
//! `{"cmd":"observe","state":{"<var>":"<value>",...}}` with every state variable.
//! A bad line (malformed JSON, unknown command, unknown variable or value, an
//! impossible observation, `observe` before `reset`) gets `{"error":"..."}` and
//! the loop goes on; the controller is unchanged by a failed command. A value that
//! is not finite is written as `null`.
//!
//! **Event-driven models** (a `constraints` block): `observe` reports each
//! *perceived* event; an observation the model marks unobservable is refused
//! (a controller never receives it: the belief update accounts for the events
//! that may have passed unseen). A decision the constraints force (only the
//! previous action allowed) carries `"held":true`, and an `act` that the
//! constraints do not allow after the last action and observation gets an error.
//!
//! Without `--json`, a readable prompt with the commands `reset [var=value ...]`,
//! `observe var=value ...`, `act NAME`, `belief`, `help` and `quit`.
//!
//! [`serve_until`] also ends on an [`Interrupt`] from another thread (Ctrl-C):
//! a command under way is cut (its diagram operations fail, and it gets an
//! error reply), and the loop reads no further line.

use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::solve::StopFlag;

use serde_json::{json, Map, Value};

use super::controller::{ControlError, Controller, Decision};
use super::simulate::num;

/// One parsed command.
#[derive(Debug, Clone, PartialEq)]
enum Cmd {
    Reset(Option<Vec<(String, String)>>),
    Observe {
        observation: Option<Vec<(String, String)>>,
        state: Option<Vec<(String, String)>>,
    },
    Act(String),
    Belief,
    Help,
    Quit,
}

const HELP: &str = "commands:
  reset [var=value ...]   start an episode (optionally at a known state)
  observe var=value ...   report the observation (MDP policies: the next state)
  act NAME                override the action of this step
  belief                  print the belief's marginals
  help                    this text
  quit                    leave";

fn pairs_of(v: &Value, key: &str) -> Result<Option<Vec<(String, String)>>, String> {
    match v.get(key) {
        None => Ok(None),
        Some(Value::Object(m)) => m
            .iter()
            .map(|(k, x)| match x {
                Value::String(s) => Ok((k.clone(), s.clone())),
                other => Err(format!(
                    "`{key}.{k}` must be a value name (a string), not {other}"
                )),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some),
        Some(other) => Err(format!("`{key}` must be an object, not {other}")),
    }
}

fn parse_json(line: &str) -> Result<Cmd, String> {
    let v: Value = serde_json::from_str(line).map_err(|e| format!("malformed JSON: {e}"))?;
    if !v.is_object() {
        return Err("expected a JSON object with a `cmd` field".into());
    }
    let cmd = v
        .get("cmd")
        .and_then(Value::as_str)
        .ok_or("missing string field `cmd`")?;
    match cmd {
        "reset" => Ok(Cmd::Reset(pairs_of(&v, "state")?)),
        "observe" => Ok(Cmd::Observe {
            observation: pairs_of(&v, "observation")?,
            state: pairs_of(&v, "state")?,
        }),
        "act" => Ok(Cmd::Act(
            v.get("action")
                .and_then(Value::as_str)
                .ok_or("`act` needs a string field `action`")?
                .to_string(),
        )),
        "belief" => Ok(Cmd::Belief),
        "help" => Ok(Cmd::Help),
        "quit" | "exit" => Ok(Cmd::Quit),
        other => Err(format!(
            "unknown command `{other}` (expected reset, observe, act, belief)"
        )),
    }
}

fn parse_text(line: &str, mdp: bool) -> Result<Option<Cmd>, String> {
    let mut words = line.split_whitespace();
    let Some(cmd) = words.next() else {
        return Ok(None);
    };
    let rest: Vec<&str> = words.collect();
    let pairs = |ws: &[&str]| -> Result<Vec<(String, String)>, String> {
        ws.iter()
            .map(|w| match w.split_once('=') {
                Some((a, b)) if !a.is_empty() && !b.is_empty() => {
                    Ok((a.to_string(), b.to_string()))
                }
                _ => Err(format!("expected var=value, got `{w}`")),
            })
            .collect()
    };
    let c = match cmd {
        "reset" => Cmd::Reset(if rest.is_empty() {
            None
        } else {
            Some(pairs(&rest)?)
        }),
        "observe" | "obs" | "o" => {
            let p = pairs(&rest)?;
            if mdp {
                Cmd::Observe {
                    observation: None,
                    state: Some(p),
                }
            } else {
                Cmd::Observe {
                    observation: Some(p),
                    state: None,
                }
            }
        }
        "act" => match rest.as_slice() {
            [a] => Cmd::Act(a.to_string()),
            _ => return Err("usage: act NAME".into()),
        },
        "belief" | "b" => Cmd::Belief,
        "help" | "?" => Cmd::Help,
        "quit" | "exit" | "q" => Cmd::Quit,
        other => return Err(format!("unknown command `{other}` (try `help`)")),
    };
    Ok(Some(c))
}

/// Maps `var=value` names to value indices, in the order of `vars`; every
/// variable must be given exactly once.
fn indices(
    what: &str,
    vars: &[(&str, &[String])],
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
        if out[i] != usize::MAX {
            return Err(format!("`{k}` given twice"));
        }
        out[i] = j;
    }
    let missing: Vec<&str> = vars
        .iter()
        .zip(&out)
        .filter(|(_, &j)| j == usize::MAX)
        .map(|((n, _), _)| *n)
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "missing {what} variable(s): {}",
            missing.join(", ")
        ));
    }
    Ok(out)
}

/// The loop's state: a controller and the command handlers.
struct Session {
    ctrl: Controller,
}

enum Reply {
    Decision(Decision),
    Done(usize),
    Acted(Decision),
    Marginals(Vec<Vec<f64>>),
    Help,
    Quit,
}

impl Session {
    fn state_names(&self) -> Vec<(&str, &[String])> {
        self.ctrl
            .model()
            .state_vars
            .iter()
            .map(|v| (v.name.as_str(), v.values.as_slice()))
            .collect()
    }

    fn next_decision(&mut self) -> Result<Reply, String> {
        if self.ctrl.is_done() {
            return Ok(Reply::Done(self.ctrl.step()));
        }
        self.ctrl.action().map(Reply::Decision).map_err(err)
    }

    fn handle(&mut self, cmd: Cmd) -> Result<Reply, String> {
        match cmd {
            Cmd::Reset(None) => {
                self.ctrl.reset().map_err(err)?;
                self.next_decision()
            }
            Cmd::Reset(Some(p)) => {
                let s = indices("state", &self.state_names(), &p)?;
                self.ctrl.reset_to_state(&s).map_err(err)?;
                self.next_decision()
            }
            Cmd::Observe { observation, state } => {
                if !self.ctrl.is_started() {
                    return Err(err(ControlError::NotStarted));
                }
                let values = if self.ctrl.is_mdp() {
                    let Some(p) = state else {
                        return Err("this is an MDP policy: observe the next state with \"state\":{\"<var>\":\"<value>\",...}".into());
                    };
                    indices("state", &self.state_names(), &p)?
                } else {
                    let Some(p) = observation else {
                        return Err(
                            "observe needs \"observation\":{\"<obs var>\":\"<value>\",...}".into(),
                        );
                    };
                    let vars: Vec<(&str, &[String])> = self
                        .ctrl
                        .model()
                        .obs_vars
                        .iter()
                        .map(|v| (v.name.as_str(), v.values.as_slice()))
                        .collect();
                    indices("observation", &vars, &p)?
                };
                self.ctrl.observe(&values).map_err(err)?;
                self.next_decision()
            }
            Cmd::Act(name) => {
                let a = self
                    .ctrl
                    .model()
                    .action_index(&name)
                    .ok_or_else(|| format!("unknown action `{name}`"))?;
                self.ctrl.act(a).map(Reply::Acted).map_err(err)
            }
            Cmd::Belief => self
                .ctrl
                .belief_marginals()
                .map(Reply::Marginals)
                .map_err(err),
            Cmd::Help => Ok(Reply::Help),
            Cmd::Quit => Ok(Reply::Quit),
        }
    }

    fn ir_json(&self, d: &Decision) -> Value {
        let m = self.ctrl.model();
        Value::Object(
            m.ir_factors
                .iter()
                .zip(&d.ir)
                .map(|(f, &x)| (f.name.clone(), Value::from(f.values[x].clone())))
                .collect(),
        )
    }

    fn to_json(&self, r: &Reply) -> Value {
        let m = self.ctrl.model();
        match r {
            Reply::Decision(d) => {
                let mut j = json!({
                    "action": m.actions[d.action].name,
                    "ir": self.ir_json(d),
                    "value": num(d.value),
                });
                if d.held {
                    j["held"] = true.into();
                }
                if let Some(r) = self.ctrl.lookahead_report() {
                    j["lookahead_depth"] = r.depth.into();
                }
                j
            }
            Reply::Done(n) => json!({"done": true, "steps": n}),
            Reply::Acted(d) => json!({
                "ok": true,
                "action": m.actions[d.action].name,
                "ir": self.ir_json(d),
            }),
            Reply::Marginals(ms) => {
                let mut out = Map::new();
                for (v, p) in m.state_vars.iter().zip(ms) {
                    let d: Map<String, Value> = v
                        .values
                        .iter()
                        .zip(p)
                        .map(|(x, &q)| (x.clone(), num(q)))
                        .collect();
                    out.insert(v.name.clone(), Value::Object(d));
                }
                json!({ "marginals": out })
            }
            Reply::Help => json!({ "help": HELP }),
            Reply::Quit => json!({}),
        }
    }

    fn to_text(&self, r: &Reply) -> String {
        let m = self.ctrl.model();
        let ir = |d: &Decision| {
            m.ir_factors
                .iter()
                .zip(&d.ir)
                .map(|(f, &x)| format!("  {}={}", f.name, f.values[x]))
                .collect::<String>()
        };
        match r {
            Reply::Decision(d) => format!(
                "step {}: do {}{}  (value {:.6}){}{}",
                self.ctrl.step(),
                m.actions[d.action].name,
                ir(d),
                d.value,
                if d.held {
                    "  [held by the constraints]"
                } else {
                    ""
                },
                match self.ctrl.lookahead_report() {
                    Some(r) => format!("  [lookahead depth {}]", r.depth),
                    None => String::new(),
                }
            ),
            Reply::Done(n) => {
                format!("the horizon has ended after {n} decisions; `reset` to start again")
            }
            Reply::Acted(d) => format!("action set to {}{}", m.actions[d.action].name, ir(d)),
            Reply::Marginals(ms) => m
                .state_vars
                .iter()
                .zip(ms)
                .map(|(v, p)| {
                    let parts: Vec<String> = v
                        .values
                        .iter()
                        .zip(p)
                        .map(|(x, q)| format!("{x} {q:.6}"))
                        .collect();
                    format!("{}: {}", v.name, parts.join(", "))
                })
                .collect::<Vec<_>>()
                .join("\n"),
            Reply::Help => HELP.to_string(),
            Reply::Quit => String::new(),
        }
    }
}

fn err(e: ControlError) -> String {
    e.to_string()
}

/// How [`serve`] talks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Protocol {
    /// One JSON object per line each way.
    Json,
    /// Readable commands and answers.
    Text {
        /// Print a greeting and a `> ` prompt before each command.
        prompt: bool,
    },
}

/// Runs the decision loop: reads commands from `input` until `quit` or the end
/// of input, answering each on `output` (see the module documentation). A bad
/// command gets an error reply and leaves the controller unchanged; the loop
/// ends early, without an error, when `output` is closed. Returns the
/// controller (with its belief where the loop left it), or the read error.
pub fn serve(
    ctrl: Controller,
    input: impl BufRead,
    out: impl Write,
    protocol: Protocol,
    greeting: &str,
) -> std::io::Result<Controller> {
    serve_until(ctrl, input, out, protocol, greeting, &Interrupt::new()).map(|(c, _)| c)
}

/// A request, from another thread, that [`serve_until`] end.
#[derive(Clone, Debug, Default)]
pub struct Interrupt {
    stop: StopFlag,
    /// Whether the loop is waiting for its next line.
    reading: Arc<AtomicBool>,
}

impl Interrupt {
    /// No request yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the loop to end. Returns whether it is waiting for input, where it
    /// cannot see the request before a line arrives: a Ctrl-C handler should
    /// then end the process itself (every reply has been written and flushed).
    pub fn request(&self) -> bool {
        self.stop.stop();
        self.reading.load(Ordering::SeqCst)
    }

    /// Whether the loop was asked to end.
    pub fn is_requested(&self) -> bool {
        self.stop.is_set()
    }
}

/// [`serve`] that also ends when `interrupt` is requested: before reading a
/// line, and after a line arrives (which is then not answered); a command
/// under way fails with an error reply. Returns the controller and whether
/// the interrupt ended the loop.
pub fn serve_until(
    mut ctrl: Controller,
    mut input: impl BufRead,
    mut out: impl Write,
    protocol: Protocol,
    greeting: &str,
    interrupt: &Interrupt,
) -> std::io::Result<(Controller, bool)> {
    ctrl.model_mut()
        .mgr
        .set_interrupt(None, Some(interrupt.stop.flag()));
    let mut session = Session { ctrl };
    let prompt = protocol == Protocol::Text { prompt: true };
    if prompt {
        let _ = writeln!(out, "{greeting}");
    }
    let mut bytes = Vec::new();
    loop {
        if prompt {
            let _ = write!(out, "> ");
            let _ = out.flush();
        }
        bytes.clear();
        interrupt.reading.store(true, Ordering::SeqCst);
        if interrupt.is_requested() {
            break;
        }
        let n = input.read_until(b'\n', &mut bytes);
        interrupt.reading.store(false, Ordering::SeqCst);
        let n = match n {
            Ok(n) => n,
            Err(e) => {
                session.ctrl.model_mut().mgr.set_interrupt(None, None);
                return Err(e);
            }
        };
        if n == 0 || interrupt.is_requested() {
            break;
        }
        let json = protocol == Protocol::Json;
        // A line that is not UTF-8 is a bad command like any other.
        let parsed = match std::str::from_utf8(&bytes).map(str::trim) {
            Ok("") => continue,
            Ok(text) if json => parse_json(text).map(Some),
            Ok(text) => parse_text(text, session.ctrl.is_mdp()),
            Err(e) => Err(format!("the line is not UTF-8 text ({e})")),
        };
        let reply = match parsed {
            Ok(None) => continue,
            Ok(Some(c)) => session.handle(c),
            Err(e) => Err(e),
        };
        let written = match &reply {
            Ok(Reply::Quit) => break,
            Ok(r) if json => writeln!(out, "{}", session.to_json(r)),
            Ok(r) => writeln!(out, "{}", session.to_text(r)),
            Err(e) if json => writeln!(out, "{}", json!({ "error": e })),
            Err(e) => writeln!(out, "error: {e}"),
        };
        if written.and_then(|_| out.flush()).is_err() {
            // The reader went away: nothing more to say.
            break;
        }
    }
    let mut ctrl = session.ctrl;
    ctrl.model_mut().mgr.set_interrupt(None, None);
    let stopped = interrupt.is_requested();
    Ok((ctrl, stopped))
}
