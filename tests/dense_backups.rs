//! MDP backups on dense tables (`--backups dense`, and `auto` once diagrams
//! cost more) against backups on diagrams: the same values up to rounding, the
//! same policies, the same iteration counts; on threads too; a clean stop at a
//! time limit; a clear refusal where the model is too large for them.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use sperseus::solve::dense_backup::BackupMode;
use sperseus::solve::mdp::{solve, MdpOptions, MdpSolution};
use sperseus::solve::{Limits, SolveError, StopReason};
use sperseus::Model;

fn load(path: &Path) -> Model {
    Model::load(path).unwrap_or_else(|d| panic!("{}: {}", path.display(), d.render()))
}

fn run(model: &mut Model, backups: BackupMode, threads: usize) -> MdpSolution {
    let opts = MdpOptions {
        backups,
        threads,
        ..MdpOptions::default()
    };
    let t = Instant::now();
    let sol = solve(model, &opts, &Limits::default(), &mut |_| {}).unwrap();
    println!(
        "{} {backups:?}, {threads} thread(s): {} iterations, {} dense, {:.3}s",
        model.file,
        sol.iterations,
        sol.dense_backups,
        t.elapsed().as_secs_f64()
    );
    sol
}

/// Every step's value and policy as tables over the current variables.
fn tables(model: &mut Model, sol: &MdpSolution) -> Vec<(Vec<f64>, Vec<f64>)> {
    let cur = model.current_vars();
    sol.steps
        .iter()
        .map(|&(v, p)| {
            let v = v.expect("every value kept");
            (
                model.mgr.to_dense(v, &cur).unwrap(),
                model.mgr.to_dense(p, &cur).unwrap(),
            )
        })
        .collect()
}

fn assert_close(what: &str, a: &[f64], b: &[f64]) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (i, (&x, &y)) in a.iter().zip(b).enumerate() {
        let tol = 1e-9 * x.abs().max(y.abs()).max(1.0);
        assert!((x - y).abs() <= tol, "{what}: state {i}: {x} vs {y}");
    }
}

/// Dense and diagram backups agree on finite-horizon IPPC instances and on
/// infinite-horizon SPUDD examples: values within 1e-9 (relative), the same
/// policy in every state and step, the same iterations and Bellman error.
#[test]
fn dense_backups_match_diagram_backups() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    for rel in [
        "ippc2011/mdp/sysadmin_inst_mdp__1.spudd",
        "ippc2011/mdp/game_of_life_inst_mdp__1.spudd",
        "ippc2011/mdp/elevators_inst_mdp__1.spudd",
        "ippc2011/mdp/navigation_inst_mdp__2.spudd",
        "spudd/mv/coffee/coffee3.cost.dat",
        "spudd/mv/elev/elev1.dat",
        "spudd/mv/factory/factory.dat",
    ] {
        let mut model = load(&corpus.join(rel));
        let diagrams = run(&mut model, BackupMode::Diagrams, 1);
        let d_tables = tables(&mut model, &diagrams);
        let dense = run(&mut model, BackupMode::Dense, 1);
        assert_eq!(diagrams.dense_backups, 0, "{rel}");
        assert_eq!(dense.dense_backups, dense_count(&dense), "{rel}");
        assert_eq!(dense.iterations, diagrams.iterations, "{rel}");
        assert_eq!(dense.stop_reason, diagrams.stop_reason, "{rel}");
        let e = (dense.bellman_error - diagrams.bellman_error).abs();
        assert!(e <= 1e-9 * diagrams.bellman_error.max(1.0), "{rel}");
        let t_tables = tables(&mut model, &dense);
        for (t, ((dv, dp), (v, p))) in d_tables.iter().zip(&t_tables).enumerate() {
            assert_close(&format!("{rel} step {t} value"), dv, v);
            assert_eq!(dp, p, "{rel} step {t} policy");
        }
    }
}

/// The backups a dense solve runs: every one (the policy sweep included).
fn dense_count(sol: &MdpSolution) -> u64 {
    match sol.horizon {
        Some(_) => sol.iterations,
        None => sol.iterations + u64::from(sol.stop_reason == StopReason::Converged),
    }
}

/// `auto` moves to dense backups where a diagram backup costs more work than
/// a dense one (elevators_1: from the second backup) and stays on diagrams
/// where it does not, with the same values either way.
#[test]
fn auto_moves_to_dense_backups_when_they_cost_less() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/elevators_inst_mdp__1.spudd"));
    let auto = run(&mut model, BackupMode::Auto, 1);
    assert!(
        auto.dense_backups > 0 && auto.dense_backups < auto.iterations,
        "{} dense backups of {}",
        auto.dense_backups,
        auto.iterations
    );
    let a = tables(&mut model, &auto);
    let diagrams = run(&mut model, BackupMode::Diagrams, 1);
    let d = tables(&mut model, &diagrams);
    for (t, ((av, ap), (dv, dp))) in a.iter().zip(&d).enumerate() {
        assert_close(&format!("elevators_1 step {t} value"), av, dv);
        assert_eq!(ap, dp, "elevators_1 step {t} policy");
    }
    // factory0: diagrams are ten times faster there, and auto keeps them.
    let mut model = load(&corpus.join("spudd/mv/factory/factory0.dat"));
    let auto = run(&mut model, BackupMode::Auto, 1);
    assert_eq!(auto.dense_backups, 0, "factory0");
    let a = tables(&mut model, &auto);
    let diagrams = run(&mut model, BackupMode::Diagrams, 1);
    assert!(tables(&mut model, &diagrams) == a, "factory0");
}

/// Dense backups split among threads give the same tables, bit for bit.
#[test]
fn dense_backups_on_threads_are_the_same() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    for rel in [
        "ippc2011/mdp/sysadmin_inst_mdp__2.spudd",
        "spudd/mv/coffee/coffee3.cost.dat",
    ] {
        let mut model = load(&corpus.join(rel));
        let one = run(&mut model, BackupMode::Dense, 1);
        let one_t = tables(&mut model, &one);
        for threads in [2, 3, 64] {
            let many = run(&mut model, BackupMode::Dense, threads);
            assert_eq!(many.iterations, one.iterations, "{rel} {threads}");
            assert_eq!(many.bellman_error, one.bellman_error, "{rel} {threads}");
            assert!(
                tables(&mut model, &many) == one_t,
                "{rel}: {threads} threads give other tables"
            );
        }
    }
}

/// A time limit stops dense backups between actions, and the steps done make
/// a 40-step policy. sysadmin_3 (2^20 states) backs up in seconds per step.
#[test]
fn dense_backups_stop_at_the_time_limit() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("ippc2011/mdp/sysadmin_inst_mdp__3.spudd"));
    let opts = MdpOptions {
        backups: BackupMode::Dense,
        ..MdpOptions::default()
    };
    let limits = Limits {
        time_limit: Some(Duration::from_millis(1500)),
        ..Limits::default()
    };
    let t = Instant::now();
    let sol = solve(&mut model, &opts, &limits, &mut |_| {}).unwrap();
    let took = t.elapsed().as_secs_f64();
    assert_eq!(sol.stop_reason, StopReason::TimeLimit);
    assert!(sol.iterations < 40, "sysadmin_3 is not solved in 1.5 s");
    assert_eq!(sol.steps.len(), 40, "a policy for every decision");
    assert!(took < 10.0, "stopped {took:.1} s after the start");
}

/// `--backups dense` on a model with more states than tables take is an
/// options error that says why.
#[test]
fn dense_backups_refuse_large_models() {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = load(&corpus.join("dtp4tc/compactTreeB.dat"));
    let opts = MdpOptions {
        backups: BackupMode::Dense,
        ..MdpOptions::default()
    };
    match solve(&mut model, &opts, &Limits::default(), &mut |_| {}) {
        Err(SolveError::Options(m)) => assert!(m.contains("dense backups need"), "{m}"),
        other => panic!(
            "expected an options error, got {:?}",
            other.map(|s| s.iterations)
        ),
    }
}
