//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The `sperseus` binary of this build.
pub const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// A fresh, empty folder for one test: `sperseus-GROUP-TEST-PID` in the
/// system's temporary folder.
pub fn temp_dir(group: &str, test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sperseus-{group}-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `sperseus ARGS...` and returns what it did.
pub fn sperseus(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut c = Command::new(BIN);
    for a in args {
        c.arg(a);
    }
    c.output().expect("run sperseus")
}

/// A tiny MDP in the SPUDD dialect with discount 1 and the given horizon
/// (two switches; `flip` may turn `a` on, `wait` keeps everything): its
/// policy is non-stationary.
pub fn tiny_finite(horizon: u32) -> String {
    format!(
        "\
(variables (a on off) (b up down))
action flip
  a (a (on (0.9 0.1)) (off (0.6 0.4)))
  b (b (up (0.5 0.5)) (down (0.2 0.8)))
endaction
action wait
  a (a (on (1.0 0.0)) (off (0.0 1.0)))
  b (b (up (1.0 0.0)) (down (0.0 1.0)))
endaction
reward (a (on (b (up (2.0)) (down (1.0)))) (off (0.0)))
discount 1.0
horizon {horizon}
"
    )
}

/// Bytes as text (lossy), for messages.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `../shared/models` if present; prints a skip note and returns `None` otherwise.
pub fn corpus() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared/models not found");
        None
    }
}

/// A project model from `spudd_models/`.
pub fn project_model(name: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/spudd_models")).join(name)
}

/// Every assignment of variables with the given domain sizes, last fastest.
pub fn assignments(sizes: &[usize]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for &n in sizes {
        let mut next = Vec::with_capacity(out.len() * n);
        for a in &out {
            for j in 0..n {
                let mut b = a.clone();
                b.push(j);
                next.push(b);
            }
        }
        out = next;
    }
    out
}

/// A decision diagram as SPUDD writes it in its `.dot` output.
pub struct SpuddDot {
    labels: std::collections::HashMap<String, String>,
    edges: std::collections::HashMap<String, Vec<(String, String)>>,
    root: String,
}

impl SpuddDot {
    /// Parses SPUDD's dot output (node lines `"aN" [label="var"]`, leaf lines
    /// `"aN" [label = " value value "]` or `[label = "action "]`, edge lines
    /// `"aN" -> "aM" [label = "value"]`).
    pub fn parse(text: &str) -> SpuddDot {
        let mut labels = std::collections::HashMap::new();
        let mut edges: std::collections::HashMap<String, Vec<(String, String)>> =
            Default::default();
        let mut targets = std::collections::HashSet::new();
        let quoted = |s: &str| -> Vec<String> {
            s.split('"')
                .skip(1)
                .step_by(2)
                .map(str::to_string)
                .collect()
        };
        for line in text.lines() {
            if line.contains("->") {
                let q = quoted(line);
                edges
                    .entry(q[0].clone())
                    .or_default()
                    .push((q[2].trim().to_string(), q[1].clone()));
                targets.insert(q[1].clone());
            } else if line.contains("label") && line.contains("\"a") {
                let q = quoted(line);
                let id = q.iter().find(|s| s.starts_with('a')).unwrap().clone();
                labels.insert(id, q.last().unwrap().trim().to_string());
            }
        }
        let root = labels
            .keys()
            .find(|k| !targets.contains(*k))
            .expect("a root")
            .clone();
        SpuddDot {
            labels,
            edges,
            root,
        }
    }

    /// The leaf label reached by `value_of(var) -> value name`.
    pub fn eval(&self, value_of: &dyn Fn(&str) -> String) -> String {
        let mut node = self.root.clone();
        loop {
            match self.edges.get(&node) {
                None => return self.labels[&node].clone(),
                Some(out) => {
                    let v = value_of(&self.labels[&node]);
                    node = out
                        .iter()
                        .find(|(val, _)| *val == v)
                        .unwrap_or_else(|| panic!("no edge {v} from {node}"))
                        .1
                        .clone();
                }
            }
        }
    }
}

/// `../shared/flat-models` if present; prints a skip note and returns `None` otherwise.
pub fn flat_models() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/flat-models"
    ));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: ../shared/flat-models not found");
        None
    }
}

/// Simulates `ctrl` and checks that every action after an unperceived event
/// is the previous action and is reported held; returns how many such
/// events the runs had (for the caller to require enough of them).
pub fn assert_held_after_unperceived(
    ctrl: &mut sperseus::run::Controller,
    opts: &sperseus::run::simulate::SimOptions,
) -> usize {
    let mut steps: Vec<(u64, usize, bool, bool)> = Vec::new();
    sperseus::run::simulate::simulate(
        ctrl,
        opts,
        Some(&mut |_, st: &sperseus::run::simulate::TraceStep| {
            steps.push((st.episode, st.action, st.perceived, st.held));
            Ok(())
        }),
    )
    .unwrap();
    let mut unperceived = 0;
    for w in steps.windows(2) {
        let (e0, a0, p0, _) = w[0];
        let (e1, a1, _, h1) = w[1];
        if e0 == e1 && !p0 {
            unperceived += 1;
            assert_eq!(
                a0, a1,
                "episode {e1}: the action changed after an unperceived event"
            );
            assert!(
                h1,
                "episode {e1}: a step after an unperceived event is held"
            );
        }
    }
    unperceived
}

/// A POMDP policy file holding the given alpha vectors `(diagram, action)`
/// (one stationary step, no strategies).
pub fn hand_policy(
    model: &sperseus::Model,
    vectors: &[(add::Add, usize)],
) -> sperseus::policy::PolicyFile {
    use sperseus::policy::{
        AlphaVector, ModelHeader, PolicyBody, PolicyFile, SolverInfo, FORMAT, VERSION,
    };
    let roots: Vec<add::Add> = vectors.iter().map(|v| v.0).collect();
    let table = model.mgr.export_packed(&roots).unwrap();
    PolicyFile {
        format: FORMAT.to_string(),
        version: VERSION,
        model: ModelHeader::of(model, model.discount, model.horizon),
        solver: SolverInfo {
            algorithm: "hand".into(),
            iterations: 0,
            bellman_error: None,
            converged: false,
            stop_reason: "hand-made".into(),
            error_bound: None,
            options: vec![],
            initial_value: None,
            upper_bound: None,
            upper_bound_kind: None,
        },
        table,
        body: PolicyBody::Pomdp {
            steps: vec![vectors
                .iter()
                .enumerate()
                .map(|(k, &(_, action))| AlphaVector {
                    root: k as u32,
                    action,
                    ir: vec![0; model.ir_factors.len()],
                    strategy: None,
                })
                .collect()],
        },
    }
}

/// The myopic policy: one vector per action, equal to that action's reward
/// (on Tiger it opens a door once the belief is 0.97 or more; its vectors are
/// no plan's values).
pub fn reward_policy(model: &sperseus::Model) -> sperseus::policy::PolicyFile {
    let v: Vec<(add::Add, usize)> = model
        .actions
        .iter()
        .enumerate()
        .map(|(i, a)| (a.reward, i))
        .collect();
    hand_policy(model, &v)
}

/// Exact `max` over policy trees of the expected total reward of `steps`
/// decisions from belief `b` on Tiger (`spudd_models/tiger.sp`, undiscounted:
/// listening costs 1 and hears right with probability 0.85, a door pays 10
/// or -100 and starts the problem afresh).
pub fn tiger_exact(b: [f64; 2], steps: u32) -> f64 {
    if steps == 0 {
        return 0.0;
    }
    // Rewards R[a][s], a = listen, openLeft, openRight; s = left, right.
    let r = [[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]];
    let mut best = f64::NEG_INFINITY;
    for (a, ra) in r.iter().enumerate() {
        let mut q = b[0] * ra[0] + b[1] * ra[1];
        // Next-state distribution before the observation.
        let next = if a == 0 { b } else { [0.5, 0.5] };
        for o in 0..2 {
            // P(o | s') for s' = left, right.
            let po = if a == 0 {
                if o == 0 {
                    [0.85, 0.15]
                } else {
                    [0.15, 0.85]
                }
            } else {
                [0.5, 0.5]
            };
            let joint = [next[0] * po[0], next[1] * po[1]];
            let p = joint[0] + joint[1];
            if p > 0.0 {
                q += p * tiger_exact([joint[0] / p, joint[1] / p], steps - 1);
            }
        }
        best = best.max(q);
    }
    best
}

/// A Perseus solve of `model` with `opts`, no limits and no callbacks.
pub fn solve_quietly(
    model: &mut sperseus::Model,
    opts: &sperseus::solve::perseus::PerseusOptions,
) -> Result<sperseus::solve::perseus::PerseusSolution, sperseus::solve::SolveError> {
    let limits = sperseus::solve::Limits::default();
    sperseus::solve::perseus::solve(model, opts, &limits, &mut |_| {}, &mut |_, _| {})
}
