//! `solve --reachable`: the reachable layers against a breadth-first search of
//! the explicit state space, and solves restricted to them against full solves
//! (the same value and policy on every state each decision can meet).

mod common;

use std::path::Path;

use sperseus::solve::mdp::{solve, MdpOptions, MdpSolution};
use sperseus::solve::reach::Reachable;
use sperseus::solve::Limits;
use sperseus::Model;

fn load(path: &Path) -> Model {
    Model::load(path).unwrap_or_else(|d| panic!("{}: {}", path.display(), d.render()))
}

/// Every state (values of the current variables, in declaration order).
fn states(model: &Model) -> Vec<Vec<usize>> {
    let sizes: Vec<usize> = model.state_vars.iter().map(|s| s.values.len()).collect();
    common::assignments(&sizes)
}

/// A full assignment of the manager's variables: `state` on the current
/// variables, `next` on the next-state ones.
fn full(model: &Model, state: &[usize], next: &[usize]) -> Vec<usize> {
    let mut a = vec![0; model.mgr.var_count()];
    for (i, sv) in model.state_vars.iter().enumerate() {
        a[sv.var.index()] = state[i];
        a[sv.next.index()] = next[i];
    }
    a
}

/// The successors of `state` under every action, from the CPTs evaluated
/// one variable at a time (the models here have no synchronic arcs).
fn successors(model: &Model, state: &[usize]) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    for action in &model.actions {
        let mut options: Vec<Vec<usize>> = Vec::new();
        for (i, sv) in model.state_vars.iter().enumerate() {
            let mut next = vec![0; state.len()];
            let ok: Vec<usize> = (0..sv.values.len())
                .filter(|&x| {
                    next[i] = x;
                    let p = model.mgr.eval(action.cpts[i], &full(model, state, &next));
                    p.unwrap() > 0.0
                })
                .collect();
            options.push(ok);
        }
        let mut all = vec![vec![]];
        for ok in &options {
            all = all
                .into_iter()
                .flat_map(|a: Vec<usize>| {
                    ok.iter().map(move |&x| {
                        let mut b = a.clone();
                        b.push(x);
                        b
                    })
                })
                .collect();
        }
        out.extend(all);
    }
    out
}

/// Layer `t` of `r` holds exactly the states a breadth-first search from the
/// initial states reaches within `t` steps; the last layer is closed.
fn check_layers(model: &mut Model, r: &Reachable) {
    let all = states(model);
    let zeros = vec![0; model.state_vars.len()];
    let mut reached: Vec<bool> = all
        .iter()
        .map(|s| model.mgr.eval(model.init, &full(model, s, &zeros)).unwrap() > 0.0)
        .collect();
    let index = |s: &[usize]| all.iter().position(|x| x == s).expect("a state");
    for (t, &layer) in r.layers.iter().enumerate() {
        for (s, &want) in all.iter().zip(&reached) {
            let got = model.mgr.eval(layer, &full(model, s, &zeros)).unwrap();
            assert_eq!(
                got,
                f64::from(u8::from(want)),
                "{}: layer {t} at {s:?}",
                model.file
            );
        }
        let mut next = reached.clone();
        for (k, s) in all.iter().enumerate() {
            if reached[k] {
                for x in successors(model, s) {
                    next[index(&x)] = true;
                }
            }
        }
        if t + 1 == r.layers.len() {
            assert_eq!(next == reached, r.closed, "{}: closed", model.file);
        }
        reached = next;
    }
    let count = reached.iter().filter(|&&b| b).count();
    if r.closed {
        assert_eq!(r.states, count as f64, "{}", model.file);
    }
}

#[test]
fn layers_match_a_breadth_first_search() {
    let mut models = vec![load(&common::project_model("courier.spudd"))];
    if let Some(corpus) = common::corpus() {
        for rel in [
            "ippc2011/mdp/navigation_inst_mdp__1.spudd",
            "ippc2011/mdp/crossing_traffic_inst_mdp__1.spudd",
            "ippc2011/mdp/game_of_life_inst_mdp__1.spudd",
            "ippc2011/mdp/elevators_inst_mdp__1.spudd",
        ] {
            models.push(load(&corpus.join(rel)));
        }
    }
    for mut model in models {
        assert!(!model.has_synchronic_arcs().unwrap(), "{}", model.file);
        let r = Reachable::compute(&mut model, None, None).unwrap();
        assert!(r.closed);
        println!(
            "{}: {} reachable of {} states, closed after {} steps",
            model.file,
            r.states,
            model.state_count(),
            r.layers.len() - 1
        );
        check_layers(&mut model, &r);
        // Fewer layers than asked for when closed earlier; exactly as many otherwise.
        let short = Reachable::compute(&mut model, Some(2), None).unwrap();
        assert_eq!(short.layers.len(), 3.min(r.layers.len()), "{}", model.file);
        check_layers(&mut model, &short);
    }
}

fn run(model: &mut Model, opts: &MdpOptions) -> MdpSolution {
    solve(model, opts, &Limits::default(), &mut |_| {}).unwrap()
}

/// With `reachable`, every step's value and policy equal the full solve's on
/// the states its decision can meet, and the diagrams are no larger.
fn check_restricted(model: &mut Model, base: MdpOptions) {
    let full_sol = run(model, &base);
    // As tables: the next solve collects garbage.
    let cur = model.current_vars();
    let full_steps: Vec<(Vec<f64>, Vec<f64>, usize)> = full_sol
        .steps
        .iter()
        .map(|&(v, p)| {
            let v = v.unwrap();
            let m = &mut model.mgr;
            let n = m.node_count(v).unwrap();
            (
                m.to_dense(v, &cur).unwrap(),
                m.to_dense(p, &cur).unwrap(),
                n,
            )
        })
        .collect();
    let opts = MdpOptions {
        reachable: true,
        ..base.clone()
    };
    let sol = run(model, &opts);
    let r = Reachable::compute(model, None, None).unwrap();
    let (care, n) = sol.reachable.expect("reachable states");
    assert_eq!(n, r.states);
    assert_eq!(
        care,
        r.layer(if sol.horizon.is_some() { 0 } else { usize::MAX })
    );
    assert_eq!(sol.steps.len(), full_sol.steps.len());
    let zeros = vec![0; model.state_vars.len()];
    let (mut nodes, mut full_nodes, mut checked) = (0, 0, 0);
    for (t, (&(v, p), (fv, fp, fn_))) in sol.steps.iter().zip(&full_steps).enumerate() {
        let v = v.unwrap();
        nodes += model.mgr.node_count(v).unwrap();
        full_nodes += fn_;
        let layer = if sol.horizon.is_some() {
            r.layer(t)
        } else {
            r.layer(usize::MAX)
        };
        for (k, s) in states(model).into_iter().enumerate() {
            let a = full(model, &s, &zeros);
            if model.mgr.eval(layer, &a).unwrap() == 0.0 {
                continue;
            }
            checked += 1;
            let (x, y) = (model.mgr.eval(v, &a).unwrap(), fv[k]);
            let tol = if sol.horizon.is_some() {
                1e-9 * x.abs().max(y.abs()).max(1.0)
            } else {
                // Converged on fewer states, so possibly a sweep apart.
                full_sol.error_bound.unwrap() + sol.error_bound.unwrap()
            };
            assert!(
                (x - y).abs() <= tol,
                "{}: step {t} at {s:?}: {x} vs {y}",
                model.file
            );
            if sol.horizon.is_some() {
                assert_eq!(
                    model.mgr.eval(p, &a).unwrap(),
                    fp[k],
                    "{}: policy of step {t} at {s:?}",
                    model.file
                );
            }
        }
    }
    println!(
        "{}: value nodes {nodes} (all states: {full_nodes}), {checked} state-steps checked",
        model.file
    );
    assert!(nodes <= full_nodes, "{}", model.file);
    assert!(checked > 0);
}

#[test]
fn restricted_solves_match_full_solves_where_it_matters() {
    let mut courier = load(&common::project_model("courier.spudd"));
    check_restricted(&mut courier, MdpOptions::default());
    // Infinite horizon, discounted: every reachable state.
    check_restricted(
        &mut courier,
        MdpOptions {
            discount: Some(0.9),
            horizon: Some(None),
            ..MdpOptions::default()
        },
    );
    let Some(corpus) = common::corpus() else {
        return;
    };
    for rel in [
        "ippc2011/mdp/navigation_inst_mdp__1.spudd",
        "ippc2011/mdp/crossing_traffic_inst_mdp__1.spudd",
        // Dense backups (auto), whose kept tables the simplification replaces.
        "ippc2011/mdp/elevators_inst_mdp__1.spudd",
    ] {
        let mut model = load(&corpus.join(rel));
        check_restricted(&mut model, MdpOptions::default());
    }
    let mut model = load(&corpus.join("ippc2011/mdp/navigation_inst_mdp__1.spudd"));
    check_restricted(
        &mut model,
        MdpOptions {
            threads: 2,
            ..MdpOptions::default()
        },
    );
}

/// When the reachable states do not fit under the node limit, the solve goes
/// on for all states (and stops at the limit with a policy), without error.
#[test]
fn reachability_past_the_node_limit_falls_back() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/recon_inst_mdp__1.spudd"));
    let own = model.mgr.stats().nodes + model.mgr.stats().leaves;
    model.mgr.set_node_limit(Some(own + 20_000));
    let opts = MdpOptions {
        reachable: true,
        ..MdpOptions::default()
    };
    let mut notes = Vec::new();
    let sol = solve(&mut model, &opts, &Limits::default(), &mut |e| {
        notes.push(e.note.clone())
    })
    .unwrap();
    assert!(sol.reachable.is_none());
    assert!(
        notes[0].contains("reachable states not computed"),
        "{notes:?}"
    );
    assert_eq!(sol.steps.len(), 40);
    println!("{:?} after {} backups", sol.stop_reason, sol.iterations);
}

/// A construction budget stops the layers with `BuildLimit`, the same way on
/// every run, and is lifted afterwards (recon_1's layers take 2.5 million
/// constructions; the limit is checked every few thousand).
#[test]
fn reachability_within_a_budget() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/recon_inst_mdp__1.spudd"));
    let r = Reachable::compute(&mut model, None, Some(100_000));
    assert!(matches!(r, Err(add::AddError::BuildLimit { .. })), "{r:?}");
    let r = Reachable::compute(&mut model, None, Some(10_000_000)).unwrap();
    assert_eq!(r.states, 468_512.0);
    // No limit left behind: a long computation builds freely.
    let r = Reachable::compute(&mut model, None, None).unwrap();
    assert_eq!(r.states, 468_512.0);
}
