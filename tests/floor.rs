//! The anytime floor of finite-horizon POMDP solves: the decisions that a
//! solve cut short leaves without point backups take QMDP's vectors (one per
//! action, `R_a + γ T_a V_{k-1}` with the MDP's exact `k - 1`-step value), and
//! the reported lower bound is a plan's value: one action repeated at those
//! decisions, then the point backups' best plan.

mod common;

use sperseus::run::belief::{self, Belief};
use sperseus::solve::mdp::{self, MdpOptions};
use sperseus::solve::perseus::{self, PerseusOptions, PerseusSolution};
use sperseus::solve::{Limits, StopReason};
use sperseus::Model;

const H: u32 = 8;

fn tiger() -> Model {
    Model::load(&common::project_model("tiger.sp")).unwrap_or_else(|d| panic!("{}", d.render()))
}

fn solve_steps(m: &mut Model, steps: u64) -> PerseusSolution {
    solve_with(m, steps, (false, true))
}

/// The floor as it is, without a selection of the fill.
fn solve_floor(m: &mut Model, steps: u64) -> PerseusSolution {
    solve_with(m, steps, (false, false))
}

fn solve_with(
    m: &mut Model,
    steps: u64,
    (complete_cut, select_fill): (bool, bool),
) -> PerseusSolution {
    let opts = PerseusOptions {
        horizon: Some(Some(H)),
        iterations: steps,
        complete_cut,
        select_fill,
        ..Default::default()
    };
    perseus::solve(m, &opts, &Limits::default(), &mut |_| {}, &mut |_, _| {}).unwrap()
}

/// The value of the best vector of `set` at each state.
fn envelope_at_states(m: &mut Model, set: &[sperseus::vectors::Vector]) -> Vec<f64> {
    (0..m.state_count() as usize)
        .map(|s| {
            let b = Belief::point(m, &[s]).unwrap();
            set.iter()
                .map(|v| belief::value_of(m, &b, v.alpha).unwrap())
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect()
}

#[test]
fn unsolved_decisions_act_as_qmdp_and_the_bound_is_a_plans_value() {
    let mut m = tiger();
    let sol = solve_floor(&mut m, 2);
    assert_eq!(sol.stop_reason, StopReason::IterationLimit);
    assert_eq!(sol.steps_solved, Some(2));
    assert_eq!(sol.qmdp_decisions, H - 2);
    assert_eq!(sol.steps.len(), H as usize);

    // The exact finite-horizon MDP values, solved on their own.
    let mut mm = tiger();
    let mdp_sol = mdp::solve(
        &mut mm,
        &MdpOptions {
            horizon: Some(Some(H)),
            ..Default::default()
        },
        &Limits::default(),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(mdp_sol.stop_reason, StopReason::HorizonReached);
    let actions = m.actions.len();
    for t in 0..(H - 2) as usize {
        let set = &sol.steps[t];
        // One vector per action, no strategies.
        let mut acts: Vec<usize> = set.iter().map(|v| v.action).collect();
        acts.sort_unstable();
        assert_eq!(acts, (0..actions).collect::<Vec<_>>(), "decision {t}");
        assert!(set.iter().all(|v| v.strategy.is_none()));
        // max_a Q_k(s, a) = V_k(s), the MDP's value with k = H - t steps to go.
        let ours = envelope_at_states(&mut m, set);
        let v = mdp_sol.steps[t].0.expect("a kept MDP value");
        let exact = envelope_at_states(
            &mut mm,
            &[sperseus::vectors::Vector {
                alpha: v,
                action: 0,
                ir: vec![],
                strategy: None,
            }],
        );
        for (a, b) in ours.iter().zip(&exact) {
            assert!(
                (a - b).abs() < 1e-9,
                "decision {t}: {ours:?} vs MDP {exact:?}"
            );
        }
    }
    // The last two decisions are the point backups' sets. The lower bound is
    // the value of a plan: one action at the first 6 decisions whatever is
    // heard, then the two-step set's best plan at b0. On Tiger every action
    // keeps the uniform b0 uniform (listening changes nothing, opening resets),
    // so that plan's value is `sum_{j<6} γ^j E_b0[R_a] + γ^6 V_2(b0)`.
    let two = sperseus::vectors::initial_value(&mut m, &sol.steps[H as usize - 2]).unwrap();
    let b0 = Belief::initial(&m);
    let g = sol.discount;
    let by_hand = (0..actions)
        .map(|a| {
            let reward = m.actions[a].reward;
            let r = belief::value_of(&mut m, &b0, reward).unwrap();
            (0..6).map(|j| g.powi(j) * r).sum::<f64>() + g.powi(6) * two
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let p = sol.prefix.expect("a cut solve's prefix bound");
    assert_eq!(p.decisions, H - 2);
    assert!(p.exact);
    assert_eq!(m.actions[p.action].name, "listen");
    assert!((p.value - by_hand).abs() < 1e-9, "{} vs {by_hand}", p.value);
    assert!(p.value < two, "six listens cost something");
    // The value reported is the written policy's, exactly (its tree of
    // observations is small): the controller's rule evaluated here on its own.
    let (w, beliefs) = sol.written_value.expect("Tiger's tree is small");
    assert_eq!(w, sol.initial_value);
    assert!(beliefs > 0);
    let exact = exact_return(&mut m, &sol.steps, 0, &b0, g);
    assert!(
        (sol.initial_value - exact).abs() < 1e-9,
        "{} vs {exact}",
        sol.initial_value
    );
    let floor_value = sperseus::vectors::initial_value(&mut m, &sol.steps[0]).unwrap();
    // The floor's value at b0 is QMDP's bound; FIB per step to go is below it.
    let (u, kind) = sol.upper_bound.expect("an upper bound");
    assert_eq!(kind, perseus::UpperKind::Fib);
    assert!(u < floor_value - 1.0, "{u} vs QMDP's {floor_value}");
    assert!(sol.initial_value < u);
    let meaning = sol.initial_value_meaning(&m);
    assert!(
        meaning.contains("6 of its 8 decisions act as QMDP")
            && meaning.contains("the exact value at b0 of the policy written"),
        "{meaning}"
    );
    assert!(
        meaning.contains("a lower bound on the 8-step optimum"),
        "{meaning}"
    );

    // The file is a valid policy, and its controller takes QMDP's action.
    let f = sol.to_policy(&m, vec![]).unwrap();
    let mut ctrl = sperseus::run::Controller::new(m, &f).unwrap();
    ctrl.reset().unwrap();
    let listen = ctrl.model().action_index("listen").unwrap();
    assert_eq!(ctrl.action().unwrap().action, listen);
}

/// The exact expected discounted return from belief `b` at decision `t` of
/// the controller's rule on `steps` (the vector best at the belief, the first
/// of equals), over the whole tree of observations.
fn exact_return(
    m: &mut Model,
    steps: &[Vec<sperseus::vectors::Vector>],
    t: usize,
    b: &Belief,
    gamma: f64,
) -> f64 {
    if t == steps.len() {
        return 0.0;
    }
    let set = &steps[t];
    let mut best = (0, f64::NEG_INFINITY);
    for (k, v) in set.iter().enumerate() {
        let x = belief::value_of(m, b, v.alpha).unwrap();
        if x > best.1 {
            best = (k, x);
        }
    }
    let a = set[best.0].action;
    let reward = m.actions[a].reward;
    let mut total = belief::value_of(m, b, reward).unwrap();
    let sizes: Vec<usize> = m.obs_vars.iter().map(|o| o.values.len()).collect();
    assert_eq!(sizes.len(), 1, "one observation variable");
    for o in 0..sizes[0] {
        let p = belief::observation_probability(m, b, a, &[o]).unwrap();
        if p > 0.0 {
            let next = belief::update(m, b, a, &[o]).unwrap();
            total += gamma * p * exact_return(m, steps, t + 1, &next, gamma);
        }
    }
    total
}

#[test]
fn a_cut_solve_completed_by_plans_reports_the_written_policys_value() {
    let mut mf = tiger();
    let floor = solve_floor(&mut mf, 2);
    let mut m = tiger();
    let sol = solve_with(&mut m, 2, (true, true));
    assert_eq!(sol.stop_reason, StopReason::IterationLimit);
    let c = sol.completion.expect("a completion");
    assert!(c.written, "{c:?}");
    assert_eq!((c.solved, c.decisions), (2, H - 2));
    assert_eq!(sol.qmdp_decisions, 0);
    assert_eq!(sol.prefix, None);
    assert_eq!(c.certified, Some(sol.initial_value));
    // Every step's strategies index the next step's set.
    for t in 0..H as usize - 1 {
        let next = sol.steps[t + 1].len() as f64;
        for v in &sol.steps[t] {
            let s = v.strategy.expect("a plan's strategy");
            for k in m.mgr.leaf_values(s).unwrap() {
                assert!(k >= 0.0 && k < next, "decision {t}: leaf {k} of {next}");
            }
        }
    }
    // The value reported is a lower bound on what the written policy gains
    // (the controller's rule, evaluated exactly), and far above the floor
    // solve's open-loop-prefix bound.
    let b0 = Belief::initial(&m);
    let exact = exact_return(&mut m, &sol.steps, 0, &b0, sol.discount);
    assert!(
        sol.initial_value <= exact + 1e-9,
        "reported {} > exact {exact}",
        sol.initial_value
    );
    let prefix = floor.prefix.expect("the floor solve's prefix bound").value;
    assert!(
        sol.initial_value > prefix + 1.0,
        "{} vs the prefix bound {prefix}",
        sol.initial_value
    );
    // The completion's plans bound the written policy: no exact value.
    assert_eq!(sol.written_value, None);
    let meaning = sol.initial_value_meaning(&m);
    assert!(
        meaning.contains("on the value of the policy written"),
        "{meaning}"
    );
    // The file loads and its controller acts.
    let f = sol.to_policy(&m, vec![]).unwrap();
    let mut ctrl = sperseus::run::Controller::new(m, &f).unwrap();
    ctrl.reset().unwrap();
    ctrl.action().unwrap();
}

#[test]
fn a_complete_solve_has_no_floor_decisions() {
    let mut m = tiger();
    let sol = solve_steps(&mut m, 1000);
    assert_eq!(sol.stop_reason, StopReason::HorizonReached);
    assert_eq!(sol.qmdp_decisions, 0);
    assert_eq!(sol.prefix, None);
    // QMDP at its first decisions was tried against its own plans, which
    // were kept: the reported value bounds the written policy's.
    let sel = sol.selection.clone().expect("a complete solve's selection");
    assert_eq!(sel.tried[0].fill, perseus::Fill::Switch(H));
    assert!(sel.tried.len() >= 2, "{sel:?}");
    assert_eq!(sel.chosen, perseus::Fill::Switch(H));
    let meaning = sol.initial_value_meaning(&m);
    assert!(
        meaning.contains("on the value of the policy written"),
        "{meaning}"
    );
    let b0 = Belief::initial(&m);
    let exact = exact_return(&mut m, &sol.steps, 0, &b0, sol.discount);
    assert!(
        sol.initial_value <= exact + 1e-9,
        "{} vs {exact}",
        sol.initial_value
    );
}

#[test]
fn a_complete_solve_at_too_few_points_acts_as_qmdp_where_that_is_clearly_better() {
    // One belief point (b0): one plan per step to go, which acts badly.
    let solve = |m: &mut Model, select_fill: bool| {
        let opts = PerseusOptions {
            horizon: Some(Some(H)),
            beliefs: 1,
            select_fill,
            ..Default::default()
        };
        perseus::solve(m, &opts, &Limits::default(), &mut |_| {}, &mut |_, _| {}).unwrap()
    };
    let mut mp = tiger();
    let plans = solve(&mut mp, false);
    assert!(plans.selection.is_none());
    let b0 = Belief::initial(&mp);
    let plans_value = exact_return(&mut mp, &plans.steps, 0, &b0, plans.discount);
    let mut m = tiger();
    let sol = solve(&mut m, true);
    assert_eq!(sol.steps_solved, Some(H));
    assert!(plans.written_value.is_none(), "the plans' value is V(b0)");
    let sel = sol.selection.clone().expect("a selection");
    let c = sel.challenge.expect("a challenge");
    assert!(c.difference > 2.0 * c.standard_error, "{c:?}");
    assert!(c.fresh.expect("fresh episodes").0 > 0.0, "{c:?}");
    assert_eq!(sel.chosen, c.fill);
    let perseus::Fill::Switch(k) = sel.chosen else {
        panic!("{sel:?}")
    };
    assert!(k < H);
    assert_eq!(sol.qmdp_decisions, H - k);
    // The written policy is worth more than the plans, exactly; the fresh
    // estimate is within four standard errors of its value.
    let b0 = Belief::initial(&m);
    let exact = exact_return(&mut m, &sol.steps, 0, &b0, sol.discount);
    assert!(
        exact > plans_value + 1.0,
        "{exact} vs the plans' {plans_value}"
    );
    let e = sel.estimate;
    assert!(e.fresh);
    assert!(
        (e.mean - exact).abs() < 4.0 * e.standard_error,
        "estimate {e:?} vs exact {exact}"
    );
    lower_bound_holds(&sel, exact);
    // The value reported is that exact value (not the plans' V(b0)).
    assert_eq!(sol.written_value.map(|w| w.0), Some(sol.initial_value));
    assert!(
        (sol.initial_value - exact).abs() < 1e-9,
        "{} vs {exact}",
        sol.initial_value
    );
    let meaning = sol.initial_value_meaning(&m);
    assert!(
        meaning.contains("the exact value at b0 of the policy written"),
        "{meaning}"
    );
    // The file loads, and `simulate` with the estimate's seed runs the same
    // episodes.
    let f = sol.to_policy(&m, vec![]).unwrap();
    let mut ctrl = sperseus::run::Controller::new(m, &f).unwrap();
    let opts = sperseus::run::simulate::SimOptions {
        episodes: e.episodes as u64,
        steps: H as u64,
        seed: e.seed,
    };
    let res = sperseus::run::simulate::simulate(&mut ctrl, &opts, None).unwrap();
    assert_eq!(res.mean_discounted(), e.mean);
}

#[test]
fn a_cut_solve_estimates_the_written_policys_value() {
    let mut m = tiger();
    let sol = solve_steps(&mut m, 2);
    let sel = sol.selection.clone().expect("a cut solve's selection");
    // QMDP's vectors everywhere (the baseline) first, then past the steps
    // solved only, then the two solved sets reused, on the same episodes.
    let fills: Vec<perseus::Fill> = sel.tried.iter().map(|t| t.fill).collect();
    assert_eq!(
        fills,
        vec![
            perseus::Fill::Switch(0),
            perseus::Fill::Floor,
            perseus::Fill::Reuse(2),
            perseus::Fill::Reuse(1)
        ]
    );
    // The baseline is written unless the fill of the highest mean beats it
    // by two standard errors of the paired difference, then again on fresh
    // episodes.
    let best = sel
        .tried
        .iter()
        .fold(f64::NEG_INFINITY, |b, t| b.max(t.mean));
    let first_best = sel.tried.iter().find(|t| t.mean == best).unwrap();
    match sel.challenge {
        None => {
            assert_eq!(first_best.fill, perseus::Fill::Switch(0));
            assert_eq!(sel.chosen, perseus::Fill::Switch(0));
        }
        Some(c) => {
            assert_eq!(c.fill, first_best.fill);
            assert!((c.difference - (first_best.mean - sel.tried[0].mean)).abs() < 1e-9);
            let passed =
                c.difference > 2.0 * c.standard_error && c.fresh.is_some_and(|f| f.0 > 0.0);
            let expected = if passed {
                c.fill
            } else {
                perseus::Fill::Switch(0)
            };
            assert_eq!(sel.chosen, expected, "{c:?}");
        }
    }
    // Fresh episodes estimate the written policy's value: within four
    // standard errors of the controller's rule evaluated exactly (4.7254).
    let e = sel.estimate;
    assert!(e.episodes >= 1000 && e.standard_error > 0.0, "{e:?}");
    let b0 = Belief::initial(&m);
    let exact = exact_return(&mut m, &sol.steps, 0, &b0, sol.discount);
    assert!(
        (e.mean - exact).abs() < 4.0 * e.standard_error,
        "estimate {e:?} vs exact {exact}"
    );
    lower_bound_holds(&sel, exact);
    // The reported value is the written policy's, exactly (far above the
    // prefix bound).
    assert_eq!(sol.written_value.map(|w| w.0), Some(sol.initial_value));
    assert!((sol.initial_value - exact).abs() < 1e-9, "{sol:?}");
    assert!(sol.initial_value > sol.prefix.expect("a prefix bound").value);
    let meaning = sol.initial_value_meaning(&m);
    assert!(
        meaning.contains("the exact value at b0 of the policy written"),
        "{meaning}"
    );
    // The same seed gives the same selection.
    let mut m2 = tiger();
    assert_eq!(solve_steps(&mut m2, 2).selection, Some(sel));
}

/// The selection's 95% lower confidence bound on the written policy's value
/// rests on the compared episodes of every fill tried, is at most the
/// policy's `exact` value, and is informative: above the least return
/// possible, within ten standard errors (of the estimate) of that value.
fn lower_bound_holds(sel: &perseus::Selection, exact: f64) {
    let b = sel.estimate.lower_bound;
    assert_eq!((b.episodes, b.fills), (sel.episodes, sel.tried.len()));
    assert_eq!(b.confidence, perseus::CONFIDENCE);
    assert!(b.value <= exact, "{b:?} vs exact {exact}");
    assert!(
        b.returns_within.0 < -100.0 && b.returns_within.1 >= 10.0,
        "{b:?}"
    );
    assert!(
        b.value > exact - 10.0 * sel.estimate.standard_error.max(0.1),
        "{b:?} vs exact {exact}, {:?}",
        sel.estimate
    );
}

/// Past its budget of beliefs the written policy's tree is not expanded: a
/// cut solve at horizon 20 (2^19 observation paths) keeps the estimate.
#[test]
fn a_tree_too_large_keeps_the_estimate() {
    let mut m = tiger();
    let opts = PerseusOptions {
        horizon: Some(Some(20)),
        iterations: 2,
        ..Default::default()
    };
    let sol = common::solve_quietly(&mut m, &opts).unwrap();
    assert_eq!(sol.steps_solved, Some(2));
    assert_eq!(sol.written_value, None);
    assert_eq!(sol.initial_value, sol.prefix.expect("a prefix bound").value);
    let meaning = sol.initial_value_meaning(&m);
    assert!(meaning.contains("estimate it at"), "{meaning}");
    assert!(
        meaning.contains("with 95% confidence it is at least"),
        "{meaning}"
    );
}
