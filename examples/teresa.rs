//! The TERESA comparison (issue 16): three controllers keep the telepresence
//! robot of `spudd_models/teresa.sp` at a social distance and bearing while
//! false positives (a detection jumping to a person behind the robot) are
//! injected into the simulated world.
//!
//! ```text
//! cargo run --release --example teresa -- [--episodes N] [--steps T] [--seed S]
//!     [--fp-rates P,P,...] [--model FILE] [--cc POLICY] [--uc POLICY] [--trace E]
//! ```
//!
//! - **CC-Perseus**: the model solved with its constraints (default options);
//! - **unconstrained, run constrained**: the same model solved with
//!   `ignore_constraints: true` (plain Perseus), executed under the
//!   constraints: the controller never receives the false negative `o_f`, so
//!   its action is held through unperceived events, and it may not choose a
//!   disallowed action;
//! - **reactive**: turns toward the latest perceived detection; when that is
//!   ahead, drives to the social distance. It sees the same detections, never
//!   `o_f` (so its turns, too, go on through missed events).
//!
//! Without `--cc` / `--uc` both policies are solved here (about 15 s);
//! `--trace E` prints episode `E` of every controller step by step. Every
//! episode `e` draws from [`episode_rng`]`(seed, e)`: the same seed gives the
//! same table (the three controllers start each episode from the same
//! generator state).
//!
//! The world is the model's own process ([`World`]: true states and
//! observations sampled from the model) plus injected false positives: before
//! each event, with probability `P` (`--fp-rates`), the event is instead a
//! false positive of the kind the thesis describes: no state change, and a
//! detection of a person behind the robot (`ob` = `behindL` or `behindR`, 50/50;
//! `od` = the target's true distance). So the world's false-positive rate is at
//! or above the model's (`P = 0`: the model's own).
//!
//! Measured per episode, as sums over its steps: the social cost (the model's
//! state cost, its adjunct `socialCost`), the model cost (minus the reward:
//! the social cost plus the movement costs), the fraction of steps at the
//! correct position (social distance, |bearing| <= 10 degrees), and turn-aways
//! caused by false positives: decisions right after a perceived false
//! positive (an event with no state change) that start a turn toward its
//! detection and away from the target (a turn that increases |bearing|, or any
//! turn while the target is ahead).

use std::process::ExitCode;

use rand::rngs::StdRng;
use rand::Rng;
use sperseus::policy::PolicyFile;
use sperseus::run::simulate::{episode_rng, mean_ci, World};
use sperseus::run::Controller;
use sperseus::solve::perseus::{self, PerseusOptions};
use sperseus::solve::Limits;
use sperseus::Model;

/// Errors of the comparison.
pub type Error = Box<dyn std::error::Error>;

/// The TERESA model of the project.
pub const DEFAULT_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/spudd_models/teresa.sp");

/// The indices of the TERESA model's names the comparison relies on.
pub struct Names {
    /// State variables.
    pub dist: usize,
    pub bearing: usize,
    /// The bearing value `ahead`; larger indices are to the left.
    pub ahead: usize,
    /// The detection `ahead` (a value of `ob`, in the same order).
    pub ob_ahead: usize,
    /// The detections `behindR` and `behindL` (values of `ob`).
    pub behind: (usize, usize),
    /// Values of `dist`.
    pub personal: usize,
    pub social: usize,
    pub public: usize,
    /// Actions.
    pub stay: usize,
    pub turn_left: usize,
    pub turn_right: usize,
    pub forward: usize,
    pub backward: usize,
    /// Observation variables.
    pub ob: usize,
    pub od: usize,
    /// The value of `od` that reads each value of `dist` (by name), and
    /// those that read `personal` and `public`.
    pub od_of_dist: Vec<usize>,
    pub od_personal: usize,
    pub od_public: usize,
}

impl Names {
    /// Finds the names in `m`.
    pub fn of(m: &Model) -> Result<Names, String> {
        let sv = |n: &str| {
            m.state_vars
                .iter()
                .position(|v| v.name == n)
                .ok_or(format!("no state variable `{n}`"))
        };
        let ov = |n: &str| {
            m.obs_vars
                .iter()
                .position(|v| v.name == n)
                .ok_or(format!("no observation variable `{n}`"))
        };
        let find = |values: &[String], n: &str| {
            values
                .iter()
                .position(|v| v == n)
                .ok_or(format!("no value `{n}`"))
        };
        let act = |n: &str| {
            m.actions
                .iter()
                .position(|a| a.name == n)
                .ok_or(format!("no action `{n}`"))
        };
        let (dist, bearing, ob, od) = (sv("dist")?, sv("bearing")?, ov("ob")?, ov("od")?);
        let (dv, bv, obv, odv) = (
            &m.state_vars[dist].values,
            &m.state_vars[bearing].values,
            &m.obs_vars[ob].values,
            &m.obs_vars[od].values,
        );
        let od_of_dist = dv
            .iter()
            .map(|d| find(odv, d))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Names {
            dist,
            bearing,
            ahead: find(bv, "ahead")?,
            ob_ahead: find(obv, "ahead")?,
            behind: (find(obv, "behindR")?, find(obv, "behindL")?),
            personal: find(dv, "personal")?,
            social: find(dv, "social")?,
            public: find(dv, "public")?,
            stay: act("stay")?,
            turn_left: act("turnLeft")?,
            turn_right: act("turnRight")?,
            forward: act("forward")?,
            backward: act("backward")?,
            ob,
            od,
            od_of_dist,
            od_personal: find(odv, "personal")?,
            od_public: find(odv, "public")?,
        })
    }

    /// Whether `action` turns away from a target at bearing index `b`
    /// (turnLeft makes the target appear further right).
    pub fn turns_away(&self, action: usize, b: usize) -> bool {
        (action == self.turn_left && b <= self.ahead)
            || (action == self.turn_right && b >= self.ahead)
    }

    /// The turn toward a detection (a value of `ob`), if it is not ahead.
    pub fn toward(&self, ob: usize) -> Option<usize> {
        match ob.cmp(&self.ob_ahead) {
            std::cmp::Ordering::Greater => Some(self.turn_left),
            std::cmp::Ordering::Less => Some(self.turn_right),
            std::cmp::Ordering::Equal => None,
        }
    }

    /// Social distance and |bearing| <= 10 degrees.
    pub fn correct(&self, s: &[usize]) -> bool {
        s[self.dist] == self.social && s[self.bearing].abs_diff(self.ahead) <= 1
    }
}

/// The model's state cost (its adjunct `socialCost`) at `s`.
pub fn social_cost(m: &Model, s: &[usize]) -> Result<f64, Error> {
    let dd = m
        .adjuncts
        .iter()
        .find(|(name, _)| name == "socialCost")
        .ok_or("the model has no adjunct `socialCost`")?
        .1;
    let mut assign = vec![0usize; m.mgr.var_count()];
    for (v, &x) in m.state_vars.iter().zip(s) {
        assign[v.var.index()] = x;
    }
    Ok(m.mgr.eval(dd, &assign)?)
}

/// A controller under comparison.
pub enum Agent {
    /// A policy run by the library's controller (which enforces the model's
    /// constraints).
    Policy(Box<Controller>),
    /// Turns toward the latest perceived detection; when that is ahead,
    /// drives to the social distance.
    Reactive {
        /// The latest perceived `(ob, od)`.
        last: Option<(usize, usize)>,
    },
}

impl Agent {
    /// The reactive controller.
    pub fn reactive() -> Agent {
        Agent::Reactive { last: None }
    }

    fn reset(&mut self) -> Result<(), Error> {
        match self {
            Agent::Policy(c) => c.reset()?,
            Agent::Reactive { last } => *last = None,
        }
        Ok(())
    }

    fn action(&mut self, n: &Names) -> Result<usize, Error> {
        Ok(match self {
            Agent::Policy(c) => c.action()?.action,
            Agent::Reactive { last } => match *last {
                None => n.stay,
                Some((ob, od)) => match n.toward(ob) {
                    Some(turn) => turn,
                    None if od == n.od_public => n.forward,
                    None if od == n.od_personal => n.backward,
                    None => n.stay,
                },
            },
        })
    }

    fn observe(&mut self, n: &Names, o: &[usize]) -> Result<(), Error> {
        match self {
            Agent::Policy(c) => c.observe(o)?,
            Agent::Reactive { last } => *last = Some((o[n.ob], o[n.od])),
        }
        Ok(())
    }
}

/// The action of a policy at every known state (a point belief), as a grid:
/// one row per distance, one column per bearing.
pub fn policy_grid(c: &mut Controller, n: &Names) -> Result<String, Error> {
    let m = c.model();
    let (dists, bearings) = (
        m.state_vars[n.dist].values.clone(),
        m.state_vars[n.bearing].values.clone(),
    );
    let names: Vec<String> = m.actions.iter().map(|a| a.name.clone()).collect();
    let mut out = format!("{:>9} |", "");
    for b in &bearings {
        out.push_str(&format!(" {b:>9}"));
    }
    out.push('\n');
    for (d, dn) in dists.iter().enumerate() {
        out.push_str(&format!("{dn:>9} |"));
        for b in 0..bearings.len() {
            let mut s = vec![0; 2];
            s[n.dist] = d;
            s[n.bearing] = b;
            c.reset_to_state(&s)?;
            let a = c.action()?.action;
            out.push_str(&format!(" {:>9}", names[a]));
        }
        out.push('\n');
    }
    Ok(out)
}

/// Per-episode measurements of one controller.
#[derive(Debug, Default)]
pub struct Stats {
    /// Social cost (the model's state cost), summed over the steps.
    pub cost: Vec<f64>,
    /// Minus the reward (social and movement costs), summed over the steps.
    pub total: Vec<f64>,
    /// Fraction of the steps at the correct position.
    pub correct: Vec<f64>,
    /// Turn-aways caused by false positives.
    pub turn_aways: Vec<f64>,
    /// Perceived false positives (events without a state change).
    pub false_positives: Vec<f64>,
    /// Events the controller did not perceive (`o_f`).
    pub unperceived: Vec<f64>,
}

/// How to run the episodes.
#[derive(Clone, Copy, Debug)]
pub struct Run {
    pub episodes: u64,
    /// Events per episode.
    pub steps: u64,
    pub seed: u64,
    /// Probability that an event is an injected false positive.
    pub fp_rate: f64,
    /// An episode to print step by step.
    pub trace: Option<u64>,
}

/// Runs the episodes of `agent` in the world of `model` (a copy of the model
/// of its own, not a controller's), with injected false positives.
pub fn run_agent(model: &mut Model, agent: &mut Agent, n: &Names, r: Run) -> Result<Stats, Error> {
    let world = World::new(model)?;
    let mut st = Stats::default();
    for e in 0..r.episodes {
        let mut rng: StdRng = episode_rng(r.seed, e);
        let mut s = world.initial_state(model, &mut rng)?;
        agent.reset()?;
        let (mut cost, mut total, mut correct) = (0.0, 0.0, 0u64);
        let (mut away, mut fps, mut unseen) = (0u64, 0u64, 0u64);
        // After a perceived false positive: the turn toward its detection.
        let mut fp_turn: Option<usize> = None;
        let mut prev: Option<usize> = None;
        for t in 0..r.steps {
            let a = agent.action(n)?;
            cost += social_cost(model, &s)?;
            total -= world.reward(model, &s, a, &[])?;
            correct += n.correct(&s) as u64;
            let turned_away = fp_turn
                .is_some_and(|turn| prev != Some(a) && a == turn && n.turns_away(a, s[n.bearing]));
            away += turned_away as u64;
            let (next, o) = if rng.gen::<f64>() < r.fp_rate {
                // An injected false positive: nothing changes, and a person
                // behind the robot is detected on one side.
                let mut o = vec![0; 2];
                o[n.ob] = if rng.gen::<bool>() {
                    n.behind.0
                } else {
                    n.behind.1
                };
                o[n.od] = n.od_of_dist[s[n.dist]];
                (s.clone(), o)
            } else {
                let next = world.next_state(model, &s, a, &mut rng)?;
                let o = world.observation(model, &s, &next, a, &mut rng)?;
                (next, o)
            };
            let perceived = !model
                .constraints
                .as_ref()
                .is_some_and(|c| c.is_unobservable(&o));
            let fp = perceived && next == s;
            if perceived {
                agent.observe(n, &o)?;
            } else {
                unseen += 1;
            }
            if r.trace == Some(e) {
                let sv = |i: usize, x: usize| model.state_vars[i].values[x].as_str();
                let ov = |j: usize| model.obs_vars[j].values[o[j]].as_str();
                println!(
                    "  {t:>3} {:>8} {:>5} {:>9}{} -> {}{}",
                    sv(n.dist, s[n.dist]),
                    sv(n.bearing, s[n.bearing]),
                    model.actions[a].name,
                    if turned_away { " (turn-away)" } else { "" },
                    if perceived {
                        format!("{} {}", ov(n.ob), ov(n.od))
                    } else {
                        "unperceived".to_string()
                    },
                    if fp { " (false positive)" } else { "" },
                );
            }
            fps += fp as u64;
            fp_turn = if fp { n.toward(o[n.ob]) } else { None };
            prev = Some(a);
            s = next;
        }
        st.cost.push(cost);
        st.total.push(total);
        st.correct.push(correct as f64 / r.steps as f64);
        st.turn_aways.push(away as f64);
        st.false_positives.push(fps as f64);
        st.unperceived.push(unseen as f64);
    }
    Ok(st)
}

/// Solves the model at `path` with default options, with its constraints or
/// without (`ignore_constraints`): the policy, `V(b0)` and the seconds taken.
pub fn solve(path: &str, ignore_constraints: bool) -> Result<(PolicyFile, f64, f64), Error> {
    let mut m = Model::load(path.as_ref()).map_err(|d| d.render())?;
    let opts = PerseusOptions {
        ignore_constraints,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let sol = perseus::solve(
        &mut m,
        &opts,
        &Limits::default(),
        &mut |_| {},
        &mut |_, _| {},
    )?;
    let secs = t.elapsed().as_secs_f64();
    let options = if ignore_constraints {
        vec![("ignore_constraints".to_string(), "true".to_string())]
    } else {
        Vec::new()
    };
    Ok((sol.to_policy(&m, options)?, sol.initial_value, secs))
}

/// The three controllers of the comparison, named, for the model at `path`.
pub fn agents(
    path: &str,
    cc: &PolicyFile,
    uc: &PolicyFile,
) -> Result<Vec<(&'static str, Agent)>, Error> {
    let load = || Model::load(path.as_ref()).map_err(|d| d.render());
    Ok(vec![
        (
            "CC-Perseus",
            Agent::Policy(Box::new(Controller::new(load()?, cc)?)),
        ),
        (
            "unconstrained, run constrained",
            Agent::Policy(Box::new(Controller::new(load()?, uc)?)),
        ),
        ("reactive (latest detection)", Agent::reactive()),
    ])
}

struct Args {
    run: Run,
    fp_rates: Vec<f64>,
    model: String,
    cc: Option<String>,
    uc: Option<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        run: Run {
            episodes: 200,
            steps: 100,
            seed: 1,
            fp_rate: 0.0,
            trace: None,
        },
        fp_rates: vec![0.0, 0.1, 0.2],
        model: DEFAULT_MODEL.to_string(),
        cc: None,
        uc: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        let bad = |e: &dyn std::fmt::Display| format!("{flag}: {e}");
        match flag.as_str() {
            "--episodes" => a.run.episodes = value()?.parse().map_err(|e| bad(&e))?,
            "--steps" => a.run.steps = value()?.parse().map_err(|e| bad(&e))?,
            "--seed" => a.run.seed = value()?.parse().map_err(|e| bad(&e))?,
            "--trace" => a.run.trace = Some(value()?.parse().map_err(|e| bad(&e))?),
            "--fp-rates" => {
                a.fp_rates = value()?
                    .split(',')
                    .map(|x| x.trim().parse::<f64>().map_err(|e| bad(&e)))
                    .collect::<Result<_, _>>()?;
                if a.fp_rates.iter().any(|p| !(0.0..=1.0).contains(p)) {
                    return Err("--fp-rates: rates are probabilities in [0, 1]".into());
                }
            }
            "--model" => a.model = value()?,
            "--cc" => a.cc = Some(value()?),
            "--uc" => a.uc = Some(value()?),
            _ => return Err(format!("unknown argument `{flag}`")),
        }
    }
    if a.run.steps == 0 {
        return Err("--steps: at least 1".into());
    }
    Ok(a)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!(
                "error: {e}\nusage: teresa [--episodes N] [--steps T] [--seed S] [--fp-rates P,...] \
                 [--model FILE] [--cc POLICY] [--uc POLICY] [--trace E]"
            );
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The policy file given, or the model solved here.
fn policy(
    given: &Option<String>,
    model: &str,
    ignore: bool,
    what: &str,
) -> Result<PolicyFile, Error> {
    Ok(match given {
        Some(p) => PolicyFile::read(p.as_ref())?,
        None => {
            let (f, v0, secs) = solve(model, ignore)?;
            println!("{what}: solved in {secs:.1} s, V(b0) = {v0:.4}");
            f
        }
    })
}

fn run(args: &Args) -> Result<(), Error> {
    let cc = policy(&args.cc, &args.model, false, "CC-Perseus")?;
    let uc = policy(
        &args.uc,
        &args.model,
        true,
        "Perseus without the constraints",
    )?;
    let mut world = Model::load(args.model.as_ref()).map_err(|d| d.render())?;
    let n = Names::of(&world)?;
    let mut agents = agents(&args.model, &cc, &uc)?;
    println!();
    for (name, agent) in agents.iter_mut() {
        if let Agent::Policy(c) = agent {
            println!(
                "{name}: the action at each known state\n{}",
                policy_grid(c, &n)?
            );
        }
    }
    let r = args.run;
    println!(
        "{} episodes of {} events, seed {}; mean per episode ± 95% CI half-width\n",
        r.episodes, r.steps, r.seed
    );
    println!(
        "| injected FP rate | controller | social cost | model cost | correct position | FP turn-aways | FPs perceived | unperceived events |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for &p in &args.fp_rates {
        for (name, agent) in agents.iter_mut() {
            if r.trace.is_some() {
                println!("{name}, injected FP rate {p}:");
            }
            let st = run_agent(&mut world, agent, &n, Run { fp_rate: p, ..r })?;
            let f = |xs: &[f64], digits: usize| {
                let (m, _, h) = mean_ci(xs);
                format!("{m:.digits$} ± {h:.digits$}")
            };
            let (c, _, ch) = mean_ci(&st.correct);
            println!(
                "| {p} | {name} | {} | {} | {:.1}% ± {:.1} | {} | {} | {} |",
                f(&st.cost, 2),
                f(&st.total, 2),
                100.0 * c,
                100.0 * ch,
                f(&st.turn_aways, 2),
                f(&st.false_positives, 1),
                f(&st.unperceived, 1),
            );
        }
    }
    Ok(())
}
