//! Factored belief tracking (`run::factored`, `--belief`): equal to the exact
//! belief where the exact belief stays a product, close to it on a coupled
//! model, `auto` exact on small models, refusals and CLI parsing.

mod common;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use sperseus::run::belief::{self, Belief, BeliefError, UpdatePlan};
use sperseus::run::factored::{BeliefMode, FactoredPlan};
use sperseus::run::simulate::{episode_rng, World};
use sperseus::run::{ControlError, Controller};
use sperseus::solve::factored::FactoredBelief;
use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::solve::Limits;
use sperseus::Model;

fn model(name: &str, text: &str) -> Model {
    Model::from_bytes(name, text.as_bytes()).unwrap_or_else(|d| panic!("{}", d.render()))
}

/// Three independent switches, each observed through its own noisy sensor;
/// `poke` flips them with different probabilities. The exact belief from the
/// product initial belief stays a product.
const INDEPENDENT: &str = "\
(variables (a on off) (b on off) (c lo mid hi))
(observations (sa yes no) (sb yes no) (sc yes no))
init [* (a (on (0.3)) (off (0.7))) (b (on (0.6)) (off (0.4))) (c (lo (0.2)) (mid (0.5)) (hi (0.3)))]
action poke
  a (a (on (a' (on (0.8)) (off (0.2)))) (off (a' (on (0.3)) (off (0.7)))))
  b (b (on (b' (on (0.6)) (off (0.4)))) (off (b' (on (0.1)) (off (0.9)))))
  c (c (lo (c' (lo (0.5)) (mid (0.3)) (hi (0.2))))
       (mid (c' (lo (0.1)) (mid (0.6)) (hi (0.3))))
       (hi (c' (lo (0.2)) (mid (0.2)) (hi (0.6)))))
  observe
    sa (a' (on (sa' (yes (0.9)) (no (0.1)))) (off (sa' (yes (0.2)) (no (0.8)))))
    sb (b' (on (sb' (yes (0.7)) (no (0.3)))) (off (sb' (yes (0.4)) (no (0.6)))))
    sc (c' (lo (sc' (yes (0.1)) (no (0.9)))) (mid (sc' (yes (0.5)) (no (0.5)))) (hi (sc' (yes (0.95)) (no (0.05)))))
  endobserve
endaction
action wait
  a (SAMEa)
  b (SAMEb)
  c (SAMEc)
  observe
    sa (a' (on (sa' (yes (0.6)) (no (0.4)))) (off (sa' (yes (0.5)) (no (0.5)))))
    sb (sb' (yes (0.5)) (no (0.5)))
    sc (c' (lo (sc' (yes (0.3)) (no (0.7)))) (mid (sc' (yes (0.3)) (no (0.7)))) (hi (sc' (yes (0.8)) (no (0.2)))))
  endobserve
endaction
reward (a (on (1)) (off (0)))
discount 0.9
";

/// A chain of three machines: each one's next state depends on itself and on
/// its left neighbour, and a sensor sees each machine's next state; `fix`
/// repairs the first. The exact belief is not a product.
const COUPLED: &str = "\
(variables (m1 up down) (m2 up down) (m3 up down))
(observations (o1 ok bad) (o2 ok bad) (o3 ok bad))
init [* (m1 (up (0.9)) (down (0.1))) (m2 (up (0.8)) (down (0.2))) (m3 (up (0.7)) (down (0.3)))]
dd s1 (m1' (up (o1' (ok (0.85)) (bad (0.15)))) (down (o1' (ok (0.2)) (bad (0.8))))) enddd
dd s2 (m2' (up (o2' (ok (0.85)) (bad (0.15)))) (down (o2' (ok (0.2)) (bad (0.8))))) enddd
dd s3 (m3' (up (o3' (ok (0.85)) (bad (0.15)))) (down (o3' (ok (0.2)) (bad (0.8))))) enddd
action wait
  m1 (m1 (up (m1' (up (0.9)) (down (0.1)))) (down (m1' (up (0.05)) (down (0.95)))))
  m2 (m1 (up (m2 (up (m2' (up (0.95)) (down (0.05)))) (down (m2' (up (0.1)) (down (0.9))))))
         (down (m2 (up (m2' (up (0.5)) (down (0.5)))) (down (m2' (up (0.0)) (down (1.0)))))))
  m3 (m2 (up (m3 (up (m3' (up (0.95)) (down (0.05)))) (down (m3' (up (0.1)) (down (0.9))))))
         (down (m3 (up (m3' (up (0.5)) (down (0.5)))) (down (m3' (up (0.0)) (down (1.0)))))))
  observe o1 (s1) o2 (s2) o3 (s3) endobserve
endaction
action fix
  m1 (m1' (up (1.0)) (down (0.0)))
  m2 (m1 (up (m2 (up (m2' (up (0.95)) (down (0.05)))) (down (m2' (up (0.1)) (down (0.9))))))
         (down (m2 (up (m2' (up (0.5)) (down (0.5)))) (down (m2' (up (0.0)) (down (1.0)))))))
  m3 (m2 (up (m3 (up (m3' (up (0.95)) (down (0.05)))) (down (m3' (up (0.1)) (down (0.9))))))
         (down (m3 (up (m3' (up (0.5)) (down (0.5)))) (down (m3' (up (0.0)) (down (1.0)))))))
  observe o1 (s1) o2 (s2) o3 (s3) endobserve
endaction
reward [+ (m1 (up (1)) (down (0))) (m2 (up (1)) (down (0))) (m3 (up (1)) (down (0)))]
discount 0.9
";

/// Runs exact and factored tracking in lockstep on a seeded true trajectory
/// (actions drawn uniformly) and returns the largest absolute difference of
/// the marginals over every step.
fn lockstep(m: &mut Model, seed: u64, episodes: u64, steps: usize) -> f64 {
    lockstep_errors(m, seed, episodes, steps).0
}

/// [`lockstep`]'s largest and mean marginal difference of the factored update
/// to exact tracking, and the same two of the Boyen-Koller projection (the
/// exact one-step posterior of the product belief projected on its marginals,
/// [`FactoredBelief::update`], which builds the joint) run alongside.
fn lockstep_errors(m: &mut Model, seed: u64, episodes: u64, steps: usize) -> (f64, f64, f64, f64) {
    let world = World::new(m).unwrap();
    let plan = UpdatePlan::new(m).unwrap();
    let fplan = FactoredPlan::new(m).unwrap();
    let mut worst = 0.0f64;
    let (mut sum, mut n, mut bk_worst, mut bk_sum) = (0.0, 0usize, 0.0f64, 0.0);
    for e in 0..episodes {
        let mut rng: StdRng = episode_rng(seed, e);
        let mut s = world.initial_state(m, &mut rng).unwrap();
        let mut b = Belief::initial(m);
        let init = m.init;
        let mut f = FactoredBelief::from_joint(m, init).unwrap();
        let mut bk = f.clone();
        for _ in 0..steps {
            let a = rng.gen_range(0..m.actions.len());
            let next = world.next_state(m, &s, a, &mut rng).unwrap();
            let o = world.observation(m, &s, &next, a, &mut rng).unwrap();
            let p_exact = belief::observation_probability(m, &b, a, &o).unwrap();
            b = plan.update(m, &b, a, &o).unwrap();
            let (nf, p_fact) = fplan.update(m, &f, a, &o).unwrap();
            f = nf;
            bk = bk.update(m, a, &o).unwrap().expect("possible").0;
            assert!(p_fact > 0.0 && p_fact.is_finite(), "{p_fact} vs {p_exact}");
            let exact = belief::marginals(m, &b).unwrap();
            for ((x, y), z) in exact.iter().zip(&f.marginals).zip(&bk.marginals) {
                for ((p, q), r) in x.iter().zip(y).zip(z) {
                    assert!(q.is_finite());
                    worst = worst.max((p - q).abs());
                    sum += (p - q).abs();
                    bk_worst = bk_worst.max((p - r).abs());
                    bk_sum += (p - r).abs();
                    n += 1;
                }
                assert!((y.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{y:?}");
            }
            s = next;
        }
    }
    let n = n.max(1) as f64;
    (worst, sum / n, bk_worst, bk_sum / n)
}

#[test]
fn factored_equals_exact_when_the_belief_stays_a_product() {
    let mut m = model("independent.sp", INDEPENDENT);
    let worst = lockstep(&mut m, 11, 5, 30);
    assert!(worst < 1e-12, "largest marginal difference {worst}");
}

#[test]
fn factored_equals_exact_on_tiger() {
    let mut m = Model::load(&common::project_model("tiger.sp")).unwrap();
    let worst = lockstep(&mut m, 5, 5, 30);
    assert!(worst < 1e-12, "largest marginal difference {worst}");
}

/// Bounds on the coupled chain over these seeds (measured: largest marginal
/// error 0.150, mean 0.0051, the same as the Boyen-Koller projection's to
/// 1e-5: the chain's evidence reaches the neighbours through the current
/// variables' likelihoods).
const COUPLED_MAX: f64 = 0.2;
const COUPLED_MEAN: f64 = 0.01;

#[test]
fn factored_stays_close_to_exact_on_a_coupled_model() {
    let mut m = model("chain.sp", COUPLED);
    let (worst, mean, bk_worst, bk_mean) = lockstep_errors(&mut m, 3, 10, 40);
    println!("factored: max {worst} mean {mean}; BK: max {bk_worst} mean {bk_mean}");
    assert!(worst < COUPLED_MAX, "largest marginal difference {worst}");
    assert!(mean < COUPLED_MEAN, "mean marginal difference {mean}");
    // Not worse than the projection of the exact posterior by more than a
    // tenth of its own error.
    assert!(mean < 1.1 * bk_mean, "{mean} vs BK {bk_mean}");
    // And it is an approximation: the chain's belief is not a product, so a
    // test that expected equality here would be wrong.
    assert!(worst > 1e-6, "{worst}");
}

#[test]
fn an_impossible_observation_is_an_error_not_nan() {
    // `fix` makes m1 up for sure; the sensor of an up machine says `bad` with
    // probability 0.15, so make it certain first.
    let text = COUPLED.replace(
        "dd s1 (m1' (up (o1' (ok (0.85)) (bad (0.15))))",
        "dd s1 (m1' (up (o1' (ok (1.0)) (bad (0.0))))",
    );
    let mut m = model("chain.sp", &text);
    let fplan = FactoredPlan::new(&mut m).unwrap();
    let init = m.init;
    let f = FactoredBelief::from_joint(&mut m, init).unwrap();
    let fix = m.action_index("fix").unwrap();
    match fplan.update(&mut m, &f, fix, &[1, 0, 0]) {
        Err(BeliefError::ImpossibleObservation {
            action,
            observation,
        }) => {
            assert_eq!(action, "fix");
            assert!(observation.contains("o1=bad"), "{observation}");
        }
        other => panic!("expected ImpossibleObservation, got {other:?}"),
    }
    assert!(matches!(
        fplan.update(&mut m, &f, fix, &[0, 0]),
        Err(BeliefError::BadObservation(_))
    ));
    assert!(matches!(
        fplan.update(&mut m, &f, 9, &[0, 0, 0]),
        Err(BeliefError::BadAction(9))
    ));
}

fn solved(m: &mut Model) -> sperseus::policy::PolicyFile {
    perseus::solve(
        m,
        &PerseusOptions::default(),
        &Limits::default(),
        &mut |_| {},
        &mut |_, _| {},
    )
    .unwrap()
    .to_policy(m, vec![])
    .unwrap()
}

#[test]
fn auto_is_exact_on_small_models_and_controllers_agree_on_a_product_model() {
    let mut m = model("independent.sp", INDEPENDENT);
    let p = solved(&mut m);
    let auto = Controller::new(model("independent.sp", INDEPENDENT), &p).unwrap();
    assert_eq!(auto.belief_mode(), BeliefMode::Exact);
    let m2 = model("independent.sp", INDEPENDENT);
    let mut exact = Controller::with_belief(m2, &p, BeliefMode::Exact).unwrap();
    let mut fact = Controller::with_belief(m, &p, BeliefMode::Factored).unwrap();
    assert_eq!(fact.belief_mode(), BeliefMode::Factored);
    let mut rng = StdRng::seed_from_u64(9);
    exact.reset().unwrap();
    fact.reset().unwrap();
    assert!(fact.belief().is_none() && fact.factored_belief().is_some());
    for _ in 0..25 {
        let de = exact.action().unwrap();
        let df = fact.action().unwrap();
        assert_eq!(de.action, df.action);
        assert!((de.value - df.value).abs() < 1e-9, "{de:?} {df:?}");
        let o: Vec<usize> = (0..3).map(|_| rng.gen_range(0..2)).collect();
        exact.observe(&o).unwrap();
        fact.observe(&o).unwrap();
        let (a, b) = (
            exact.belief_marginals().unwrap(),
            fact.belief_marginals().unwrap(),
        );
        for (x, y) in a.iter().zip(&b) {
            for (p, q) in x.iter().zip(y) {
                assert!((p - q).abs() < 1e-12, "{a:?} {b:?}");
            }
        }
    }
    // A known state starts a point mass in both.
    exact.reset_to_state(&[0, 1, 2]).unwrap();
    fact.reset_to_state(&[0, 1, 2]).unwrap();
    assert_eq!(
        exact.belief_marginals().unwrap(),
        fact.belief_marginals().unwrap()
    );
}

#[test]
fn factored_refuses_unobservable_events_and_auto_is_exact_there() {
    let text = "\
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
action look
  pos (move)
  observe det (sensor) endobserve
  cost (pos (left (0)) (right (1)))
endaction
reward (0)
discount 0.9
constraints
  unobservable (det fn)
endconstraints
";
    let mut m = model("tracker.sp", text);
    let p = solved(&mut m);
    match Controller::with_belief(model("tracker.sp", text), &p, BeliefMode::Factored) {
        Err(ControlError::BeliefMode(why)) => {
            assert!(why.contains("unobservable"), "{why}")
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("factored must refuse unobservable events"),
    }
    assert_eq!(
        Controller::new(m, &p).unwrap().belief_mode(),
        BeliefMode::Exact
    );
}

#[test]
fn belief_modes_parse() {
    assert_eq!("exact".parse::<BeliefMode>().unwrap(), BeliefMode::Exact);
    assert_eq!(
        "factored".parse::<BeliefMode>().unwrap(),
        BeliefMode::Factored
    );
    assert_eq!("auto".parse::<BeliefMode>().unwrap(), BeliefMode::Auto);
    assert!("joint".parse::<BeliefMode>().is_err());
    assert_eq!(BeliefMode::default(), BeliefMode::Auto);
}

#[test]
fn cli_belief_option_parses_and_refuses_bad_values() {
    let d = common::temp_dir("factored", "cli");
    let tiger = common::project_model("tiger.sp");
    let pol = d.join("tiger.policy");
    let o = common::sperseus(&[&"solve", &tiger, &"-o", &pol, &"--quiet"]);
    assert!(o.status.success(), "{}", common::text(&o.stderr));
    let run = |mode: &str| {
        common::sperseus(&[
            &"simulate",
            &tiger,
            &pol,
            &"--episodes",
            &"30",
            &"--steps",
            &"20",
            &"--seed",
            &"4",
            &"--json",
            &"--belief",
            &mode,
        ])
    };
    let mut means = Vec::new();
    for mode in ["exact", "factored", "auto"] {
        let o = run(mode);
        assert!(o.status.success(), "{mode}: {}", common::text(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        means.push(j["mean_discounted"].as_f64().unwrap());
    }
    // Tiger has one state variable: factored tracking is exact, so the three
    // runs are the same simulation.
    assert!((means[0] - means[1]).abs() < 1e-9, "{means:?}");
    assert_eq!(means[0], means[2]);
    let o = run("joint");
    assert_eq!(o.status.code(), Some(2));
    let e = common::text(&o.stderr);
    assert!(e.contains("joint") && e.contains("factored"), "{e}");
    // `run` takes it too.
    let o = common::sperseus(&[&"run", &tiger, &pol, &"--belief", &"nope"]);
    assert_eq!(o.status.code(), Some(2));
}
