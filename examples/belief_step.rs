//! Measures belief tracking: the time per simulated step, and the error of the
//! factored belief against the exact one.
//!
//! ```text
//! cargo run --release --example belief_step -- time MODEL POLICY MODE EPISODES STEPS SEED
//! cargo run --release --example belief_step -- error MODEL POLICY EPISODES STEPS SEED
//! ```
//!
//! `time` runs `simulate` (as `sperseus simulate --belief MODE` does, without
//! a trace) and prints one JSON line: the mode `auto` resolved to, the
//! simulated steps, the seconds of the simulation alone (loading the model
//! and policy excluded) and per step, and the mean discounted return.
//!
//! `error` runs an exact and a factored controller in lockstep on the same
//! seeded true trajectory (the exact controller's actions, which the factored
//! one is made to take), and prints the largest and the mean absolute
//! difference of their marginals over every step, and the largest L1
//! distance between the two marginals of one variable.

use std::time::Instant;

use sperseus::policy::PolicyFile;
use sperseus::run::simulate::{self, episode_rng, SimOptions, World};
use sperseus::run::{BeliefMode, Controller};
use sperseus::Model;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: belief_step time MODEL POLICY MODE EPISODES STEPS SEED | \
                 error MODEL POLICY EPISODES STEPS SEED";
    match args.first().map(String::as_str) {
        Some("time") if args.len() == 7 => {
            let model = Model::load(args[1].as_ref()).map_err(|d| d.render())?;
            let policy = PolicyFile::read(args[2].as_ref())?;
            let mode: BeliefMode = args[3].parse()?;
            let opts = SimOptions {
                episodes: args[4].parse()?,
                steps: args[5].parse()?,
                seed: args[6].parse()?,
            };
            let mut c = Controller::with_belief(model, &policy, mode)?;
            let t = Instant::now();
            let r = simulate::simulate(&mut c, &opts, None)?;
            let secs = t.elapsed().as_secs_f64();
            let steps = r.episodes * r.steps;
            println!(
                "{}",
                serde_json::json!({
                    "mode": c.belief_mode().name(),
                    "steps": steps,
                    "seconds": secs,
                    "ms_per_step": 1e3 * secs / steps as f64,
                    "mean_discounted": r.mean_discounted(),
                })
            );
        }
        Some("error") if args.len() == 6 => {
            let policy = PolicyFile::read(args[2].as_ref())?;
            let load = || Model::load(args[1].as_ref()).map_err(|d| d.render());
            let mut exact = Controller::with_belief(load()?, &policy, BeliefMode::Exact)?;
            let mut fact = Controller::with_belief(load()?, &policy, BeliefMode::Factored)?;
            let (episodes, steps, seed): (u64, u64, u64) =
                (args[3].parse()?, args[4].parse()?, args[5].parse()?);
            let world = World::new(exact.model_mut())?;
            let (mut max_abs, mut sum_abs, mut n_abs, mut max_l1) = (0.0f64, 0.0, 0usize, 0.0f64);
            for e in 0..episodes {
                let mut rng = episode_rng(seed, e);
                let mut s = world.initial_state(exact.model_mut(), &mut rng)?;
                exact.reset()?;
                fact.reset()?;
                for _ in 0..steps {
                    let me = exact.belief_marginals()?;
                    let mf = fact.belief_marginals()?;
                    for (a, b) in me.iter().zip(&mf) {
                        let mut l1 = 0.0;
                        for (x, y) in a.iter().zip(b) {
                            let d = (x - y).abs();
                            max_abs = max_abs.max(d);
                            sum_abs += d;
                            n_abs += 1;
                            l1 += d;
                        }
                        max_l1 = max_l1.max(l1);
                    }
                    if exact.is_done() {
                        break;
                    }
                    let a = exact.action()?.action;
                    fact.act(a)?;
                    let next = world.next_state(exact.model_mut(), &s, a, &mut rng)?;
                    let o = world.observation(exact.model_mut(), &s, &next, a, &mut rng)?;
                    exact.observe(&o)?;
                    fact.observe(&o)?;
                    s = next;
                }
            }
            println!(
                "{}",
                serde_json::json!({
                    "max_abs_marginal_error": max_abs,
                    "mean_abs_marginal_error": sum_abs / n_abs.max(1) as f64,
                    "max_l1_per_variable": max_l1,
                })
            );
        }
        _ => return Err(usage.into()),
    }
    Ok(())
}
