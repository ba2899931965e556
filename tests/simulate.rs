//! Simulation: reproducibility, returns against known values, traces, evaluate.

mod common;

use common::{hand_policy, reward_policy};
use sperseus::policy::{PolicyBody, PolicyFile};

use std::path::{Path, PathBuf};
use std::process::Command;

use add::Add;
use sperseus::run::controller::Controller;
use sperseus::run::simulate::{simulate, SimOptions};
use sperseus::Model;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sperseus"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sperseus-sim-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn solve(model: &Path, out: &Path, extra: &[&str]) {
    let o = bin()
        .arg("solve")
        .arg(model)
        .arg("-o")
        .arg(out)
        .arg("--quiet")
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "sperseus solve {} failed: {}",
        model.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn simulate_json(model: &Path, policy: &Path, args: &[&str]) -> serde_json::Value {
    let o = bin()
        .arg("simulate")
        .arg(model)
        .arg(policy)
        .args(args)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "simulate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Near-optimal Tiger alpha vectors by dense point-based value iteration on a
/// belief grid, computed from the model's own diagrams. Returns the vectors
/// `(values per state, action)` and the value at the uniform belief.
#[allow(clippy::needless_range_loop)] // dense index arithmetic reads best as loops
fn tiger_pbvi(model: &Model) -> (Vec<(Vec<f64>, usize)>, f64) {
    let ns = model.state_vars[0].values.len();
    let no = model.obs_vars[0].values.len();
    let na = model.actions.len();
    let (sv, ov) = (&model.state_vars[0], &model.obs_vars[0]);
    let mut assign = vec![0usize; model.mgr.var_count()];
    // t[a][s][s'], o[a][s'][o] (with s = s' for the observation's current copy).
    let mut t = vec![vec![vec![0.0; ns]; ns]; na];
    let mut o = vec![vec![vec![0.0; no]; ns]; na];
    let mut r = vec![vec![0.0; ns]; na];
    for a in 0..na {
        for s in 0..ns {
            assign[sv.var.index()] = s;
            r[a][s] = model.mgr.eval(model.actions[a].reward, &assign).unwrap();
            for s2 in 0..ns {
                assign[sv.next.index()] = s2;
                t[a][s][s2] = model.mgr.eval(model.actions[a].cpts[0], &assign).unwrap();
                for x in 0..no {
                    assign[ov.var.index()] = x;
                    o[a][s2][x] = model.mgr.eval(model.actions[a].obs[0], &assign).unwrap();
                }
            }
        }
    }
    let g = model.discount;
    let points: Vec<Vec<f64>> = (0..=100)
        .map(|i| vec![i as f64 / 100.0, 1.0 - i as f64 / 100.0])
        .collect();
    let rmin = r.iter().flatten().cloned().fold(f64::INFINITY, f64::min);
    let mut gamma_set: Vec<(Vec<f64>, usize)> = vec![(vec![rmin / (1.0 - g); ns], 0)];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    for _ in 0..400 {
        let mut next: Vec<(Vec<f64>, usize)> = Vec::new();
        for b in &points {
            let mut best: Option<(f64, Vec<f64>, usize)> = None;
            for a in 0..na {
                let mut alpha = r[a].clone();
                for x in 0..no {
                    // g^k_{a,o}(s) = sum_s' T(s'|s) O(o|s') alpha_k(s'); keep the best at b.
                    let mut bg: Option<(f64, Vec<f64>)> = None;
                    for (k, _) in &gamma_set {
                        let gv: Vec<f64> = (0..ns)
                            .map(|s| (0..ns).map(|s2| t[a][s][s2] * o[a][s2][x] * k[s2]).sum())
                            .collect();
                        let val = dot(b, &gv);
                        if bg.as_ref().is_none_or(|(y, _)| val > *y) {
                            bg = Some((val, gv));
                        }
                    }
                    let gv = bg.unwrap().1;
                    for s in 0..ns {
                        alpha[s] += g * gv[s];
                    }
                }
                let val = dot(b, &alpha);
                if best.as_ref().is_none_or(|(y, _, _)| val > *y) {
                    best = Some((val, alpha, a));
                }
            }
            let (_, alpha, a) = best.unwrap();
            if !next
                .iter()
                .any(|(v, _)| v.iter().zip(&alpha).all(|(x, y)| (x - y).abs() < 1e-12))
            {
                next.push((alpha, a));
            }
        }
        gamma_set = next;
    }
    let v = gamma_set
        .iter()
        .map(|(k, _)| dot(&[0.5, 0.5], k))
        .fold(f64::NEG_INFINITY, f64::max);
    (gamma_set, v)
}

#[test]
fn same_seed_same_output_and_seeds_differ() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine-repro.policy");
    solve(&model, &pol, &[]);
    let args = ["--episodes", "50", "--steps", "30", "--seed", "7"];
    let a = simulate_json(&model, &pol, &args);
    let b = simulate_json(&model, &pol, &args);
    assert_eq!(a, b);
    let c = simulate_json(
        &model,
        &pol,
        &["--episodes", "50", "--steps", "30", "--seed", "8"],
    );
    assert_ne!(a["mean_discounted"], c["mean_discounted"]);
    for k in [
        "episodes",
        "mean_discounted",
        "ci95_low",
        "ci95_high",
        "mean_undiscounted",
        "action_counts",
    ] {
        assert!(a.get(k).is_some(), "missing key {k}: {a}");
    }
    assert_eq!(a["episodes"], 50);
    let counts: u64 = a["action_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(counts, 50 * 30);

    // The same for a POMDP policy, through the library.
    let run = |seed| {
        let m = Model::load(&common::project_model("tiger.sp")).unwrap();
        let p = reward_policy(&m);
        let mut c = Controller::new(m, &p).unwrap();
        let opts = SimOptions {
            episodes: 30,
            steps: 20,
            seed,
        };
        simulate(&mut c, &opts, None).unwrap()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3).discounted, run(4).discounted);
}

#[test]
fn mdp_return_matches_the_value_at_the_initial_belief() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine.policy");
    solve(&model, &pol, &[]);
    let j = simulate_json(
        &model,
        &pol,
        &["--episodes", "2000", "--steps", "100", "--seed", "1"],
    );
    // E_init[V] from the policy file's value diagram.
    let mut m = Model::load(&model).unwrap();
    let p = PolicyFile::read(&pol).unwrap();
    let dds = p.diagrams(&mut m).unwrap();
    let PolicyBody::Mdp { steps } = &p.body else {
        panic!("an MDP policy")
    };
    let v = dds[steps[0].value.expect("the first value") as usize];
    let cur = m.current_vars();
    let e = m.mgr.mul_sum_out(m.init, v, &cur).unwrap();
    let v0 = m.mgr.constant_value(e).unwrap().unwrap();
    let (lo, hi) = (
        j["ci95_low"].as_f64().unwrap(),
        j["ci95_high"].as_f64().unwrap(),
    );
    println!("E_init[V] = {v0}, simulated [{lo}, {hi}]");
    assert!(
        lo <= v0 && v0 <= hi,
        "E_init[V] = {v0} outside [{lo}, {hi}]"
    );
}

#[test]
fn finite_horizon_mdp_runs_for_its_horizon() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine-h5.policy");
    solve(&model, &pol, &["--horizon", "5"]);
    let j = simulate_json(
        &model,
        &pol,
        &["--episodes", "3000", "--steps", "100", "--seed", "2"],
    );
    assert_eq!(j["steps"], 5);
    let counts: u64 = j["action_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(counts, 3000 * 5);
    let mut m = Model::load(&model).unwrap();
    let p = PolicyFile::read(&pol).unwrap();
    let dds = p.diagrams(&mut m).unwrap();
    let PolicyBody::Mdp { steps } = &p.body else {
        panic!("an MDP policy")
    };
    assert_eq!(steps.len(), 5);
    let v = dds[steps[0].value.expect("the first value") as usize];
    let cur = m.current_vars();
    let e = m.mgr.mul_sum_out(m.init, v, &cur).unwrap();
    let v0 = m.mgr.constant_value(e).unwrap().unwrap();
    let (lo, hi) = (
        j["ci95_low"].as_f64().unwrap(),
        j["ci95_high"].as_f64().unwrap(),
    );
    assert!(
        lo <= v0 && v0 <= hi,
        "E_init[V_5] = {v0} outside [{lo}, {hi}]"
    );
}

/// A controller imports a finite-horizon policy's first step at the start and
/// the others when it gets to them: the start holds fewer nodes than a model
/// with every step, and every decision of a seeded run is the action of that
/// step's policy diagram (imported eagerly in another model).
#[test]
fn finite_horizon_steps_are_imported_when_needed() {
    use sperseus::run::simulate::TraceStep;
    let model = common::project_model("courier.spudd");
    let pol = tmp("courier-lazy.policy");
    solve(&model, &pol, &[]);
    let p = PolicyFile::read(&pol).unwrap();
    let PolicyBody::Mdp { steps } = &p.body else {
        panic!("an MDP policy")
    };
    assert!(steps.len() > 2, "{} steps", steps.len());
    let mut eager = Model::load(&model).unwrap();
    let dds = p.diagrams(&mut eager).unwrap();
    let every_step = eager.mgr.stats().nodes;
    let vars: Vec<usize> = eager.state_vars.iter().map(|v| v.var.index()).collect();
    let c = Controller::new(Model::load(&model).unwrap(), &p).unwrap();
    let at_start = c.model().mgr.stats().nodes;
    assert!(
        at_start < every_step,
        "the start holds {at_start} nodes, the model with every step {every_step}"
    );
    let mut c = c;
    let mut checked = 0;
    let mut sink = |_: &Model, st: &TraceStep| {
        let mut assign = vec![0usize; eager.mgr.var_count()];
        for (&v, &x) in vars.iter().zip(&st.state) {
            assign[v] = x;
        }
        let policy = dds[steps[st.step as usize].policy as usize];
        let a = eager.mgr.eval(policy, &assign).unwrap();
        assert_eq!(a as usize, st.action, "step {}", st.step);
        checked += 1;
        Ok(())
    };
    let opts = SimOptions {
        episodes: 20,
        steps: steps.len() as u64,
        seed: 4,
    };
    simulate(&mut c, &opts, Some(&mut sink)).unwrap();
    assert_eq!(checked, 20 * steps.len());
}

#[test]
fn tiger_near_optimal_vectors_return_19_37() {
    let mut m = Model::load(&common::project_model("tiger.sp")).unwrap();
    let (vectors, v0) = tiger_pbvi(&m);
    assert!((v0 - 19.3714).abs() < 0.01, "grid PBVI value {v0}");
    let var = m.state_vars[0].var;
    let adds: Vec<(Add, usize)> = vectors
        .iter()
        .map(|(k, a)| (m.mgr.var_table(var, k).unwrap(), *a))
        .collect();
    let p = hand_policy(&m, &adds);
    let mut c = Controller::new(m, &p).unwrap();
    c.reset().unwrap();
    assert!((c.action().unwrap().value - v0).abs() < 1e-9);
    let opts = SimOptions {
        episodes: 2000,
        steps: 100,
        seed: 1,
    };
    let r = simulate(&mut c, &opts, None).unwrap();
    let (lo, hi) = r.ci95();
    println!(
        "tiger (grid PBVI vectors): {} in [{lo}, {hi}]",
        r.mean_discounted()
    );
    assert!(lo <= 19.37 && 19.37 <= hi, "19.37 outside [{lo}, {hi}]");
}

/// Needs the POMDP solver (`sperseus solve` on a POMDP); fails until it exists.
#[test]
fn tiger_solved_policy_returns_19_37() {
    let model = common::project_model("tiger.sp");
    let pol = tmp("tiger.policy");
    solve(&model, &pol, &[]);
    let j = simulate_json(
        &model,
        &pol,
        &["--episodes", "2000", "--steps", "100", "--seed", "1"],
    );
    let (lo, hi) = (
        j["ci95_low"].as_f64().unwrap(),
        j["ci95_high"].as_f64().unwrap(),
    );
    println!("tiger (solved): {}", j);
    assert!(lo <= 19.37 && 19.37 <= hi, "19.37 outside [{lo}, {hi}]");
}

#[test]
fn pomdp_smoke_with_reward_vectors() {
    for name in ["tiger.sp", "patrol-ir.sp"] {
        let m = Model::load(&common::project_model(name)).unwrap();
        let p = reward_policy(&m);
        let mut c = Controller::new(m, &p).unwrap();
        let opts = SimOptions {
            episodes: 100,
            steps: 40,
            seed: 5,
        };
        let mut steps = 0u64;
        let mut sink = |model: &Model, st: &sperseus::run::simulate::TraceStep| {
            steps += 1;
            assert_eq!(st.observation.len(), model.obs_vars.len());
            assert_eq!(st.ir.len(), model.ir_factors.len());
            for mg in &st.marginals {
                assert!((mg.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            }
            Ok(())
        };
        let r = simulate(&mut c, &opts, Some(&mut sink)).unwrap();
        assert_eq!(steps, 100 * 40);
        assert_eq!(r.action_counts.iter().sum::<u64>(), 100 * 40);
        let (lo, hi) = r.ci95();
        assert!(lo <= r.mean_discounted() && r.mean_discounted() <= hi);
        assert!(r.discounted.iter().all(|x| x.is_finite()));
    }
    // Tiger: reward vectors listen at the uniform belief and open a door after
    // two agreeing growls, so both kinds of action occur.
    let m = Model::load(&common::project_model("tiger.sp")).unwrap();
    let p = reward_policy(&m);
    let mut c = Controller::new(m, &p).unwrap();
    let r = simulate(
        &mut c,
        &SimOptions {
            episodes: 20,
            steps: 20,
            seed: 1,
        },
        None,
    )
    .unwrap();
    assert!(
        r.action_counts.iter().all(|&n| n > 0),
        "{:?}",
        r.action_counts
    );
}

#[test]
fn traces_as_json_lines_and_csv() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine-trace.policy");
    solve(&model, &pol, &[]);
    for ext in ["jsonl", "csv"] {
        let tr = tmp(&format!("trace.{ext}"));
        let o = bin()
            .arg("simulate")
            .arg(&model)
            .arg(&pol)
            .args(["--episodes", "3", "--steps", "4", "--trace"])
            .arg(&tr)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&tr).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        if ext == "csv" {
            assert_eq!(lines.len(), 1 + 12);
            assert!(lines[0].starts_with("episode,step,wear,oiled,action,"));
            assert!(lines[0].ends_with(",reward"));
        } else {
            assert_eq!(lines.len(), 12);
            let j: serde_json::Value = serde_json::from_str(lines[5]).unwrap();
            assert_eq!(j["episode"], 1);
            assert_eq!(j["step"], 1);
            for k in ["state", "action", "ir", "observation", "belief", "reward"] {
                assert!(j.get(k).is_some(), "missing {k}");
            }
            // An MDP belief is the true state.
            let wear = j["state"]["wear"].as_str().unwrap();
            assert_eq!(j["belief"]["wear"][wear], 1.0);
        }
    }
    // A POMDP trace, with observations and IR choices.
    let m = Model::load(&common::project_model("patrol-ir.sp")).unwrap();
    let p = reward_policy(&m);
    let mut c = Controller::new(m, &p).unwrap();
    let mut w = sperseus::run::trace::TraceWriter::new(Box::new(Vec::<u8>::new()), false);
    let mut sink = |model: &Model, st: &sperseus::run::simulate::TraceStep| w.write(model, st);
    simulate(
        &mut c,
        &SimOptions {
            episodes: 1,
            steps: 3,
            seed: 1,
        },
        Some(&mut sink),
    )
    .unwrap();
}

#[test]
fn evaluate_uses_common_random_numbers() {
    let model = common::project_model("machine.spudd");
    let pol = tmp("machine-eval.policy");
    let pol5 = tmp("machine-eval-h5.policy");
    solve(&model, &pol, &[]);
    solve(&model, &pol5, &["--horizon", "5"]);
    let o = bin()
        .arg("evaluate")
        .arg(&model)
        .arg(&pol)
        .arg(&pol)
        .arg(&pol5)
        .args([
            "--episodes",
            "200",
            "--steps",
            "50",
            "--seed",
            "9",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ps = j["policies"].as_array().unwrap();
    assert_eq!(ps.len(), 3);
    assert_eq!(ps[0]["mean_discounted"], ps[1]["mean_discounted"]);
    assert_eq!(ps[2]["steps"], 5);
    // Same numbers as simulate with the same seed.
    let s = simulate_json(
        &model,
        &pol,
        &["--episodes", "200", "--steps", "50", "--seed", "9"],
    );
    assert_eq!(s["mean_discounted"], ps[0]["mean_discounted"]);
    // The text table.
    let o = bin()
        .arg("evaluate")
        .arg(&model)
        .arg(&pol)
        .arg(&pol5)
        .args(["--episodes", "20"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("machine-eval.policy") && text.contains("±"),
        "{text}"
    );
}

#[test]
fn shares_of_the_episodes_interleave_into_the_whole_run() {
    use sperseus::run::simulate::{simulate_hooked, SimHooks};
    let run = |share: Option<(u64, u64)>| {
        let m = Model::load(&common::project_model("tiger.sp")).unwrap();
        let p = reward_policy(&m);
        let mut c = Controller::new(m, &p).unwrap();
        let opts = SimOptions {
            episodes: 31,
            steps: 20,
            seed: 5,
        };
        let hooks = SimHooks {
            share,
            ..Default::default()
        };
        simulate_hooked(&mut c, &opts, None, None, hooks).unwrap()
    };
    let whole = run(None);
    let shares: Vec<_> = (0..3).map(|k| run(Some((k, 3)))).collect();
    assert_eq!(
        shares.iter().map(|s| s.episodes).collect::<Vec<_>>(),
        [11, 10, 10]
    );
    for (e, &x) in whole.discounted.iter().enumerate() {
        assert_eq!(x, shares[e % 3].discounted[e / 3], "episode {e}");
        assert_eq!(
            whole.undiscounted[e],
            shares[e % 3].undiscounted[e / 3],
            "episode {e}"
        );
    }
}
