//! The anytime floor of a finite-horizon solve: QMDP's Q-vectors for every
//! step to go, so that the decisions a solve cut short leaves without point
//! backups act as QMDP does (the MDP's per-step values, one vector per action)
//! instead of reusing the last set solved for more steps than it was made for.
//!
//! With `k` steps to go the set is `{Q_k^a : a}`, `Q_k^a = R_a + γ T_a V_{k-1}`,
//! where `V_{k-1}` is the exact finite-horizon MDP value (the QMDP bound's
//! solve computes both, on the states reachable by each decision: see
//! [`crate::solve::mdp::MdpOptions::q_functions`]). At a belief `b` the
//! controller takes the vector maximising `b · Q_k^a`: QMDP's action. These
//! vectors are upper bounds, not plans: they are the policy's, never the
//! reported lower bound ([`super::finite`] takes that from the point backups).

use add::Add;

use crate::vectors::Vector;

/// QMDP's vector sets by steps to go, `sets[k]` for `k` steps to go (empty
/// where the MDP solve left none; `sets[0]` always empty), from the
/// Q-functions of each decision step `q_by_step[t]` (`h - t` steps to go).
pub(super) fn qmdp_sets(q_by_step: &[Option<Vec<Add>>], ir_factors: usize) -> Vec<Vec<Vector>> {
    let h = q_by_step.len();
    let mut sets: Vec<Vec<Vector>> = vec![Vec::new(); h + 1];
    for (t, q) in q_by_step.iter().enumerate() {
        if let Some(q) = q {
            sets[h - t] = q
                .iter()
                .enumerate()
                .map(|(a, &alpha)| Vector {
                    alpha,
                    action: a,
                    ir: vec![0; ir_factors],
                    strategy: None,
                })
                .collect();
        }
    }
    sets
}
