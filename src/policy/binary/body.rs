//! The policy body in a binary file: steps that repeat an earlier step are
//! stored as a reference to it, and the table's roots are left out when they
//! are what the writers make (one per diagram, in body order).
//!
//! `PolicyFile::for_mdp` and `for_vectors` export one root per diagram the
//! body mentions, in order (per step the value, then the policy; per vector
//! the alpha, then its strategy). Such a body is stored with
//! [`Roots::Sequential`]: each reference is the diagram's table entry, and the
//! roots are rebuilt on load. Any other body ([`Roots::Explicit`]) keeps the
//! roots and refers to them by index, as the text form does.

use std::collections::HashMap;
use std::hash::Hash;

use add::PackedTable;
use serde::{Deserialize, Serialize};

use crate::policy::{AlphaVector, MdpStep, PolicyBody};

/// How the body refers to diagrams.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Roots {
    /// References are table entries; the roots are one per reference, in
    /// body order.
    Sequential,
    /// The roots as listed; references are indices into them.
    Explicit(Vec<u32>),
}

/// One step: its content, or "the same as step `k`" (an earlier one).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Step<T> {
    /// The step's content.
    New(T),
    /// Identical to the earlier step of this index.
    Same(u32),
}

/// An MDP step.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MdpStepBin {
    /// The value diagram, if kept.
    pub value: Option<u32>,
    /// The policy diagram.
    pub policy: u32,
}

/// An alpha vector.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct VectorBin {
    /// The vector's diagram.
    pub root: u32,
    /// The action.
    pub action: u64,
    /// Information-reward choices.
    pub ir: Vec<u64>,
    /// The observation strategy's diagram.
    pub strategy: Option<u32>,
}

/// The body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum BodyBin {
    /// MDP steps.
    Mdp(Vec<Step<MdpStepBin>>),
    /// POMDP vector sets.
    Pomdp(Vec<Step<Vec<VectorBin>>>),
}

/// Every diagram reference of the body, in order.
fn references(body: &PolicyBody) -> Vec<u32> {
    let mut out = Vec::new();
    match body {
        PolicyBody::Mdp { steps } => {
            for s in steps {
                let MdpStep { value, policy } = s;
                out.extend(value);
                out.push(*policy);
            }
        }
        PolicyBody::Pomdp { steps } => {
            for v in steps.iter().flatten() {
                let AlphaVector {
                    root,
                    action: _,
                    ir: _,
                    strategy,
                } = v;
                out.push(*root);
                out.extend(strategy);
            }
        }
    }
    out
}

/// Replaces each step equal to an earlier one by a reference to the first.
fn dedup<T: Clone + Eq + Hash>(steps: Vec<T>) -> Vec<Step<T>> {
    let mut first: HashMap<T, u32> = HashMap::new();
    steps
        .into_iter()
        .enumerate()
        .map(|(t, s)| match first.get(&s) {
            Some(&k) => Step::Same(k),
            None => {
                first.insert(s.clone(), t as u32);
                Step::New(s)
            }
        })
        .collect()
}

/// Encodes `body`, whose references point into `roots`.
pub fn encode(body: &PolicyBody, roots: &[u32]) -> (Roots, BodyBin) {
    let refs = references(body);
    let sequential = refs.len() == roots.len() && refs.iter().zip(0..).all(|(&r, i)| r == i);
    let (layout, map): (Roots, Box<dyn Fn(u32) -> u32>) = if sequential {
        (Roots::Sequential, Box::new(|r| roots[r as usize]))
    } else {
        (Roots::Explicit(roots.to_vec()), Box::new(|r| r))
    };
    let body = match body {
        PolicyBody::Mdp { steps } => BodyBin::Mdp(dedup(
            steps
                .iter()
                .map(|s| MdpStepBin {
                    value: s.value.map(&map),
                    policy: map(s.policy),
                })
                .collect(),
        )),
        PolicyBody::Pomdp { steps } => BodyBin::Pomdp(dedup(
            steps
                .iter()
                .map(|set| {
                    set.iter()
                        .map(|v| VectorBin {
                            root: map(v.root),
                            action: v.action as u64,
                            ir: v.ir.iter().map(|&x| x as u64).collect(),
                            strategy: v.strategy.map(&map),
                        })
                        .collect()
                })
                .collect(),
        )),
    };
    (layout, body)
}

/// The steps with every [`Step::Same`] replaced by the content it refers to;
/// `size` measures a step, and the expanded steps may not exceed `budget`.
fn expand<T: Clone>(
    steps: Vec<Step<T>>,
    size: impl Fn(&T) -> usize,
    budget: usize,
) -> Result<Vec<T>, String> {
    let mut out: Vec<T> = Vec::new();
    let mut total = 0usize;
    for (t, s) in steps.into_iter().enumerate() {
        let content = match s {
            Step::New(c) => c,
            Step::Same(k) => out
                .get(k as usize)
                .cloned()
                .ok_or_else(|| format!("step {t} repeats step {k}, which is not an earlier one"))?,
        };
        total = total.saturating_add(size(&content).max(1));
        if total > budget {
            return Err(format!(
                "its repeated steps expand to more than {budget} vectors, IR choices or steps"
            ));
        }
        out.push(content);
    }
    Ok(out)
}

/// What expanding a vector set costs: its vectors and their IR choices (a
/// repeated step copies both, and the choices' number comes from the file).
fn set_cost(set: &[VectorBin]) -> usize {
    set.iter().map(|v| v.ir.len().saturating_add(1)).sum()
}

/// How many vectors (or MDP steps) a body read from `payload_len` bytes may
/// expand to: repeated steps cost a few bytes each but are expanded in
/// memory, so a small corrupt file could otherwise ask for any amount.
pub fn expansion_budget(payload_len: usize) -> usize {
    payload_len.saturating_mul(64).saturating_add(1 << 22)
}

fn usize_of(x: u64, what: &str) -> Result<usize, String> {
    usize::try_from(x).map_err(|_| format!("{what} {x} is out of range"))
}

/// Decodes the body, adding the roots to `table`.
pub fn decode(
    layout: Roots,
    body: BodyBin,
    table: &mut PackedTable,
    budget: usize,
) -> Result<PolicyBody, String> {
    let sequential = match layout {
        Roots::Sequential => true,
        Roots::Explicit(roots) => {
            for r in roots {
                table.push_root(r).map_err(|e| e.to_string())?;
            }
            false
        }
    };
    // A reference: in sequential layout a new root for the entry it names.
    let mut diagram = |r: u32| -> Result<u32, String> {
        if sequential {
            let i = table.roots().len() as u32;
            table.push_root(r).map_err(|e| e.to_string())?;
            Ok(i)
        } else {
            Ok(r)
        }
    };
    Ok(match body {
        BodyBin::Mdp(steps) => PolicyBody::Mdp {
            steps: expand(steps, |_| 1, budget)?
                .into_iter()
                .map(|s| {
                    Ok(MdpStep {
                        value: s.value.map(&mut diagram).transpose()?,
                        policy: diagram(s.policy)?,
                    })
                })
                .collect::<Result<_, String>>()?,
        },
        BodyBin::Pomdp(steps) => PolicyBody::Pomdp {
            steps: expand(steps, |set| set_cost(set), budget)?
                .into_iter()
                .map(|set| {
                    set.into_iter()
                        .map(|v| {
                            Ok(AlphaVector {
                                root: diagram(v.root)?,
                                action: usize_of(v.action, "action")?,
                                ir: v
                                    .ir
                                    .iter()
                                    .map(|&x| usize_of(x, "IR choice"))
                                    .collect::<Result<_, String>>()?,
                                strategy: v.strategy.map(&mut diagram).transpose()?,
                            })
                        })
                        .collect::<Result<Vec<_>, String>>()
                })
                .collect::<Result<_, String>>()?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vector(ir: usize) -> VectorBin {
        VectorBin {
            root: 0,
            action: 0,
            ir: vec![0; ir],
            strategy: None,
        }
    }

    /// A step with long IR lists repeated many times is refused before it is
    /// copied, although it holds one vector.
    #[test]
    fn repeated_ir_choices_count_against_the_budget() {
        let mut steps = vec![Step::New(vec![vector(1000)])];
        steps.extend((0..100).map(|_| Step::Same(0)));
        let e = expand(steps.clone(), |s| set_cost(s), 50_000).unwrap_err();
        assert!(e.contains("expand to more than 50000"), "{e}");
        let ok = expand(steps, |s| set_cost(s), 200_000).unwrap();
        assert_eq!(ok.len(), 101);
        assert_eq!(ok[100][0].ir.len(), 1000);
    }
}
