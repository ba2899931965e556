//! One exact belief update plus the action choice, on factored POMDPs of the
//! corpus, with a hand-made policy (one alpha vector per action, equal to its
//! reward). The trajectory is simulated (sampling is not timed), so every timed
//! update starts from a new belief. Skipped when `../shared/models` is absent.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use add::Add;
use criterion::{criterion_group, criterion_main, Criterion};
use sperseus::policy::{
    AlphaVector, ModelHeader, PolicyBody, PolicyFile, SolverInfo, FORMAT, VERSION,
};
use sperseus::runtime::Controller;
use sperseus::simulate::{episode_rng, World};
use sperseus::Model;

fn reward_policy(model: &Model) -> PolicyFile {
    let roots: Vec<Add> = model.actions.iter().map(|a| a.reward).collect();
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
        },
        table: model.mgr.export(&roots).unwrap(),
        body: PolicyBody::Pomdp {
            steps: vec![(0..roots.len())
                .map(|k| AlphaVector {
                    root: k as u32,
                    action: k,
                    ir: vec![0; model.ir_factors.len()],
                    strategy: None,
                })
                .collect()],
        },
    }
}

fn bench_model(c: &mut Criterion, name: &str, path: PathBuf) {
    let model = Model::load(&path).unwrap();
    let policy = reward_policy(&model);
    let mut ctrl = Controller::new(model, &policy).unwrap();
    let world = World::new(ctrl.model_mut()).unwrap();
    let mut rng = episode_rng(1, 0);
    let mut state = world.initial_state(ctrl.model_mut(), &mut rng).unwrap();
    ctrl.reset().unwrap();
    let mut t = 0;
    c.bench_function(&format!("{name}: belief update + action"), |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                if t == 50 || ctrl.is_done() {
                    state = world.initial_state(ctrl.model_mut(), &mut rng).unwrap();
                    ctrl.reset().unwrap();
                    t = 0;
                }
                let a = ctrl.action().unwrap().action;
                let next = world
                    .next_state(ctrl.model_mut(), &state, a, &mut rng)
                    .unwrap();
                let o = world
                    .observation(ctrl.model_mut(), &state, &next, a, &mut rng)
                    .unwrap();
                let start = Instant::now();
                ctrl.observe(&o).unwrap();
                let d = (!ctrl.is_done()).then(|| ctrl.action().unwrap());
                total += start.elapsed();
                std::hint::black_box(d);
                state = next;
                t += 1;
            }
            total
        })
    });
    c.bench_function(&format!("{name}: belief marginals"), |b| {
        b.iter(|| std::hint::black_box(ctrl.belief_marginals().unwrap()))
    });
}

fn benches(c: &mut Criterion) {
    let corpus = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if !corpus.is_dir() {
        println!("skipped: ../shared/models not found");
        return;
    }
    bench_model(
        c,
        "coffee3po",
        corpus.join("symbolic-perseus/coffee/coffee3po.txt"),
    );
    bench_model(
        c,
        "elevators_1",
        corpus.join("ippc2011/pomdp/elevators_inst_pomdp__1.sperseus"),
    );
}

criterion_group!(g, benches);
criterion_main!(g);
