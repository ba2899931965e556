//! What a user of a scripted run asks for, measured from its trace steps:
//! per episode the number of decisions and of each action, action group and
//! information-action value (mean and 95% confidence interval over episodes),
//! how many episodes ended on an end action, and for each belief watch the
//! steps from a switch of the true value to its detection (the belief on it
//! above the threshold) and from the detection to a named action.

use serde_json::{json, Map, Value};

use crate::model::Model;
use crate::run::simulate::{mean_ci, num, TraceStep};

use super::DetectRule;

/// One episode's measurement of one belief watch (steps within the episode).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Detection {
    /// First step at which the true value became the watched one (after
    /// being another; `None`: no switch).
    pub switch: Option<u64>,
    /// First step at or after the switch whose belief on the value exceeds the
    /// threshold.
    pub detected: Option<u64>,
    /// First step at or after the detection whose action is the timed one.
    pub acted: Option<u64>,
}

/// Accumulates [`TraceStep`]s into per-episode counts.
#[derive(Clone, Debug)]
pub struct RunStats {
    detect: Vec<DetectRule>,
    groups: Vec<(String, Vec<usize>)>,
    end: Vec<usize>,
    current: Option<u64>,
    counts: Vec<u64>,
    ir_counts: Vec<Vec<u64>>,
    length: u64,
    last_action: usize,
    previous: Vec<Option<usize>>,
    running: Vec<Detection>,
    /// Per episode, the count of each action.
    pub actions: Vec<Vec<u64>>,
    /// Per episode, per IR factor, the count of each value.
    pub ir: Vec<Vec<Vec<u64>>>,
    /// Per episode, the number of decisions.
    pub lengths: Vec<u64>,
    /// Per episode, whether it ended on an end action.
    pub ended: Vec<bool>,
    /// Per episode, per watch, what was measured.
    pub detections: Vec<Vec<Detection>>,
    /// Seconds per step, for durations in seconds.
    pub step_seconds: Option<f64>,
}

impl RunStats {
    /// Counts for `model`'s actions and IR factors, the given watches, action
    /// groups and end actions.
    pub fn new(
        model: &Model,
        detect: Vec<DetectRule>,
        groups: Vec<(String, Vec<usize>)>,
        end: Vec<usize>,
    ) -> RunStats {
        RunStats {
            counts: vec![0; model.actions.len()],
            ir_counts: model
                .ir_factors
                .iter()
                .map(|f| vec![0; f.values.len()])
                .collect(),
            previous: vec![None; detect.len()],
            running: vec![Detection::default(); detect.len()],
            detect,
            groups,
            end,
            current: None,
            length: 0,
            last_action: 0,
            actions: Vec::new(),
            ir: Vec::new(),
            lengths: Vec::new(),
            ended: Vec::new(),
            detections: Vec::new(),
            step_seconds: None,
        }
    }

    /// Also gives durations in seconds, `seconds` per step.
    pub fn with_step_seconds(mut self, seconds: Option<f64>) -> RunStats {
        self.step_seconds = seconds;
        self
    }

    /// Records one step (steps of an episode in order, episodes in order).
    pub fn record(&mut self, st: &TraceStep) {
        if self.current != Some(st.episode) {
            self.finish();
            self.current = Some(st.episode);
        }
        self.counts[st.action] += 1;
        for (c, &x) in self.ir_counts.iter_mut().zip(&st.ir) {
            if let Some(n) = c.get_mut(x) {
                *n += 1;
            }
        }
        self.length += 1;
        self.last_action = st.action;
        for (k, rule) in self.detect.iter().enumerate() {
            let now = st.state[rule.var];
            let d = &mut self.running[k];
            if d.switch.is_none() {
                if let Some(p) = self.previous[k] {
                    if p != rule.value && now == rule.value {
                        d.switch = Some(st.step);
                    }
                }
            }
            self.previous[k] = Some(now);
            if d.switch.is_some() && d.detected.is_none() {
                let b = st
                    .marginals
                    .get(rule.var)
                    .and_then(|m| m.get(rule.value))
                    .copied()
                    .unwrap_or(0.0);
                if b > rule.threshold {
                    d.detected = Some(st.step);
                }
            }
            if d.detected.is_some() && d.acted.is_none() && rule.then == Some(st.action) {
                d.acted = Some(st.step);
            }
        }
    }

    /// Closes the episode in progress (call once after the last step).
    pub fn finish(&mut self) {
        if self.current.take().is_none() {
            return;
        }
        let na = self.counts.len();
        self.actions
            .push(std::mem::replace(&mut self.counts, vec![0; na]));
        let fresh: Vec<Vec<u64>> = self.ir_counts.iter().map(|c| vec![0; c.len()]).collect();
        self.ir.push(std::mem::replace(&mut self.ir_counts, fresh));
        self.lengths.push(std::mem::take(&mut self.length));
        self.ended.push(self.end.contains(&self.last_action));
        let n = self.detect.len();
        self.detections.push(std::mem::replace(
            &mut self.running,
            vec![Detection::default(); n],
        ));
        self.previous = vec![None; n];
    }

    /// Mean per episode of the count of the actions in `set`.
    pub fn mean_count(&self, set: &[usize]) -> (f64, f64) {
        let xs: Vec<f64> = self
            .actions
            .iter()
            .map(|c| set.iter().map(|&a| c[a]).sum::<u64>() as f64)
            .collect();
        let (m, _, h) = mean_ci(&xs);
        (m, h)
    }

    /// Per watch: the steps from switch to detection, and from detection to
    /// the timed action, over the episodes where they happened.
    pub fn latencies(&self, k: usize) -> (Vec<f64>, Vec<f64>) {
        let mut detect = Vec::new();
        let mut act = Vec::new();
        for ep in &self.detections {
            let d = ep[k];
            if let (Some(s), Some(t)) = (d.switch, d.detected) {
                detect.push((t - s) as f64);
                if let Some(a) = d.acted {
                    act.push((a - t) as f64);
                }
            }
        }
        (detect, act)
    }

    /// The measurements as JSON (see the README's scenario section).
    pub fn to_json(&self, model: &Model) -> Value {
        let stat = |xs: &[f64]| {
            let (m, sd, h) = mean_ci(xs);
            json!({"mean": num(m), "sd": num(sd), "ci95": num(h), "n": xs.len()})
        };
        let per = |f: &dyn Fn(usize) -> f64| -> Value {
            let xs: Vec<f64> = (0..self.actions.len()).map(f).collect();
            stat(&xs)
        };
        let mut actions = Map::new();
        for (a, act) in model.actions.iter().enumerate() {
            actions.insert(act.name.clone(), per(&|e| self.actions[e][a] as f64));
        }
        let mut groups = Map::new();
        for (g, set) in &self.groups {
            groups.insert(
                g.clone(),
                per(&|e| set.iter().map(|&a| self.actions[e][a]).sum::<u64>() as f64),
            );
        }
        let mut ir = Map::new();
        for (f, fac) in model.ir_factors.iter().enumerate() {
            let mut vals = Map::new();
            for (x, name) in fac.values.iter().enumerate() {
                vals.insert(name.clone(), per(&|e| self.ir[e][f][x] as f64));
            }
            ir.insert(fac.name.clone(), Value::Object(vals));
        }
        let lengths: Vec<f64> = self.lengths.iter().map(|&x| x as f64).collect();
        let detect: Vec<Value> = self
            .detect
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let v = &model.state_vars[r.var];
                let (d, a) = self.latencies(k);
                let switched = self
                    .detections
                    .iter()
                    .filter(|e| e[k].switch.is_some())
                    .count();
                let secs = |xs: &[f64]| -> Vec<f64> {
                    let k = self.step_seconds.unwrap_or(f64::NAN);
                    xs.iter().map(|x| x * k).collect()
                };
                let mut o = json!({
                    "var": v.name,
                    "value": v.values[r.value],
                    "threshold": r.threshold,
                    "switched": switched,
                    "detected": d.len(),
                    "steps_to_detect": stat(&d),
                });
                if let Some(t) = r.then {
                    o["then"] = model.actions[t].name.clone().into();
                    o["acted"] = a.len().into();
                    o["steps_to_action"] = stat(&a);
                }
                if self.step_seconds.is_some() {
                    o["seconds_to_detect"] = stat(&secs(&d));
                    if r.then.is_some() {
                        o["seconds_to_action"] = stat(&secs(&a));
                    }
                }
                o
            })
            .collect();
        let mut out = json!({
            "episodes": self.actions.len(),
            "ended": self.ended.iter().filter(|&&e| e).count(),
            "steps": stat(&lengths),
            "actions": actions,
            "groups": groups,
            "ir": ir,
            "detect": detect,
        });
        if let Some(k) = self.step_seconds {
            let secs: Vec<f64> = lengths.iter().map(|x| x * k).collect();
            out["step_seconds"] = num(k);
            out["seconds"] = stat(&secs);
        }
        out
    }

    /// A readable summary.
    pub fn to_text(&self, model: &Model) -> String {
        let f = |xs: &[f64]| {
            let (m, _, h) = mean_ci(xs);
            match self.step_seconds {
                Some(k) => format!("{m:.2} ± {h:.2} steps ({:.1} ± {:.1} s)", m * k, h * k),
                None => format!("{m:.2} ± {h:.2} steps"),
            }
        };
        let lengths: Vec<f64> = self.lengths.iter().map(|&x| x as f64).collect();
        let mut s = format!(
            "per episode ({} episodes, {} ended on an end action):\n  length {}\n",
            self.actions.len(),
            self.ended.iter().filter(|&&e| e).count(),
            f(&lengths)
        );
        for (a, act) in model.actions.iter().enumerate() {
            let (m, h) = self.mean_count(&[a]);
            s.push_str(&format!("  {:<20} {m:.2} ± {h:.2}\n", act.name));
        }
        for (g, set) in &self.groups {
            let (m, h) = self.mean_count(set);
            s.push_str(&format!("  [{g}] {m:.2} ± {h:.2}\n"));
        }
        for (k, r) in self.detect.iter().enumerate() {
            let v = &model.state_vars[r.var];
            let (d, a) = self.latencies(k);
            s.push_str(&format!(
                "  {}={} above {}: detected in {} episodes, {} after the switch\n",
                v.name,
                v.values[r.value],
                r.threshold,
                d.len(),
                f(&d)
            ));
            if let Some(t) = r.then {
                s.push_str(&format!(
                    "    then {} in {} episodes, {} after the detection\n",
                    model.actions[t].name,
                    a.len(),
                    f(&a)
                ));
            }
        }
        s
    }
}
