//! The model summary of `sperseus info`: a serialisable [`Info`] and its text form.

use std::fmt::Write;

use serde::Serialize;

use crate::model::Model;
use crate::solve::reach::{Reachable, REACH_BUDGET};

/// A variable and its values.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VarSummary {
    /// Name.
    pub name: String,
    /// Value names.
    pub values: Vec<String>,
}

/// Sizes of one action's diagrams (node counts: internal nodes plus leaves).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionSummary {
    /// Action name.
    pub name: String,
    /// Node count of each CPT, in state-variable order.
    pub cpt_nodes: Vec<usize>,
    /// Node count of each observation function.
    pub observation_nodes: Vec<usize>,
    /// Node count of the expected reward.
    pub reward_nodes: usize,
    /// Distinct nodes of all of the action's diagrams together.
    pub total_nodes: usize,
}

/// An information-reward factor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IrSummary {
    /// Name.
    pub name: String,
    /// Values.
    pub values: Vec<String>,
    /// Node count of each value's reward.
    pub reward_nodes: Vec<usize>,
}

/// What `sperseus info` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Info {
    /// The model file.
    pub file: String,
    /// `MDP`, `POMDP` or `POMDP-IR`.
    pub kind: String,
    /// State variables.
    pub state_vars: Vec<VarSummary>,
    /// Number of states.
    pub states: u128,
    /// Observation variables.
    pub observation_vars: Vec<VarSummary>,
    /// Number of joint observations (1 for an MDP).
    pub joint_observations: u128,
    /// Actions with their diagram sizes.
    pub actions: Vec<ActionSummary>,
    /// Information-reward factors.
    pub ir_factors: Vec<IrSummary>,
    /// Discount factor.
    pub discount: f64,
    /// Finite horizon, if any.
    pub horizon: Option<u32>,
    /// Tolerance in force.
    pub tolerance: f64,
    /// Whether the file gave the tolerance (else it is format.md's default).
    pub tolerance_given: bool,
    /// Node count of the initial belief.
    pub init_nodes: usize,
    /// Smallest and largest expected immediate reward over actions and states.
    pub reward_range: (f64, f64),
    /// Warnings of loading, as `file:line:column: message`.
    pub warnings: Vec<String>,
    /// The model fingerprint.
    pub fingerprint: String,
    /// With `info --reachable`: the states reachable from the initial state.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reachable: Option<ReachSummary>,
    /// Whether some observation function depends on the current state too,
    /// `O(o | s, s', a)` (event-driven models).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub observations_on_transitions: bool,
    /// Action constraints, as statements of the `constraints` block.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<String>,
    /// The restricted sets of allowed actions `C(a, o)` that occur (action
    /// names), which a constraint-compliant solve keeps a vector for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub restricted_sets: Vec<Vec<String>>,
    /// State variables whose value the agent knows at step 0
    /// ([`Model::known_at_start`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub known_at_start: Vec<String>,
}

/// The states reachable from the initial state ([`crate::solve::reach`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReachSummary {
    /// How many (within the horizon, if any); `None` when not computed
    /// within [`REACH_BUDGET`] node constructions.
    pub states: Option<f64>,
    /// Steps of the last layer computed.
    pub steps: usize,
    /// Whether that layer is closed (nothing new is reachable later).
    pub closed: bool,
}

impl Info {
    /// Adds the states reachable from the initial state (within the horizon),
    /// unless they take more than [`REACH_BUDGET`] node constructions (what
    /// `solve --reachable` allows them).
    pub fn with_reachable(mut self, model: &mut Model) -> add::AddResult<Info> {
        let steps = model.horizon.map(|h| h.saturating_sub(1) as usize);
        self.reachable = match Reachable::compute(model, steps, Some(REACH_BUDGET)) {
            Ok(r) => Some(ReachSummary {
                states: Some(r.states),
                steps: r.layers.len() - 1,
                closed: r.closed,
            }),
            Err(add::AddError::BuildLimit { .. }) => Some(ReachSummary {
                states: None,
                steps: 0,
                closed: false,
            }),
            Err(e) => return Err(e),
        };
        Ok(self)
    }

    /// Summarises a compiled model.
    pub fn of(model: &mut Model) -> add::AddResult<Info> {
        let states = model.state_count();
        let joint_observations = model.joint_observation_count();
        let m = &mut model.mgr;
        let mut actions = Vec::with_capacity(model.actions.len());
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for a in &model.actions {
            let cpt_nodes = a
                .cpts
                .iter()
                .map(|&f| m.node_count(f))
                .collect::<Result<_, _>>()?;
            let observation_nodes = a
                .obs
                .iter()
                .map(|&f| m.node_count(f))
                .collect::<Result<_, _>>()?;
            let mut all = a.cpts.clone();
            all.extend_from_slice(&a.obs);
            all.push(a.reward);
            lo = lo.min(m.leaf_min(a.reward)?);
            hi = hi.max(m.leaf_max(a.reward)?);
            actions.push(ActionSummary {
                name: a.name.clone(),
                cpt_nodes,
                observation_nodes,
                reward_nodes: m.node_count(a.reward)?,
                total_nodes: m.node_count_many(&all)?,
            });
        }
        let ir_factors = model
            .ir_factors
            .iter()
            .map(|f| {
                Ok(IrSummary {
                    name: f.name.clone(),
                    values: f.values.clone(),
                    reward_nodes: f
                        .rewards
                        .iter()
                        .map(|&r| m.node_count(r))
                        .collect::<Result<_, _>>()?,
                })
            })
            .collect::<add::AddResult<Vec<_>>>()?;
        // O(o | s, s', a): an observation function that mentions a current
        // state variable.
        let mut on_transitions = false;
        for a in &model.actions {
            for &o in &a.obs {
                let sup = m.support_mask(o)?;
                on_transitions |= model.state_vars.iter().any(|v| sup[v.var.index()]);
            }
        }
        let restricted_sets = match &model.constraints {
            Some(c) => c
                .required
                .iter()
                .map(|s| s.iter().map(|&a| model.actions[a].name.clone()).collect())
                .collect(),
            None => Vec::new(),
        };
        let kind = if !model.obs_vars.is_empty() {
            if model.ir_factors.is_empty() {
                "POMDP"
            } else {
                "POMDP-IR"
            }
        } else {
            "MDP"
        };
        Ok(Info {
            file: model.file.clone(),
            kind: kind.to_string(),
            state_vars: model
                .state_vars
                .iter()
                .map(|v| VarSummary {
                    name: v.name.clone(),
                    values: v.values.clone(),
                })
                .collect(),
            states,
            observation_vars: model
                .obs_vars
                .iter()
                .map(|v| VarSummary {
                    name: v.name.clone(),
                    values: v.values.clone(),
                })
                .collect(),
            joint_observations,
            actions,
            ir_factors,
            discount: model.discount,
            horizon: model.horizon,
            tolerance: model.tolerance,
            tolerance_given: model.tolerance_given,
            init_nodes: m.node_count(model.init)?,
            reward_range: (lo, hi),
            warnings: model
                .warnings
                .iter()
                .map(|w| format!("{}:{}:{}: {}", w.file, w.line, w.column, w.message))
                .collect(),
            fingerprint: model.fingerprint.clone(),
            reachable: None,
            observations_on_transitions: on_transitions,
            constraints: model.constraint_statements(),
            restricted_sets,
            known_at_start: model
                .known_at_start
                .iter()
                .map(|&i| model.state_vars[i].name.clone())
                .collect(),
        })
    }

    /// The readable multi-line form.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{} ({})", self.file, self.kind);
        let _ = writeln!(
            s,
            "  states: {} over {} variables",
            self.states,
            self.state_vars.len()
        );
        for v in &self.state_vars {
            let _ = writeln!(
                s,
                "    {} ({}): {}",
                v.name,
                v.values.len(),
                v.values.join(" ")
            );
        }
        if !self.observation_vars.is_empty() {
            let _ = writeln!(
                s,
                "  joint observations: {} over {} variables",
                self.joint_observations,
                self.observation_vars.len()
            );
            for v in &self.observation_vars {
                let _ = writeln!(
                    s,
                    "    {} ({}): {}",
                    v.name,
                    v.values.len(),
                    v.values.join(" ")
                );
            }
        }
        let _ = writeln!(s, "  actions: {}", self.actions.len());
        for a in &self.actions {
            let cpt: usize = a.cpt_nodes.iter().sum();
            let obs: usize = a.observation_nodes.iter().sum();
            let _ = writeln!(
                s,
                "    {}: CPT nodes {}, observation nodes {}, reward nodes {}, shared total {}",
                a.name, cpt, obs, a.reward_nodes, a.total_nodes
            );
        }
        for f in &self.ir_factors {
            let _ = writeln!(s, "  IR factor {}: values {}", f.name, f.values.join(" "));
        }
        if self.observations_on_transitions {
            let _ = writeln!(
                s,
                "  observation functions depend on the transition: O(o | s, s', a)"
            );
        }
        if !self.constraints.is_empty() {
            let _ = writeln!(s, "  action constraints:");
            for c in &self.constraints {
                let _ = writeln!(s, "    {c}");
            }
            let sets: Vec<String> = self
                .restricted_sets
                .iter()
                .map(|l| format!("{{{}}}", l.join(", ")))
                .collect();
            let _ = writeln!(s, "    restricted allowed sets: {}", sets.join(" "));
        }
        let _ = writeln!(s, "  discount: {}", self.discount);
        match self.horizon {
            Some(h) => {
                let _ = writeln!(s, "  horizon: {h}");
            }
            None => {
                let _ = writeln!(s, "  horizon: infinite");
            }
        }
        let _ = writeln!(
            s,
            "  tolerance: {}{}",
            self.tolerance,
            if self.tolerance_given {
                ""
            } else {
                " (default)"
            }
        );
        let _ = writeln!(
            s,
            "  expected reward range: [{}, {}]",
            self.reward_range.0, self.reward_range.1
        );
        let _ = writeln!(s, "  fingerprint: {}", self.fingerprint);
        match &self.reachable {
            Some(ReachSummary {
                states: Some(n),
                closed,
                steps,
            }) => {
                let _ = writeln!(
                    s,
                    "  reachable from the initial state: {n} states, {} after {steps} steps",
                    if *closed { "closed" } else { "the horizon" },
                );
            }
            Some(_) => {
                let _ = writeln!(
                    s,
                    "  reachable from the initial state: not computed within \
                     {REACH_BUDGET} node constructions"
                );
            }
            None => {}
        }
        if !self.known_at_start.is_empty() {
            let _ = writeln!(
                s,
                "  known at step 0: {} (fully observed; the start is the initial belief given \
                 their values, as in SARSOP's MOMDPs)",
                self.known_at_start.join(", ")
            );
        }
        if self.warnings.is_empty() {
            let _ = writeln!(s, "  warnings: none");
        } else {
            let _ = writeln!(s, "  warnings: {}", self.warnings.len());
            for w in &self.warnings {
                let _ = writeln!(s, "    {w}");
            }
        }
        s
    }
}
