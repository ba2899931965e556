//! Event-driven POMDPs with action constraints: the `constraints` block (and its
//! errors), constraint-compliant Perseus against an exact constrained value
//! iteration, byte-identical results for a block that restricts nothing, and
//! execution (unobservable events, held and refused actions).

mod common;

use std::io::Write;
use std::process::{Command, Stdio};

use sperseus::policy::PolicyFile;
use sperseus::run::simulate::SimOptions;
use sperseus::run::Controller;
use sperseus::solve::perseus::{self, PerseusOptions, PerseusSolution, StrategySearch};
use sperseus::solve::Limits;
use sperseus::Model;

const BIN: &str = env!("CARGO_BIN_EXE_sperseus");

/// A target on the left or the right. Every decision is an event: the target
/// switched sides (seen, or missed: the false negative `fn`), or a detection
/// without a switch (a false positive). Observations depend on the transition.
const TRACKER: &str = "\
(variables (pos left right))
(observations (det seenLeft seenRight fn))
init (pos (left (0.5)) (right (0.5)))
dd move (pos (left (pos' (left (0.6)) (right (0.4))))
             (right (pos' (left (0.4)) (right (0.6))))) enddd
dd sensor
  (pos (left (pos' (left (det' (seenLeft (0.7)) (seenRight (0.3)) (fn (0.0))))
                   (right (det' (seenLeft (0.0)) (seenRight (0.75)) (fn (0.25))))))
       (right (pos' (left (det' (seenLeft (0.75)) (seenRight (0.0)) (fn (0.25))))
                    (right (det' (seenLeft (0.3)) (seenRight (0.7)) (fn (0.0)))))))
enddd
action lookLeft
  pos (move)
  observe det (sensor) endobserve
  cost (pos (left (0)) (right (1)))
endaction
action lookRight
  pos (move)
  observe det (sensor) endobserve
  cost (pos (left (1)) (right (0)))
endaction
action scan
  pos (move)
  observe det (sensor) endobserve
  cost (0.55)
endaction
reward (0)
discount 0.9
";

/// The tracker's false negative, held and never received.
const HOLD: &str = "constraints\n  unobservable (det fn)\n  hold (det fn)\nendconstraints\n";

/// Explicit allowed sets besides the hold: after looking left and seeing the
/// target left the robot keeps looking left; after looking left and seeing it
/// right, it must scan before it may turn.
const GUARD: &str = "constraints
  unobservable (det fn)
  after lookLeft (det seenLeft) allow (lookLeft)
  after lookLeft (det seenRight) allow (scan)
endconstraints
";

fn model(name: &str, text: &str) -> Model {
    Model::from_bytes(name, text.as_bytes()).unwrap_or_else(|d| panic!("{}", d.render()))
}

fn error(text: &str) -> String {
    match Model::from_bytes("test.sp", text.as_bytes()) {
        Ok(_) => panic!("expected an error"),
        Err(d) => d.render(),
    }
}

fn solve(m: &mut Model, opts: &PerseusOptions) -> PerseusSolution {
    perseus::solve(m, opts, &Limits::default(), &mut |_| {}, &mut |_, _| {}).unwrap()
}

#[test]
fn constraint_errors_are_positioned() {
    let cases = [
        ("unknown_obs_var", "constraints\n  hold (sensor fn)\nendconstraints\n"),
        ("state_var", "constraints\n  hold (pos left)\nendconstraints\n"),
        ("unknown_value", "constraints\n  hold (det lost)\nendconstraints\n"),
        (
            "unknown_action",
            "constraints\n  after turn (det fn) allow (scan)\nendconstraints\n",
        ),
        (
            "empty_allow",
            "constraints\n  after scan (det fn) allow ()\nendconstraints\n",
        ),
        (
            "no_action_left",
            "constraints\n  hold (det fn)\n  after * (det fn) allow (scan)\nendconstraints\n",
        ),
        ("no_condition", "constraints\n  hold allow (scan)\nendconstraints\n"),
        (
            "missing_allow",
            "constraints\n  after scan (det fn) (scan)\nendconstraints\n",
        ),
        ("unknown_statement", "constraints\n  keep (det fn)\nendconstraints\n"),
        ("unterminated", "constraints\n  hold (det fn)\n"),
        ("empty_term", "constraints\n  hold (det)\nendconstraints\n"),
        (
            "second_block",
            "constraints\n  hold (det fn)\nendconstraints\nconstraints\n  hold (det fn)\nendconstraints\n",
        ),
    ];
    for (name, block) in cases {
        let text = format!("{TRACKER}{block}");
        insta::assert_snapshot!(format!("constraint_error_{name}"), error(&text));
    }
    let mdp = "(variables (x a b))\naction go x (SAMEx) endaction\nreward (x (a (1)) (b (0)))\ndiscount 0.9\nconstraints\n  hold (x a)\nendconstraints\n";
    insta::assert_snapshot!("constraint_error_mdp", error(mdp));
}

#[test]
fn info_shows_transition_observations_and_constraints() {
    let mut m = model("tracker.sp", &format!("{TRACKER}{GUARD}"));
    let info = sperseus::info::Info::of(&mut m).unwrap();
    assert!(info.observations_on_transitions);
    assert_eq!(
        info.constraints,
        vec![
            "unobservable (det fn)",
            "after lookLeft (det seenLeft) allow (lookLeft)",
            "after lookLeft (det seenRight) allow (scan)",
        ]
    );
    // {lookLeft} (after lookLeft and seenLeft or fn), {scan} (after lookLeft
    // and seenRight, or scan and fn), {lookRight} (after lookRight and fn).
    let sets: Vec<Vec<String>> = info.restricted_sets.clone();
    assert_eq!(
        sets,
        vec![vec!["lookLeft"], vec!["lookRight"], vec!["scan"]],
        "{sets:?}"
    );
    assert!(info
        .to_text()
        .contains("after lookLeft (det seenRight) allow (scan)"));
}

/// The model's flat tables: `t[a][s][s']`, `o[a][s][s'][o]`, `r[a][s]`.
struct Flat {
    t: Vec<Vec<Vec<f64>>>,
    o: Vec<Vec<Vec<Vec<f64>>>>,
    r: Vec<Vec<f64>>,
    b0: Vec<f64>,
    gamma: f64,
}

/// States and joint observations enumerated (first variable most significant).
fn flatten(m: &Model) -> Flat {
    let ss = common::assignments(
        &m.state_vars
            .iter()
            .map(|v| v.values.len())
            .collect::<Vec<_>>(),
    );
    let os = common::assignments(
        &m.obs_vars
            .iter()
            .map(|v| v.values.len())
            .collect::<Vec<_>>(),
    );
    let mut assign = vec![0usize; m.mgr.var_count()];
    let mut t = Vec::new();
    let mut o = Vec::new();
    let mut r = Vec::new();
    for a in &m.actions {
        let (mut ta, mut oa, mut ra) = (Vec::new(), Vec::new(), Vec::new());
        for s in &ss {
            for (v, &x) in m.state_vars.iter().zip(s) {
                assign[v.var.index()] = x;
            }
            ra.push(m.mgr.eval(a.reward, &assign).unwrap());
            let (mut ts, mut os_) = (Vec::new(), Vec::new());
            for s2 in &ss {
                for (v, &x) in m.state_vars.iter().zip(s2) {
                    assign[v.next.index()] = x;
                }
                ts.push(
                    a.cpts
                        .iter()
                        .map(|&c| m.mgr.eval(c, &assign).unwrap())
                        .product(),
                );
                let mut po = Vec::new();
                for ob in &os {
                    for (v, &x) in m.obs_vars.iter().zip(ob) {
                        assign[v.var.index()] = x;
                    }
                    po.push(
                        a.obs
                            .iter()
                            .map(|&f| m.mgr.eval(f, &assign).unwrap())
                            .product(),
                    );
                }
                os_.push(po);
            }
            ta.push(ts);
            oa.push(os_);
        }
        t.push(ta);
        o.push(oa);
        r.push(ra);
    }
    let b0 = ss
        .iter()
        .map(|s| {
            for (v, &x) in m.state_vars.iter().zip(s) {
                assign[v.var.index()] = x;
            }
            m.mgr.eval(m.init, &assign).unwrap()
        })
        .collect();
    Flat {
        t,
        o,
        r,
        b0,
        gamma: m.discount,
    }
}

/// Exact constrained value iteration on a dense grid of the belief line (two
/// states), independent of the solver: Q-vectors of every action at every grid
/// belief, where the successor of observation `o` after `a` is the best vector
/// whose action is in `allowed[a][o]`. Returns `max_a Q(b0, a)`: to convergence,
/// or with `horizon` steps to go (from zero).
#[allow(clippy::needless_range_loop)] // indices into several tables at once
fn grid_value(f: &Flat, allowed: &[Vec<Vec<bool>>], horizon: Option<usize>) -> f64 {
    let (na, n) = (f.t.len(), f.b0.len());
    assert_eq!(n, 2, "the grid iteration is for two-state models");
    let no = f.o[0][0][0].len();
    let grid: Vec<[f64; 2]> = (0..=400)
        .map(|i| [i as f64 / 400.0, 1.0 - i as f64 / 400.0])
        .collect();
    let rmin = f.r.iter().flatten().cloned().fold(f64::INFINITY, f64::min);
    // Zero steps to go are worth nothing; an infinite horizon starts from a
    // lower bound.
    let start = match horizon {
        Some(_) => 0.0,
        None => rmin / (1.0 - f.gamma),
    };
    let mut vectors: Vec<(Vec<f64>, usize)> = (0..na).map(|a| (vec![start; n], a)).collect();
    let dot = |b: &[f64], x: &[f64]| b.iter().zip(x).map(|(p, v)| p * v).sum::<f64>();
    let mut last = f64::NEG_INFINITY;
    for _ in 0..horizon.unwrap_or(600) {
        let mut next: Vec<(Vec<f64>, usize)> = Vec::new();
        for b in &grid {
            for a in 0..na {
                let mut alpha = f.r[a].clone();
                for o in 0..no {
                    // g_k(s) = sum_s' T O alpha_k(s'), best allowed k at b.
                    let mut best: Option<(f64, Vec<f64>)> = None;
                    for (v, act) in &vectors {
                        if !allowed[a][o][*act] {
                            continue;
                        }
                        let g: Vec<f64> = (0..n)
                            .map(|s| {
                                (0..n)
                                    .map(|s2| f.t[a][s][s2] * f.o[a][s][s2][o] * v[s2])
                                    .sum()
                            })
                            .collect();
                        let x = dot(b, &g);
                        if best.as_ref().is_none_or(|(y, _)| x > *y) {
                            best = Some((x, g));
                        }
                    }
                    let (_, g) = best.expect("an allowed successor");
                    for s in 0..n {
                        alpha[s] += f.gamma * g[s];
                    }
                }
                if !next.iter().any(|(x, y)| *y == a && x == &alpha) {
                    next.push((alpha, a));
                }
            }
        }
        vectors = next;
        let v0 = vectors
            .iter()
            .map(|(x, _)| dot(&f.b0, x))
            .fold(f64::NEG_INFINITY, f64::max);
        if horizon.is_none() && (v0 - last).abs() < 1e-10 {
            return v0;
        }
        last = v0;
    }
    last
}

/// `allowed[a][o][b]` from the model's constraints (all true without).
fn allowed_table(m: &Model) -> Vec<Vec<Vec<bool>>> {
    let na = m.actions.len();
    let os = common::assignments(
        &m.obs_vars
            .iter()
            .map(|v| v.values.len())
            .collect::<Vec<_>>(),
    );
    (0..na)
        .map(|a| {
            os.iter()
                .map(|o| match &m.constraints {
                    Some(c) => c.allowed_after(a, o, na),
                    None => vec![true; na],
                })
                .collect()
        })
        .collect()
}

#[test]
fn cc_perseus_matches_exact_constrained_value_iteration() {
    for (name, block) in [("hold", HOLD), ("guard", GUARD)] {
        let mut m = model("tracker.sp", &format!("{TRACKER}{block}"));
        let exact_c = grid_value(&flatten(&m), &allowed_table(&m), None);
        let plain = model("tracker.sp", TRACKER);
        let exact_u = grid_value(&flatten(&plain), &allowed_table(&plain), None);
        let sol = solve(&mut m, &PerseusOptions::default());
        let v = sol.initial_value;
        println!("{name}: CC-Perseus {v:.6}, exact constrained {exact_c:.6}, exact unconstrained {exact_u:.6}");
        assert!(exact_c <= exact_u + 1e-9, "{name}: constraints cannot help");
        assert!(
            (v - exact_c).abs() <= 0.01 * exact_c.abs(),
            "{name}: CC-Perseus {v} vs exact {exact_c}"
        );
        assert!(
            v <= exact_u + 1e-9,
            "{name}: {v} above the unconstrained optimum {exact_u}"
        );
        // The unconstrained solve of the same model is near the unconstrained
        // optimum, above the constrained one: the constraint matters here.
        let mut u = model("tracker.sp", &format!("{TRACKER}{block}"));
        let free = solve(
            &mut u,
            &PerseusOptions {
                ignore_constraints: true,
                ..Default::default()
            },
        );
        assert!((free.initial_value - exact_u).abs() <= 0.01 * exact_u.abs());
        assert!(free.initial_value > exact_c + 0.01 * exact_c.abs());
    }
}

#[test]
fn a_block_that_restricts_nothing_gives_plain_perseus_byte_for_byte() {
    let vacuous =
        "constraints\n  after * (det fn) allow (lookLeft lookRight scan)\nendconstraints\n";
    let mut with = model("tracker.sp", &format!("{TRACKER}{vacuous}"));
    assert!(with.constraints.is_none());
    assert!(with
        .warnings
        .iter()
        .any(|w| w.message.contains("restricts nothing")));
    let mut without = model("tracker.sp", TRACKER);
    assert_eq!(with.fingerprint, without.fingerprint);
    let opts = PerseusOptions::default();
    let a = solve(&mut with, &opts)
        .to_policy(&with, vec![])
        .unwrap()
        .to_ron();
    let b = solve(&mut without, &opts)
        .to_policy(&without, vec![])
        .unwrap()
        .to_ron();
    assert_eq!(a, b);
}

#[test]
fn constrained_solves_keep_a_vector_for_every_restricted_set_and_valid_files() {
    for block in [HOLD, GUARD] {
        for horizon in [None, Some(Some(6))] {
            let mut m = model("tracker.sp", &format!("{TRACKER}{block}"));
            let opts = PerseusOptions {
                horizon,
                ..Default::default()
            };
            let mut checked = 0;
            let sol = perseus::solve(
                &mut m,
                &opts,
                &Limits::default(),
                &mut |_| {},
                &mut |model, s| {
                    s.to_policy(model, vec![]).unwrap().validate().unwrap();
                    checked += 1;
                },
            )
            .unwrap();
            assert!(checked > 0);
            let c = m.constraints.clone().unwrap();
            for (t, set) in sol.steps.iter().enumerate() {
                for s in &c.required {
                    assert!(
                        set.iter().any(|v| s.contains(&v.action)),
                        "step {t}: no vector of {s:?}"
                    );
                }
            }
            let f = sol.to_policy(&m, vec![]).unwrap();
            f.validate().unwrap();
            assert_eq!(f.model.constraints, m.constraint_statements());
            let back = PolicyFile::from_ron("x", &f.to_ron()).unwrap();
            assert_eq!(
                back.model.constraints.len(),
                c.rules.len() + c.unobservable.len()
            );
        }
    }
}

#[test]
fn finite_horizon_cc_perseus_matches_exact_constrained_value_iteration() {
    let h = 8;
    let opts = PerseusOptions {
        horizon: Some(Some(h as u32)),
        ..Default::default()
    };
    for (name, block) in [("hold", HOLD), ("guard", GUARD)] {
        let mut c = model("tracker.sp", &format!("{TRACKER}{block}"));
        let exact = grid_value(&flatten(&c), &allowed_table(&c), Some(h));
        let mut u = model("tracker.sp", TRACKER);
        let exact_u = grid_value(&flatten(&u), &allowed_table(&u), Some(h));
        let vc = solve(&mut c, &opts).initial_value;
        let vu = solve(&mut u, &opts).initial_value;
        println!("{name}, horizon {h}: CC-Perseus {vc:.6}, exact {exact:.6}; unconstrained {vu:.6}, exact {exact_u:.6}");
        assert!(
            (vc - exact).abs() <= 0.01 * exact.abs(),
            "{name}: {vc} vs {exact}"
        );
        assert!(vc <= exact_u + 1e-9 && vc < vu, "{name}: {vc} vs {vu}");
    }
}

#[test]
fn observations_on_transitions_work_with_exact_search_and_predictive_refuses() {
    let mut m = model("tracker.sp", TRACKER);
    let exact = solve(
        &mut m,
        &PerseusOptions {
            strategy_search: StrategySearch::Exact,
            ..Default::default()
        },
    );
    assert!(exact.initial_value.is_finite());
    let e = perseus::solve(
        &mut m,
        &PerseusOptions {
            strategy_search: StrategySearch::Predictive,
            ..Default::default()
        },
        &Limits::default(),
        &mut |_| {},
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("next-state variables only"), "{e}");
    let mut c = model("tracker.sp", &format!("{TRACKER}{HOLD}"));
    let e = perseus::solve(
        &mut c,
        &PerseusOptions {
            strategy_search: StrategySearch::Predictive,
            ..Default::default()
        },
        &Limits::default(),
        &mut |_| {},
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("cannot follow action constraints"), "{e}");
}

#[test]
fn simulation_holds_the_action_after_every_unperceived_event() {
    let mut m = model("tracker.sp", &format!("{TRACKER}{HOLD}"));
    let f = solve(&mut m, &PerseusOptions::default())
        .to_policy(&m, vec![])
        .unwrap();
    let mut ctrl = Controller::new(m, &f).unwrap();
    let opts = SimOptions {
        episodes: 40,
        steps: 60,
        seed: 5,
    };
    let unperceived = common::assert_held_after_unperceived(&mut ctrl, &opts);
    assert!(unperceived > 50, "only {unperceived} unperceived events");
}

#[test]
fn the_belief_after_unperceived_events_is_the_posterior_over_them() {
    // After lookLeft at the uniform belief, the next perceived event is
    // `seenLeft`. By hand: a false negative happens only on a switch, so
    // M_f maps (l, r) to 0.1 (r, l): sum_k M_f^k b = (b_l + 0.1 b_r, b_r + 0.1 b_l) / (1 - 0.01)
    // for b uniform: (0.5, 0.5) up to normalisation, then the seenLeft update:
    // P(l') ∝ 0.5 * 0.6 * 0.7 + 0.5 * 0.4 * 0.75 = 0.36, P(r') ∝ 0.5 * 0.4 * 0.0 + 0.5 * 0.6 * 0.3 = 0.09.
    let mut m = model("tracker.sp", &format!("{TRACKER}{HOLD}"));
    let f = solve(&mut m, &PerseusOptions::default())
        .to_policy(&m, vec![])
        .unwrap();
    let mut ctrl = Controller::new(m, &f).unwrap();
    ctrl.reset().unwrap();
    ctrl.act(0).unwrap();
    ctrl.observe(&[0]).unwrap();
    let b = ctrl.belief_marginals().unwrap();
    assert!((b[0][0] - 0.36 / 0.45).abs() < 1e-9, "{b:?}");
    // From a belief that is not uniform the mixture matters: start at `left`.
    ctrl.reset_to_state(&[0]).unwrap();
    ctrl.act(0).unwrap();
    ctrl.observe(&[0]).unwrap();
    // mixture (1, 0) + 0.1 (0, 1) + 0.01 (1, 0) + ... = (1/0.99, 0.1/0.99)
    let (l, r) = (1.0 / 0.99, 0.1 / 0.99);
    let pl = l * 0.6 * 0.7 + r * 0.4 * 0.75;
    let pr = l * 0.4 * 0.0 + r * 0.6 * 0.3;
    let b = ctrl.belief_marginals().unwrap();
    assert!(
        (b[0][0] - pl / (pl + pr)).abs() < 1e-9,
        "{b:?} vs {}",
        pl / (pl + pr)
    );
    assert!(ctrl.observe(&[2]).is_err(), "fn is never received");
}

/// `run --json` with the guard constraints: an unobservable observation is
/// refused, a forced decision says it is held, a disallowed `act` is refused.
#[test]
fn run_json_enforces_the_constraints() {
    let dir = std::env::temp_dir().join(format!("sperseus-ed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model_path = dir.join("guard.sp");
    std::fs::write(&model_path, format!("{TRACKER}{GUARD}")).unwrap();
    let policy = dir.join("guard.policy");
    let st = Command::new(BIN)
        .args(["solve", "-q"])
        .arg(&model_path)
        .arg("-o")
        .arg(&policy)
        .status()
        .unwrap();
    assert!(st.success());
    let mut child = Command::new(BIN)
        .arg("run")
        .arg(&model_path)
        .arg(&policy)
        .arg("--json")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let input = [
        r#"{"cmd":"reset"}"#,
        r#"{"cmd":"act","action":"lookLeft"}"#,
        r#"{"cmd":"observe","observation":{"det":"fn"}}"#,
        r#"{"cmd":"observe","observation":{"det":"seenLeft"}}"#,
        r#"{"cmd":"act","action":"scan"}"#,
        r#"{"cmd":"act","action":"lookLeft"}"#,
    ];
    child
        .stdin
        .take()
        .unwrap()
        .write_all((input.join("\n") + "\n").as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6, "{lines:?}");
    assert!(lines[0]["action"].is_string());
    assert_eq!(lines[1]["ok"], true);
    let e = lines[2]["error"].as_str().unwrap();
    assert!(e.contains("unobservable online"), "{e}");
    assert_eq!(lines[3]["action"], "lookLeft");
    assert_eq!(lines[3]["held"], true);
    let e = lines[4]["error"].as_str().unwrap();
    assert!(e.contains("not allowed after `lookLeft`"), "{e}");
    assert_eq!(lines[5]["ok"], true);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn convert_writes_the_constraints_and_refuses_pomdp() {
    let mut m = model("guard.sp", &format!("{TRACKER}{GUARD}"));
    let text = sperseus::model::export::to_sp(&mut m).unwrap();
    assert!(text.contains("constraints\n  unobservable (det fn)\n"));
    let back = model("guard.sp", &text);
    assert_eq!(back.fingerprint, m.fingerprint);
    let e = sperseus::model::export::to_pomdp(&mut m)
        .unwrap_err()
        .to_string();
    assert!(e.contains("action constraints"), "{e}");
}

/// A new episode starts without the constraint of the last one, whichever
/// reset starts it (`reset_to_belief` is what scenario runs use).
#[test]
fn every_reset_forgets_the_last_episodes_constraint() {
    let mut m = model("guard.sp", &format!("{TRACKER}{GUARD}"));
    let f = solve(&mut m, &PerseusOptions::default())
        .to_policy(&m, vec![])
        .unwrap();
    let mut ctrl = Controller::new(m, &f).unwrap();
    let all = ctrl.allowed_actions();
    assert_eq!(all.len(), 3);
    for reset in 0..3 {
        ctrl.reset().unwrap();
        ctrl.act(0).unwrap(); // lookLeft
        ctrl.observe(&[0]).unwrap(); // seenLeft: only lookLeft is allowed
        assert!(ctrl.action().unwrap().held);
        assert_eq!(ctrl.allowed_actions(), vec![0]);
        match reset {
            0 => ctrl.reset().unwrap(),
            1 => {
                let b = sperseus::run::belief::Belief::initial(ctrl.model());
                ctrl.reset_to_belief(b).unwrap()
            }
            _ => ctrl.reset_to_state(&[1]).unwrap(),
        }
        assert_eq!(ctrl.allowed_actions(), all, "reset {reset}");
        assert!(!ctrl.action().unwrap().held, "reset {reset}");
    }
}
