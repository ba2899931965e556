//! One exact belief update and one action choice, timed separately, on factored
//! POMDPs of the corpus, with two policies each:
//!
//! - `reward`: a hand-made policy (one alpha vector per action, equal to its
//!   reward), cheap to evaluate;
//! - `solved`: a policy solved by symbolic Perseus with a small budget (tens of
//!   vectors). It is solved once and cached in `$SPERSEUS_BENCH_DIR` (default: the
//!   system temporary directory, `sperseus-bench/`), keyed by the model's
//!   fingerprint; delete the file to re-solve.
//!
//! The trajectory is simulated (sampling is not timed), so every timed update and
//! choice starts from a new belief. `update` times `Controller::observe` (the
//! belief update and the controller's occasional garbage collection); `action`
//! times `Controller::action` (the expectations of every vector of the step's set,
//! and the IR choices). Skipped when `../shared/models` is absent.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use add::Add;
use criterion::{criterion_group, criterion_main, Criterion};
use rand::rngs::StdRng;
use sperseus::policy::{
    AlphaVector, ModelHeader, PolicyBody, PolicyFile, SolverInfo, FORMAT, VERSION,
};
use sperseus::run::controller::Controller;
use sperseus::run::simulate::{episode_rng, World};
use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::solve::Limits;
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
            initial_value: None,
            upper_bound: None,
            upper_bound_kind: None,
        },
        table: model.mgr.export_packed(&roots).unwrap(),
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

/// The solved policy of `path`, from the cache or solved now within `limits`.
fn solved_policy(name: &str, path: &Path, limits: Limits) -> PolicyFile {
    let dir = std::env::var_os("SPERSEUS_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("sperseus-bench"));
    let mut model = Model::load(path).unwrap();
    let file = dir.join(format!("{name}-{}.policy", model.fingerprint));
    if let Ok(p) = PolicyFile::read(&file) {
        if p.check_model(&model).is_ok() {
            return p;
        }
    }
    println!(
        "solving {name} for the bench (cached in {})",
        file.display()
    );
    let sol = perseus::solve(
        &mut model,
        &PerseusOptions::default(),
        &limits,
        &mut |_| {},
        &mut |_, _| {},
    )
    .unwrap();
    let p = sol.to_policy(&model, vec![]).unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    p.write(&file).unwrap();
    p
}

/// One simulated step: the time of the action choice and of the update.
struct Run {
    ctrl: Controller,
    world: World,
    rng: StdRng,
    state: Vec<usize>,
    t: usize,
}

impl Run {
    fn new(model: Model, policy: &PolicyFile) -> Run {
        let mut ctrl = Controller::new(model, policy).unwrap();
        let world = World::new(ctrl.model_mut()).unwrap();
        let mut rng = episode_rng(1, 0);
        let state = world.initial_state(ctrl.model_mut(), &mut rng).unwrap();
        ctrl.reset().unwrap();
        Run {
            ctrl,
            world,
            rng,
            state,
            t: 0,
        }
    }

    /// `(action choice, belief update)` times of the next step.
    fn step(&mut self) -> (Duration, Duration) {
        if self.t == 50 || self.ctrl.is_done() {
            self.state = self
                .world
                .initial_state(self.ctrl.model_mut(), &mut self.rng)
                .unwrap();
            self.ctrl.reset().unwrap();
            self.t = 0;
        }
        let start = Instant::now();
        let d = self.ctrl.action().unwrap();
        let choose = start.elapsed();
        let a = std::hint::black_box(d).action;
        let m = self.ctrl.model_mut();
        let next = self
            .world
            .next_state(m, &self.state, a, &mut self.rng)
            .unwrap();
        let o = self
            .world
            .observation(m, &self.state, &next, a, &mut self.rng)
            .unwrap();
        let start = Instant::now();
        self.ctrl.observe(&o).unwrap();
        let update = start.elapsed();
        self.state = next;
        self.t += 1;
        (choose, update)
    }
}

fn bench_model(c: &mut Criterion, name: &str, path: &Path, label: &str, policy: &PolicyFile) {
    let mut run = Run::new(Model::load(path).unwrap(), policy);
    let vectors = match &policy.body {
        PolicyBody::Pomdp { steps } => steps[0].len(),
        PolicyBody::Mdp { .. } => 0,
    };
    let mut g = c.benchmark_group(format!("{name} {label} ({vectors} vectors)"));
    g.bench_function("update", |b| {
        b.iter_custom(|iters| (0..iters).map(|_| run.step().1).sum())
    });
    g.bench_function("action", |b| {
        b.iter_custom(|iters| (0..iters).map(|_| run.step().0).sum())
    });
    g.bench_function("marginals", |b| {
        b.iter(|| std::hint::black_box(run.ctrl.belief_marginals().unwrap()))
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let corpus = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if !corpus.is_dir() {
        println!("skipped: ../shared/models not found");
        return;
    }
    let models = [
        (
            "coffee3po",
            corpus.join("symbolic-perseus/coffee/coffee3po.txt"),
            // Converges in about half a minute with 40 vectors.
            Limits {
                time_limit: Some(Duration::from_secs(120)),
                ..Default::default()
            },
        ),
        (
            "elevators_1",
            corpus.join("ippc2011/pomdp/elevators_inst_pomdp__1.sperseus"),
            // A few iterations: tens of vectors per step.
            Limits {
                time_limit: Some(Duration::from_secs(20)),
                ..Default::default()
            },
        ),
    ];
    for (name, path, limits) in models {
        let model = Model::load(&path).unwrap();
        bench_model(c, name, &path, "reward", &reward_policy(&model));
        let solved = solved_policy(name, &path, limits);
        bench_model(c, name, &path, "solved", &solved);
    }
}

criterion_group!(g, benches);
criterion_main!(g);
