//! Simulation: sample true states and observations from the model, run a
//! [`Controller`] with exact belief tracking, and collect returns.
//!
//! Every random draw comes from a seeded [`rand::rngs::StdRng`]; episode `e` of a
//! run with seed `S` draws from [`episode_rng`]`(S, e)`, so the same seed gives
//! the same output, and several policies simulated with one seed see the same
//! random numbers episode by episode (common random numbers, as `sperseus
//! evaluate` does). One categorical draw is one `f64` from the generator.
//!
//! Per step: the reward is `R_a(s)` of the model (the expected reward of the
//! action at the true state) plus the IR rewards of the chosen IR values; the next
//! state is drawn from the action's CPTs and the observation from its observation
//! functions at `(s', s)`. MDP policies observe the next state, POMDP policies the
//! observation. Returns are discounted with the model's discount. A finite-horizon
//! policy runs for `min(steps, horizon)` steps.

use add::{AddError, Var};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::model::Model;
use crate::run::belief::Belief;
use crate::run::controller::{ControlError, Controller};
use crate::solve::StopFlag;

/// Errors of a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The controller failed (for example on an observation it finds impossible).
    #[error("{0}")]
    Control(#[from] ControlError),
    /// A diagram operation failed.
    #[error("decision diagram: {0}")]
    Add(#[from] AddError),
    /// A distribution to sample from has no mass.
    #[error("cannot sample {0}: the distribution has no positive mass")]
    NoMass(String),
    /// Writing the trace failed.
    #[error("trace: {0}")]
    Io(#[from] std::io::Error),
}

/// The generator of episode `episode` of a run seeded with `seed`.
pub fn episode_rng(seed: u64, episode: u64) -> StdRng {
    StdRng::seed_from_u64(seed ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Draws an index with probability proportional to `weights` (one `f64` draw).
fn categorical(
    weights: &[f64],
    rng: &mut StdRng,
    what: &dyn Fn() -> String,
) -> Result<usize, SimError> {
    let total: f64 = weights.iter().filter(|w| **w > 0.0).sum();
    let u: f64 = rng.gen::<f64>();
    if !(total > 0.0 && total.is_finite()) {
        return Err(SimError::NoMass(what()));
    }
    let target = u * total;
    let mut acc = 0.0;
    let mut last = 0;
    for (j, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            acc += w;
            last = j;
            if target < acc {
                return Ok(j);
            }
        }
    }
    Ok(last)
}

/// Samples the true process of a model: initial state, transitions,
/// observations and rewards. It holds no diagram handles, so it survives garbage
/// collections of the model's manager.
#[derive(Clone, Debug)]
pub struct World {
    /// `simple_cpt[a][i]`: CPT `i` of action `a` mentions no next variable but
    /// its own, so it can be sampled alone.
    simple_cpt: Vec<Vec<bool>>,
    /// `simple_obs[a][j]`: observation function `j` of action `a` mentions no
    /// observation variable but its own.
    simple_obs: Vec<Vec<bool>>,
}

impl World {
    /// Analyses the model's CPTs and observation functions.
    pub fn new(model: &mut Model) -> Result<World, SimError> {
        let mut simple_cpt = Vec::with_capacity(model.actions.len());
        let mut simple_obs = Vec::with_capacity(model.actions.len());
        let next = model.next_vars();
        let obs = model.observation_vars();
        for a in 0..model.actions.len() {
            let cpts = model.actions[a].cpts.clone();
            let mut sc = Vec::with_capacity(cpts.len());
            for (i, c) in cpts.into_iter().enumerate() {
                let m = model.mgr.support_mask(c)?;
                sc.push(
                    next.iter()
                        .enumerate()
                        .all(|(k, v)| k == i || !m[v.index()]),
                );
            }
            simple_cpt.push(sc);
            let os = model.actions[a].obs.clone();
            let mut so = Vec::with_capacity(os.len());
            for (j, o) in os.into_iter().enumerate() {
                let m = model.mgr.support_mask(o)?;
                so.push(obs.iter().enumerate().all(|(k, v)| k == j || !m[v.index()]));
            }
            simple_obs.push(so);
        }
        Ok(World {
            simple_cpt,
            simple_obs,
        })
    }

    /// Draws a state from the initial belief.
    pub fn initial_state(
        &self,
        model: &mut Model,
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        let cur = model.current_vars();
        let init = model.init;
        sample_joint(model, init, &cur, rng, "the initial state")
    }

    /// Draws a state from the initial belief conditioned on `fixed` (pairs of a
    /// state variable's index and its value index); the fixed variables take
    /// their values without a draw.
    pub fn initial_state_given(
        &self,
        model: &mut Model,
        fixed: &[(usize, usize)],
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        if fixed.is_empty() {
            return self.initial_state(model, rng);
        }
        let at: Vec<(Var, usize)> = fixed
            .iter()
            .map(|&(i, x)| (model.state_vars[i].var, x))
            .collect();
        let init = model.mgr.restrict(model.init, &at)?;
        let free: Vec<usize> = (0..model.state_vars.len())
            .filter(|i| fixed.iter().all(|f| f.0 != *i))
            .collect();
        let vars: Vec<Var> = free.iter().map(|&i| model.state_vars[i].var).collect();
        let drawn = sample_joint(model, init, &vars, rng, "the initial state")?;
        let mut out = vec![0; model.state_vars.len()];
        for &(i, x) in fixed {
            out[i] = x;
        }
        for (&i, x) in free.iter().zip(drawn) {
            out[i] = x;
        }
        Ok(out)
    }

    /// Draws the next state after `action` in `state`.
    pub fn next_state(
        &self,
        model: &mut Model,
        state: &[usize],
        action: usize,
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        self.next_state_with(model, state, action, &[], rng)
    }

    /// Draws the next state after `action` in `state`, with the distribution of
    /// next value of state variable `i` replaced by `replaced[i]` where that is
    /// `Some` (one probability per value: an intervention, which the other
    /// variables' CPTs see through their synchronic arcs). A missing entry
    /// (`replaced` shorter than the state) follows the model.
    pub fn next_state_with(
        &self,
        model: &mut Model,
        state: &[usize],
        action: usize,
        replaced: &[Option<Vec<f64>>],
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        let n = model.state_vars.len();
        let replaced_of = |i: usize| replaced.get(i).and_then(|r| r.as_ref());
        if self.simple_cpt[action].iter().all(|&b| b) {
            let mut assign = vec![0usize; model.mgr.var_count()];
            for (sv, &x) in model.state_vars.iter().zip(state) {
                assign[sv.var.index()] = x;
            }
            let mut out = Vec::with_capacity(n);
            let mut w = Vec::new();
            for i in 0..n {
                let sv = &model.state_vars[i];
                let c = model.actions[action].cpts[i];
                w.clear();
                match replaced_of(i) {
                    Some(p) => w.extend_from_slice(p),
                    None => {
                        for j in 0..sv.values.len() {
                            assign[sv.next.index()] = j;
                            w.push(model.mgr.eval(c, &assign)?);
                        }
                    }
                }
                let j = categorical(&w, rng, &|| format!("state variable `{}`", sv.name))?;
                assign[sv.next.index()] = j;
                out.push(j);
            }
            return Ok(out);
        }
        let fixed: Vec<(Var, usize)> = model
            .state_vars
            .iter()
            .zip(state)
            .map(|(sv, &x)| (sv.var, x))
            .collect();
        let mut joint = model.mgr.one();
        for (i, c) in model.actions[action].cpts.clone().into_iter().enumerate() {
            let r = match replaced_of(i) {
                Some(p) => model.mgr.var_table(model.state_vars[i].next, p)?,
                None => model.mgr.restrict(c, &fixed)?,
            };
            joint = model.mgr.times(joint, r)?;
        }
        let next = model.next_vars();
        sample_joint(model, joint, &next, rng, "the next state")
    }

    /// Draws an observation after `action` led from `state` to `next` (empty for
    /// a model without observation variables).
    pub fn observation(
        &self,
        model: &mut Model,
        state: &[usize],
        next: &[usize],
        action: usize,
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError> {
        let m = model.obs_vars.len();
        if m == 0 {
            return Ok(Vec::new());
        }
        let mut assign = vec![0usize; model.mgr.var_count()];
        for ((sv, &x), &y) in model.state_vars.iter().zip(state).zip(next) {
            assign[sv.var.index()] = x;
            assign[sv.next.index()] = y;
        }
        if self.simple_obs[action].iter().all(|&b| b) {
            let mut out = Vec::with_capacity(m);
            let mut w = Vec::new();
            for j in 0..m {
                let ov = &model.obs_vars[j];
                let o = model.actions[action].obs[j];
                w.clear();
                for k in 0..ov.values.len() {
                    assign[ov.var.index()] = k;
                    w.push(model.mgr.eval(o, &assign)?);
                }
                let k = categorical(&w, rng, &|| format!("observation variable `{}`", ov.name))?;
                assign[ov.var.index()] = k;
                out.push(k);
            }
            return Ok(out);
        }
        let mut fixed: Vec<(Var, usize)> = Vec::new();
        for ((sv, &x), &y) in model.state_vars.iter().zip(state).zip(next) {
            fixed.push((sv.var, x));
            fixed.push((sv.next, y));
        }
        let mut joint = model.mgr.one();
        for o in model.actions[action].obs.clone() {
            let r = model.mgr.restrict(o, &fixed)?;
            joint = model.mgr.times(joint, r)?;
        }
        let ovs = model.observation_vars();
        sample_joint(model, joint, &ovs, rng, "the observation")
    }

    /// The reward of `action` with IR choices `ir` at `state`: `R_a(s)` plus
    /// `rewards_f[ir_f](s)` of every information-reward factor.
    pub fn reward(
        &self,
        model: &Model,
        state: &[usize],
        action: usize,
        ir: &[usize],
    ) -> Result<f64, SimError> {
        let mut assign = vec![0usize; model.mgr.var_count()];
        for (sv, &x) in model.state_vars.iter().zip(state) {
            assign[sv.var.index()] = x;
        }
        let mut r = model.mgr.eval(model.actions[action].reward, &assign)?;
        for (f, &v) in model.ir_factors.iter().zip(ir) {
            r += model.mgr.eval(f.rewards[v], &assign)?;
        }
        Ok(r)
    }
}

/// Draws a joint assignment of `vars` with probability proportional to `f`
/// (which must depend on no other variable), one variable at a time.
fn sample_joint(
    model: &mut Model,
    f: add::Add,
    vars: &[Var],
    rng: &mut StdRng,
    what: &str,
) -> Result<Vec<usize>, SimError> {
    let mut g = f;
    let mut out = Vec::with_capacity(vars.len());
    for (i, &v) in vars.iter().enumerate() {
        let m = model.mgr.sum_out(g, &vars[i + 1..])?;
        let w = model.mgr.to_dense(m, &[v])?;
        let name = model.mgr.var_name(v).to_string();
        let j = categorical(&w, rng, &|| format!("{what} (`{name}`)"))?;
        g = model.mgr.restrict(g, &[(v, j)])?;
        out.push(j);
    }
    Ok(out)
}

/// Options of a simulation.
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// Number of episodes.
    pub episodes: u64,
    /// Steps per episode (a finite-horizon policy stops at its horizon).
    pub steps: u64,
    /// Seed of every random draw.
    pub seed: u64,
}

/// One simulated step, as recorded in a trace.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceStep {
    /// Episode index.
    pub episode: u64,
    /// Step index within the episode.
    pub step: u64,
    /// The true state (value indices).
    pub state: Vec<usize>,
    /// The action taken.
    pub action: usize,
    /// The IR choices.
    pub ir: Vec<usize>,
    /// The observation received after the action (value indices; empty for a
    /// model without observations).
    pub observation: Vec<usize>,
    /// The belief's marginals when the action was chosen.
    pub marginals: Vec<Vec<f64>>,
    /// The reward received.
    pub reward: f64,
    /// Whether the controller received the observation (false for an
    /// observation the model marks unobservable online: the event passed
    /// unseen and the action was held).
    pub perceived: bool,
    /// Whether the model's constraints allowed only the previous action for
    /// this step's decision.
    pub held: bool,
}

/// What a simulation measured.
#[derive(Clone, Debug, PartialEq)]
pub struct SimResult {
    /// Episodes run (all of them, unless [`interrupted`](Self::interrupted)).
    pub episodes: u64,
    /// Episodes asked for ([`SimOptions::episodes`]).
    pub requested: u64,
    /// Whether a stop request ended the simulation before `requested`
    /// episodes (the statistics are those of the `episodes` completed).
    pub interrupted: bool,
    /// Steps per episode (after the horizon cut).
    pub steps: u64,
    /// Discount of the returns (the model's).
    pub discount: f64,
    /// Discounted return of each episode.
    pub discounted: Vec<f64>,
    /// Undiscounted return of each episode.
    pub undiscounted: Vec<f64>,
    /// How often each action was taken.
    pub action_counts: Vec<u64>,
}

/// Mean, sample standard deviation and the 95% confidence half-width
/// (normal approximation, `1.96 sd / sqrt(n)`).
pub fn mean_ci(xs: &[f64]) -> (f64, f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n;
    let sd = if xs.len() > 1 {
        (xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, sd, 1.96 * sd / n.sqrt())
}

impl SimResult {
    /// Mean discounted return.
    pub fn mean_discounted(&self) -> f64 {
        mean_ci(&self.discounted).0
    }

    /// The 95% confidence interval of the mean discounted return.
    pub fn ci95(&self) -> (f64, f64) {
        let (m, _, h) = mean_ci(&self.discounted);
        (m - h, m + h)
    }

    /// Mean undiscounted return.
    pub fn mean_undiscounted(&self) -> f64 {
        mean_ci(&self.undiscounted).0
    }

    /// The summary as JSON: `episodes`, `steps`, `discount`, `mean_discounted`,
    /// `sd_discounted`, `ci95_low`, `ci95_high`, `mean_undiscounted`,
    /// `action_counts` (action name -> count); after a stop request also
    /// `interrupted: true` and `episodes_requested`.
    pub fn to_json(&self, model: &Model) -> serde_json::Value {
        let (m, sd, h) = mean_ci(&self.discounted);
        let counts: serde_json::Map<String, serde_json::Value> = model
            .actions
            .iter()
            .zip(&self.action_counts)
            .map(|(a, &c)| (a.name.clone(), c.into()))
            .collect();
        let mut j = serde_json::json!({
            "episodes": self.episodes,
            "steps": self.steps,
            "discount": self.discount,
            "mean_discounted": num(m),
            "sd_discounted": num(sd),
            "ci95_low": num(m - h),
            "ci95_high": num(m + h),
            "mean_undiscounted": num(self.mean_undiscounted()),
            "action_counts": counts,
        });
        if self.interrupted {
            j["interrupted"] = true.into();
            j["episodes_requested"] = self.requested.into();
        }
        j
    }

    /// A readable summary.
    pub fn to_text(&self, model: &Model) -> String {
        let (m, _, h) = mean_ci(&self.discounted);
        let done = if self.interrupted {
            format!("interrupted: {} of {}", self.episodes, self.requested)
        } else {
            self.episodes.to_string()
        };
        let mut s = format!(
            "{} episodes of {} steps, discount {}\nmean discounted return   {:.4} ± {:.4} (95% CI [{:.4}, {:.4}])\nmean undiscounted return {:.4}\nactions:\n",
            done,
            self.steps,
            self.discount,
            m,
            h,
            m - h,
            m + h,
            self.mean_undiscounted()
        );
        let total: u64 = self.action_counts.iter().sum();
        for (a, &c) in model.actions.iter().zip(&self.action_counts) {
            let pct = if total > 0 {
                100.0 * c as f64 / total as f64
            } else {
                0.0
            };
            s.push_str(&format!("  {:<20} {:>10} ({pct:.1}%)\n", a.name, c));
        }
        s
    }
}

/// A JSON number, or null when not finite.
pub(crate) fn num(x: f64) -> serde_json::Value {
    serde_json::Number::from_f64(x)
        .map(serde_json::Value::Number)
        .unwrap_or(serde_json::Value::Null)
}

/// A receiver of trace steps (see [`simulate`]).
pub type TraceSink<'a> = &'a mut dyn FnMut(&Model, &TraceStep) -> Result<(), SimError>;

/// What a scripted run changes in a simulation (a scenario file,
/// [`crate::run::scenario`]): the true initial state and the robot's initial
/// belief, the true transitions of some variables, and the actions that end an
/// episode.
pub trait Script {
    /// The true initial state of an episode.
    fn initial_state(
        &mut self,
        model: &mut Model,
        world: &World,
        rng: &mut StdRng,
    ) -> Result<Vec<usize>, SimError>;
    /// The controller's initial belief (`None`: the model's initial belief).
    fn initial_belief(&mut self, model: &mut Model) -> Result<Option<Belief>, SimError>;
    /// Per state variable, the distribution of its value at step `step` (drawn
    /// after `action` in `state`, the state of step `step - 1`) where the
    /// script replaces the model's (see [`World::next_state_with`]).
    fn replaced(&self, step: u64, state: &[usize], action: usize) -> Vec<Option<Vec<f64>>>;
    /// Whether the episode ends once `action` has been taken.
    fn ends(&self, action: usize) -> bool;
}

/// Runs `opts.episodes` episodes of the controller's policy. `trace`, when
/// given, receives every step (with the belief's marginals; computing them
/// costs time, so they are only computed for a trace).
pub fn simulate(
    ctrl: &mut Controller,
    opts: &SimOptions,
    trace: Option<TraceSink<'_>>,
) -> Result<SimResult, SimError> {
    simulate_with(ctrl, opts, None, trace)
}

/// [`simulate`] with a [`Script`]: its initial state and belief, its
/// replaced transitions, and episodes that end at its end actions (an episode
/// that ends early has fewer steps; `SimResult::steps` stays the limit).
pub fn simulate_with(
    ctrl: &mut Controller,
    opts: &SimOptions,
    script: Option<&mut dyn Script>,
    trace: Option<TraceSink<'_>>,
) -> Result<SimResult, SimError> {
    simulate_hooked(ctrl, opts, script, trace, SimHooks::default())
}

/// How a caller follows and stops a simulation ([`simulate_hooked`]).
#[derive(Default)]
pub struct SimHooks<'a> {
    /// Checked after every episode: once it is set, the simulation ends with
    /// the episodes completed ([`SimResult::interrupted`]); an episode under
    /// way is finished first, so every statistic is over whole episodes.
    pub stop: Option<&'a StopFlag>,
    /// Called after every episode with the number of episodes completed and
    /// that episode's discounted return (for a progress display).
    pub on_episode: Option<&'a mut dyn FnMut(u64, f64)>,
    /// `Some((k, n))`: run only the episodes whose index is `k` modulo `n`
    /// (one thread's share; the returns are those episodes', in order, and
    /// `SimResult::episodes` counts them). Each episode draws from its own
    /// generator, so the shares of `n` threads together are the whole run.
    pub share: Option<(u64, u64)>,
}

/// [`simulate_with`] with [`SimHooks`]: a progress callback and a stop flag.
pub fn simulate_hooked(
    ctrl: &mut Controller,
    opts: &SimOptions,
    mut script: Option<&mut dyn Script>,
    mut trace: Option<TraceSink<'_>>,
    mut hooks: SimHooks<'_>,
) -> Result<SimResult, SimError> {
    let world = World::new(ctrl.model_mut())?;
    let steps = match ctrl.horizon() {
        Some(h) => opts.steps.min(h as u64),
        None => opts.steps,
    };
    let gamma = ctrl.model().discount;
    let mut res = SimResult {
        episodes: opts.episodes,
        requested: opts.episodes,
        interrupted: false,
        steps,
        discount: gamma,
        // (not more than a million ahead: a huge count, stopped by Ctrl-C,
        // should not reserve memory for episodes it never runs)
        discounted: Vec::with_capacity(opts.episodes.min(1 << 20) as usize),
        undiscounted: Vec::with_capacity(opts.episodes.min(1 << 20) as usize),
        action_counts: vec![0; ctrl.model().actions.len()],
    };
    let (first, stride) = hooks.share.unwrap_or((0, 1));
    let stride = stride.max(1);
    res.episodes = opts.episodes.saturating_sub(first).div_ceil(stride);
    let mine = (first..opts.episodes).step_by(stride as usize);
    for (done, e) in mine.enumerate() {
        if hooks.stop.is_some_and(StopFlag::is_set) {
            res.episodes = done as u64;
            res.interrupted = true;
            break;
        }
        let mut rng = episode_rng(opts.seed, e);
        let mut s = match script.as_mut() {
            Some(sc) => sc.initial_state(ctrl.model_mut(), &world, &mut rng)?,
            None => world.initial_state(ctrl.model_mut(), &mut rng)?,
        };
        let b0 = match script.as_mut() {
            Some(sc) => sc.initial_belief(ctrl.model_mut())?,
            None => None,
        };
        // Values known at start (POMDPX fully observed variables): the
        // agent starts from the initial belief given this episode's.
        let known = if b0.is_none() && !ctrl.is_mdp() {
            ctrl.model_mut().start_given(&s)?
        } else {
            None
        };
        if ctrl.is_mdp() {
            ctrl.reset_to_state(&s)?;
        } else if let Some(b) = b0 {
            ctrl.reset_to_belief(b)?;
        } else if let Some(f) = known {
            let b = Belief::from_add(ctrl.model_mut(), f).map_err(ControlError::from)?;
            ctrl.reset_to_belief(b)?;
        } else {
            ctrl.reset()?;
        }
        let (mut disc, mut total, mut g) = (0.0, 0.0, 1.0);
        // Whether the last observation reached the controller (an action after
        // an unperceived event is held, though the controller cannot know).
        let mut last_perceived = true;
        for t in 0..steps {
            let d = ctrl.action()?;
            let r = world.reward(ctrl.model(), &s, d.action, &d.ir)?;
            res.action_counts[d.action] += 1;
            disc += g * r;
            total += r;
            g *= gamma;
            let marginals = if trace.is_some() {
                ctrl.belief_marginals()?
            } else {
                Vec::new()
            };
            let next = match script.as_ref() {
                Some(sc) => {
                    let r = sc.replaced(t + 1, &s, d.action);
                    world.next_state_with(ctrl.model_mut(), &s, d.action, &r, &mut rng)?
                }
                None => world.next_state(ctrl.model_mut(), &s, d.action, &mut rng)?,
            };
            let o = world.observation(ctrl.model_mut(), &s, &next, d.action, &mut rng)?;
            // Event-driven models: an unobservable observation never reaches the
            // controller, whose action stays as it was.
            let perceived = !ctrl
                .model()
                .constraints
                .as_ref()
                .is_some_and(|c| c.is_unobservable(&o));
            if let Some(tr) = trace.as_mut() {
                tr(
                    ctrl.model(),
                    &TraceStep {
                        episode: e,
                        step: t,
                        state: s.clone(),
                        action: d.action,
                        ir: d.ir.clone(),
                        observation: o.clone(),
                        marginals,
                        reward: r,
                        perceived,
                        held: d.held || !last_perceived,
                    },
                )?;
            }
            last_perceived = perceived;
            if script.as_ref().is_some_and(|sc| sc.ends(d.action)) {
                break;
            }
            if t + 1 < steps {
                if ctrl.is_mdp() && script.is_some() {
                    ctrl.observe_intervened(&next)?;
                } else if ctrl.is_mdp() {
                    ctrl.observe(&next)?;
                } else if perceived {
                    ctrl.observe(&o)?;
                }
            }
            s = next;
        }
        res.discounted.push(disc);
        res.undiscounted.push(total);
        if let Some(f) = hooks.on_episode.as_mut() {
            f(done as u64 + 1, disc);
        }
    }
    Ok(res)
}
