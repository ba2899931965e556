//! The MDP solver against the reference figures of ../shared/models/MANIFEST.md:
//! - IPPC-2011 MDP instances (discount 1, horizon 40): the optimal expected 40-step
//!   total from the initial state, to 1e-6, with a 40-step non-stationary policy;
//! - SPUDD 3.6.2 examples (infinite horizon, SPUDD semantics): iteration counts and
//!   value ranges or means;
//! - APRICODD approximation (`max_error`): a smaller value diagram whose distance to
//!   the exact one is within the reported error bound.
//!
//! Per-solve times are printed (`cargo test --release --test mdp_reference -- --nocapture`).

mod common;

use std::path::Path;
use std::time::Instant;

use sperseus::solve::mdp::{solve, MdpOptions, MdpSolution};
use sperseus::solve::{Limits, StopReason};
use sperseus::Model;

fn load(path: &Path) -> Model {
    Model::load(path).unwrap_or_else(|d| panic!("{}: {}", path.display(), d.render()))
}

fn run(model: &mut Model, opts: &MdpOptions, what: &str) -> MdpSolution {
    let t = Instant::now();
    let sol = solve(model, opts, &Limits::default(), &mut |_| {}).unwrap();
    println!(
        "{what}: {} iterations, {:?}, {:.3}s",
        sol.iterations,
        sol.stop_reason,
        t.elapsed().as_secs_f64()
    );
    sol
}

/// `E_init[V]` for the first decision step.
fn initial_value(model: &mut Model, sol: &MdpSolution) -> f64 {
    let v = sol.steps[0].0.unwrap();
    let cur = model.current_vars();
    let e = model.mgr.mul_sum_out(model.init, v, &cur).unwrap();
    model.mgr.constant_value(e).unwrap().expect("a constant")
}

fn mean_value(model: &mut Model, v: add::Add) -> f64 {
    let cur = model.current_vars();
    let total = model.mgr.sum_out(v, &cur).unwrap();
    model
        .mgr
        .constant_value(total)
        .unwrap()
        .expect("a constant")
        / model.state_count() as f64
}

// ---------------------------------------------------------------------------------
// IPPC-2011, horizon 40.

fn ippc(name: &str, expected: f64) {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let path = corpus.join(format!("ippc2011/mdp/{name}.spudd"));
    let mut model = load(&path);
    assert_eq!(model.discount, 1.0, "{name}: discount");
    assert_eq!(model.horizon, Some(40), "{name}: horizon");
    let sol = run(&mut model, &MdpOptions::default(), name);
    assert_eq!(sol.stop_reason, StopReason::HorizonReached, "{name}");
    assert!(sol.converged());
    assert_eq!(sol.steps.len(), 40, "{name}: one step per decision");
    assert_eq!(sol.iterations, 40, "{name}: backups");
    assert_eq!(sol.horizon, Some(40));
    assert_eq!(sol.discount, 1.0);
    let got = initial_value(&mut model, &sol);
    assert!(
        (got - expected).abs() <= 1e-6,
        "{name}: E_init[V_40] = {got}, MANIFEST says {expected}"
    );
    // The policy is non-stationary: the last decision (1 step to go) is the greedy
    // one-step policy, whose value is max_a R_a; the first step's value is larger in
    // magnitude (40 steps of reward).
    let last = sol.steps[39].0.unwrap();
    let last_init = {
        let cur = model.current_vars();
        let e = model.mgr.mul_sum_out(model.init, last, &cur).unwrap();
        model.mgr.constant_value(e).unwrap().unwrap()
    };
    assert!(
        last_init.abs() < got.abs(),
        "{name}: one-step value {last_init} vs 40-step {got}"
    );
    // Every policy leaf is an action index.
    for &(_, p) in &sol.steps {
        for a in model.mgr.leaf_values(p).unwrap() {
            assert!(a >= 0.0 && a.fract() == 0.0 && (a as usize) < model.actions.len());
        }
    }
}

#[test]
fn ippc_sysadmin_1() {
    ippc("sysadmin_inst_mdp__1", 342.680464);
}

#[test]
fn ippc_sysadmin_2() {
    ippc("sysadmin_inst_mdp__2", 312.829273);
}

#[test]
fn ippc_game_of_life_1() {
    ippc("game_of_life_inst_mdp__1", 209.434904);
}

#[test]
fn ippc_game_of_life_2() {
    ippc("game_of_life_inst_mdp__2", 133.882242);
}

#[test]
fn ippc_game_of_life_3() {
    ippc("game_of_life_inst_mdp__3", 149.478224);
}

#[test]
fn ippc_navigation_1() {
    ippc("navigation_inst_mdp__1", -9.566935);
}

#[test]
fn ippc_navigation_2() {
    ippc("navigation_inst_mdp__2", -11.080679);
}

#[test]
fn ippc_skill_teaching_1() {
    ippc("skill_teaching_inst_mdp__1", 66.264688);
}

#[test]
fn ippc_skill_teaching_2() {
    ippc("skill_teaching_inst_mdp__2", 77.926534);
}

#[test]
fn ippc_elevators_1() {
    ippc("elevators_inst_mdp__1", -44.054137);
}

#[test]
fn ippc_crossing_traffic_1() {
    ippc("crossing_traffic_inst_mdp__1", -4.428571);
}

#[test]
fn ippc_crossing_traffic_2() {
    ippc("crossing_traffic_inst_mdp__2", -5.500000);
}

// ---------------------------------------------------------------------------------
// SPUDD 3.6.2 examples, infinite horizon.

enum Expect {
    Mean(f64),
    Range(f64, f64),
}

fn spudd(rel: &str, iterations: u64, expect: Expect, tol: f64) {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join(rel));
    assert!(model.horizon.is_none(), "{rel}: infinite horizon");
    let sol = run(&mut model, &MdpOptions::default(), rel);
    assert_eq!(sol.stop_reason, StopReason::Converged, "{rel}");
    assert_eq!(sol.iterations, iterations, "{rel}: iterations");
    assert_eq!(sol.steps.len(), 1, "{rel}: stationary policy");
    assert!(sol.bellman_error <= sol.tolerance, "{rel}: final change");
    let bound = sol.error_bound.expect("an error bound when gamma < 1");
    assert!(bound.is_finite() && bound >= 0.0);
    let v = sol.steps[0].0.unwrap();
    match expect {
        Expect::Mean(m) => {
            let got = mean_value(&mut model, v);
            assert!(
                (got - m).abs() <= tol,
                "{rel}: mean of V = {got}, MANIFEST says {m}"
            );
        }
        Expect::Range(lo, hi) => {
            let (glo, ghi) = (
                model.mgr.leaf_min(v).unwrap(),
                model.mgr.leaf_max(v).unwrap(),
            );
            assert!(
                (glo - lo).abs() <= tol && (ghi - hi).abs() <= tol,
                "{rel}: V in [{glo}, {ghi}], MANIFEST says [{lo}, {hi}]"
            );
        }
    }
}

#[test]
fn spudd_factory() {
    spudd(
        "spudd/mv/factory/factory.dat",
        45,
        Expect::Mean(30.7791),
        1e-4,
    );
}

#[test]
fn spudd_factory0() {
    spudd(
        "spudd/mv/factory/factory0.dat",
        45,
        Expect::Mean(27.8996),
        1e-4,
    );
}

#[test]
fn spudd_factory1() {
    spudd(
        "spudd/mv/factory/factory1.dat",
        45,
        Expect::Mean(24.3270),
        1e-4,
    );
}

#[test]
fn spudd_tiny_factory() {
    spudd(
        "spudd/mv/factory/tiny-factory.dat",
        45,
        Expect::Range(0.0, 99.21448),
        1e-5,
    );
}

#[test]
fn spudd_elev1() {
    spudd(
        "spudd/mv/elev/elev1.dat",
        45,
        Expect::Range(3.95618, 9.92145),
        1e-5,
    );
}

#[test]
fn spudd_coffee2_cost() {
    spudd(
        "spudd/mv/coffee/coffee2.cost.dat",
        20,
        Expect::Range(-0.57119, 7.28474),
        1e-5,
    );
}

#[test]
fn spudd_coffee3_cost() {
    spudd(
        "spudd/mv/coffee/coffee3.cost.dat",
        38,
        Expect::Range(-0.57568, 13.26747),
        1e-5,
    );
}

#[test]
fn spudd_coffee4_cost() {
    spudd(
        "spudd/mv/coffee/coffee4.cost.dat",
        53,
        Expect::Range(-0.57568, 29.60508),
        1e-5,
    );
}

// ---------------------------------------------------------------------------------
// APRICODD: --max-error.

/// `max |f - g|` over all states.
fn sup_distance(model: &mut Model, f: add::Add, g: add::Add) -> f64 {
    let d = model.mgr.minus(f, g).unwrap();
    let lo = model.mgr.leaf_min(d).unwrap();
    let hi = model.mgr.leaf_max(d).unwrap();
    lo.abs().max(hi.abs())
}

/// Solves factory.dat exactly and with `max_error`, and checks the approximate
/// value: fewer nodes, and within its reported error bound of the exact value at
/// every state. The approximate solve runs under an iteration limit (five times the
/// exact solve's 45 iterations) so that a solve that cannot converge fails instead
/// of hanging; returns the approximate solve's stop reason.
fn max_error_case(max_error: f64) -> StopReason {
    let Some(corpus) = common::corpus() else {
        return StopReason::Converged;
    };
    let mut model = load(&corpus.join("spudd/mv/factory/factory.dat"));
    let exact = run(&mut model, &MdpOptions::default(), "factory exact");
    assert_eq!(exact.stop_reason, StopReason::Converged);
    // The next solve collects garbage (which invalidates `exact`'s handles): keep
    // the exact value as a table and re-import it afterwards.
    let exact_table = model.mgr.export(&[exact.steps[0].0.unwrap()]).unwrap();
    let limits = Limits {
        max_iterations: Some(225),
        ..Limits::default()
    };
    let t = Instant::now();
    let approx = solve(
        &mut model,
        &MdpOptions {
            max_error: Some(max_error),
            ..MdpOptions::default()
        },
        &limits,
        &mut |_| {},
    )
    .unwrap();
    println!(
        "factory max_error {max_error}: {} iterations, {:?}, last change {}, {:.3}s",
        approx.iterations,
        approx.stop_reason,
        approx.bellman_error,
        t.elapsed().as_secs_f64()
    );
    let ve = model.mgr.import(&exact_table).unwrap()[0];
    let va = approx.steps[0].0.unwrap();
    let ne = model.mgr.node_count(ve).unwrap();
    let na = model.mgr.node_count(va).unwrap();
    println!("value nodes: exact {ne}, approximate {na}");
    assert!(na < ne, "approximate value {na} nodes, exact {ne}");
    let bound = approx.error_bound.expect("a bound with max_error");
    let exact_bound = exact.error_bound.expect("a bound");
    assert!(
        bound > exact_bound,
        "approximation must widen the bound: {bound} vs exact {exact_bound}"
    );
    let d = sup_distance(&mut model, ve, va);
    println!("sup |V_exact - V_approx| = {d}, reported bound {bound}");
    assert!(d > 0.0, "the approximation changed nothing");
    assert!(
        d <= bound,
        "sup |V_exact - V_approx| = {d} > reported error bound {bound}"
    );
    approx.stop_reason
}

/// The brief's case: `max_error` 0.5 (larger than the file's tolerance 0.1).
#[test]
fn max_error_half() {
    max_error_case(0.5);
}

/// Regression: with `max_error` 0.5 > tolerance 0.1 the sup-norm change on
/// factory.dat oscillates around 1-2; the solver must still stop (APRICODD's
/// threshold 2 delta / (1 - gamma)) rather than run forever.
#[test]
fn max_error_half_converges() {
    assert_eq!(max_error_case(0.5), StopReason::Converged);
}

/// `max_error` below the tolerance: converges.
#[test]
fn max_error_small() {
    assert_eq!(max_error_case(0.05), StopReason::Converged);
}

/// Merging inside backups (`merge_inside`) on IPPC sysadmin_1 (no synchronic
/// arcs, horizon 40): the value with 40 steps to go is within the reported bound
/// of the exact one at every state, the merges inside count in that bound (it is
/// wider than with the final merges alone), and a model with synchronic arcs is
/// refused.
#[test]
fn merge_inside_backups_stays_within_its_bound() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/sysadmin_inst_mdp__1.spudd"));
    assert!(!model.has_synchronic_arcs().unwrap());
    let exact = run(&mut model, &MdpOptions::default(), "sysadmin_1 exact");
    let exact_table = model.mgr.export(&[exact.steps[0].0.unwrap()]).unwrap();
    let opts = |inside| MdpOptions {
        max_error: Some(0.5),
        merge_inside: inside,
        ..MdpOptions::default()
    };
    let outside = run(&mut model, &opts(false), "sysadmin_1 merged after backups");
    let outside_bound = outside.error_bound.expect("a bound");
    let approx = run(&mut model, &opts(true), "sysadmin_1 merged inside backups");
    let bound = approx.error_bound.expect("a bound");
    assert!(
        bound > outside_bound,
        "merges inside must widen the bound: {bound} vs {outside_bound}"
    );
    let ve = model.mgr.import(&exact_table).unwrap()[0];
    let d = sup_distance(&mut model, ve, approx.steps[0].0.unwrap());
    println!("sup |V_exact - V_approx| = {d}, reported bound {bound} (merges after backups only: {outside_bound})");
    assert!(d > 0.0, "the approximation changed nothing");
    assert!(d <= bound, "sup |V_exact - V_approx| = {d} > bound {bound}");

    // A CPT of y' that mentions x': refused with a clear message.
    let mut sync = Model::from_bytes("sync.spudd", SYNCHRONIC.as_bytes()).unwrap();
    assert!(sync.has_synchronic_arcs().unwrap());
    let e = solve(&mut sync, &opts(true), &Limits::default(), &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("synchronic"), "{e}");
    let plain = solve(&mut sync, &opts(false), &Limits::default(), &mut |_| {});
    assert!(
        plain.is_ok(),
        "merging after backups only works with synchronic arcs"
    );
}

/// Two variables; y' depends on x' (a synchronic arc).
const SYNCHRONIC: &str = "
(variables (x a b) (y a b))
action go
  x (x (a (0.8 0.2)) (b (0.3 0.7)))
  y (x' (a (0.9 0.1)) (b (0.2 0.8)))
endaction
reward (y (a (1.0)) (b (0.0)))
discount 0.9
tolerance 0.01
";

// ---------------------------------------------------------------------------------
// Threads.

/// Every step's value and policy of `sol`, as one table (node numbering is
/// canonical: children first, in export order).
fn steps_table(model: &Model, sol: &MdpSolution) -> add::AddTable {
    let roots: Vec<add::Add> = sol
        .steps
        .iter()
        .flat_map(|&(v, p)| [v.expect("every value kept"), p])
        .collect();
    model.mgr.export(&roots).unwrap()
}

/// Backups on worker threads (each with its own copy of the model's diagrams)
/// give the same values, policies, iteration counts and error bounds as on one
/// thread: finite horizon (with merges inside backups, so the merges' errors
/// come back from the workers too), infinite horizon, and more threads than a
/// range of one action each would need.
#[test]
fn threads_give_the_same_solution() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let cases: [(&str, MdpOptions); 3] = [
        (
            "ippc2011/mdp/sysadmin_inst_mdp__1.spudd",
            MdpOptions::default(),
        ),
        (
            "ippc2011/mdp/sysadmin_inst_mdp__1.spudd",
            MdpOptions {
                max_error: Some(0.5),
                merge_inside: true,
                ..MdpOptions::default()
            },
        ),
        ("spudd/mv/coffee/coffee3.cost.dat", MdpOptions::default()),
    ];
    for (rel, opts) in cases {
        let mut model = load(&corpus.join(rel));
        let one = run(&mut model, &opts, &format!("{rel} 1 thread"));
        let reference = steps_table(&model, &one);
        for threads in [2, 3, 64] {
            let o = MdpOptions {
                threads,
                ..opts.clone()
            };
            let many = run(&mut model, &o, &format!("{rel} {threads} threads"));
            assert_eq!(many.iterations, one.iterations, "{rel} {threads} threads");
            assert_eq!(many.stop_reason, one.stop_reason, "{rel} {threads} threads");
            assert_eq!(many.error_bound, one.error_bound, "{rel} {threads} threads");
            assert_eq!(
                many.bellman_error, one.bellman_error,
                "{rel} {threads} threads"
            );
            assert!(
                steps_table(&model, &many) == reference,
                "{rel}: {threads} threads give other diagrams"
            );
        }
    }
}

/// A time limit stops a solve on threads cleanly: the workers are told through
/// their own managers, and the steps done so far make a policy.
#[test]
fn threads_stop_at_the_time_limit() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/recon_inst_mdp__1.spudd"));
    let opts = MdpOptions {
        threads: 2,
        ..MdpOptions::default()
    };
    let limits = Limits {
        time_limit: Some(std::time::Duration::from_millis(1500)),
        ..Limits::default()
    };
    let t = Instant::now();
    let sol = solve(&mut model, &opts, &limits, &mut |_| {}).unwrap();
    let took = t.elapsed().as_secs_f64();
    assert_eq!(sol.stop_reason, StopReason::TimeLimit);
    assert!(sol.iterations < 40, "recon_1 is not solved in 1.5 s");
    assert_eq!(sol.steps.len(), 40, "a policy for every decision");
    assert!(took < 10.0, "stopped {took:.1} s after the start");
}
