//! `sperseus policy show`: a readable summary of a policy file, and Graphviz export.

use std::fmt::Write;
use std::path::Path;

use add::{Manager, Marks};

use super::{PolicyBody, PolicyError, PolicyFile};

/// The readable summary.
pub fn show(p: &PolicyFile) -> String {
    let mut s = String::new();
    let mut marks = Marks::default();
    let mut count = |root: u32| {
        p.table
            .reachable_count(p.table.roots()[root as usize], &mut marks)
    };
    let h = &p.model;
    let _ = writeln!(
        s,
        "policy for {} (model fingerprint {})",
        h.file, h.fingerprint
    );
    let _ = writeln!(
        s,
        "  {} state variables, {} observation variables, {} actions{}",
        h.state_vars.len(),
        h.obs_vars.len(),
        h.actions.len(),
        if h.ir_factors.is_empty() {
            String::new()
        } else {
            format!(", {} IR factors", h.ir_factors.len())
        }
    );
    let _ = writeln!(
        s,
        "  discount {}, horizon {}",
        h.discount,
        h.horizon.map_or("infinite".to_string(), |x| x.to_string())
    );
    if !h.constraints.is_empty() {
        let _ = writeln!(s, "  action constraints:");
        for c in &h.constraints {
            let _ = writeln!(s, "    {c}");
        }
    }
    let sv = &p.solver;
    let _ = writeln!(
        s,
        "  solver {}: {} iterations, {}{}",
        sv.algorithm,
        sv.iterations,
        if sv.converged {
            "converged"
        } else {
            "not converged"
        },
        format_args!(" ({})", sv.stop_reason)
    );
    if let Some(e) = sv.bellman_error {
        let _ = writeln!(s, "  final Bellman error {e:.6e}");
    }
    if let Some(e) = sv.error_bound {
        let _ = writeln!(s, "  error bound {e:.6e}");
    }
    match (sv.initial_value, sv.upper_bound) {
        (Some(l), Some(u)) => {
            let g = (u - l).max(0.0);
            let scale = u.abs().max(l.abs());
            let _ = writeln!(
                s,
                "  V(b0): lower bound {l:.6}, upper bound {u:.6} ({}), gap {g:.6} ({:.3}%)",
                sv.upper_bound_kind.as_deref().unwrap_or("?"),
                if scale > 0.0 { 100.0 * g / scale } else { 0.0 }
            );
        }
        (Some(l), None) => {
            let _ = writeln!(s, "  V(b0): lower bound {l:.6}");
        }
        _ => {}
    }
    if sv
        .options
        .iter()
        .any(|(k, v)| k == "reachable" && v == "true")
    {
        let _ = writeln!(
            s,
            "  solved for the states reachable from the initial state only (--reachable): \
             elsewhere its values and actions are unspecified"
        );
    }
    let _ = writeln!(s, "  shared node table: {} entries", p.table.len());
    match &p.body {
        PolicyBody::Mdp { steps } => {
            let _ = writeln!(
                s,
                "  MDP policy, {} step(s){}",
                steps.len(),
                if steps.len() == 1 {
                    " (stationary)"
                } else {
                    ""
                }
            );
            for (t, st) in steps.iter().enumerate().take(5) {
                let _ = writeln!(
                    s,
                    "    step {t}: value {}, policy {} nodes",
                    match st.value {
                        Some(v) => format!("{} nodes", count(v)),
                        None => "not kept".to_string(),
                    },
                    count(st.policy)
                );
            }
            if steps.len() > 5 {
                let _ = writeln!(s, "    ... {} more steps", steps.len() - 5);
            }
        }
        PolicyBody::Pomdp { steps } => {
            let _ = writeln!(s, "  POMDP policy, {} vector set(s)", steps.len());
            for (t, set) in steps.iter().enumerate().take(5) {
                let nodes: usize = set.iter().map(|v| count(v.root)).sum();
                let mut counts = vec![0usize; h.actions.len()];
                for v in set {
                    if let Some(c) = counts.get_mut(v.action) {
                        *c += 1;
                    }
                }
                let acts: Vec<String> = counts
                    .iter()
                    .enumerate()
                    .filter(|(_, &c)| c > 0)
                    .map(|(a, c)| format!("{} x{c}", h.actions[a]))
                    .collect();
                let _ = writeln!(
                    s,
                    "    step {t}: {} vectors ({nodes} nodes): {}",
                    set.len(),
                    acts.join(", ")
                );
            }
            if steps.len() > 5 {
                let _ = writeln!(s, "    ... {} more steps", steps.len() - 5);
            }
        }
    }
    s
}

/// Writes Graphviz files into `dir`: for an MDP `value.dot` and `policy.dot`
/// (per step `value-T.dot`, `policy-T.dot` when non-stationary); for a POMDP
/// `vectors.dot` (per step `vectors-T.dot`). Returns the files written.
pub fn write_dot(p: &PolicyFile, dir: &Path) -> Result<Vec<std::path::PathBuf>, PolicyError> {
    std::fs::create_dir_all(dir).map_err(|source| PolicyError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut m = Manager::new();
    for v in &p.model.state_vars {
        let values: Vec<&str> = v.values.iter().map(String::as_str).collect();
        m.new_var_with_values(&v.name, &values)?;
    }
    for v in &p.model.obs_vars {
        let values: Vec<&str> = v.values.iter().map(String::as_str).collect();
        m.new_var_with_values(&format!("{}'", v.name), &values)?;
    }
    let roots = m.import_packed(&p.table)?;
    let actions = p.model.actions.clone();
    let action_label = move |x: f64| {
        let i = x as usize;
        if x >= 0.0 && (i as f64) == x && i < actions.len() {
            actions[i].clone()
        } else {
            x.to_string()
        }
    };
    let mut written = Vec::new();
    let mut emit = |name: String, text: String| -> Result<(), PolicyError> {
        let path = dir.join(name);
        super::write_atomic(&path, text.as_bytes())?;
        written.push(path);
        Ok(())
    };
    match &p.body {
        PolicyBody::Mdp { steps } => {
            for (t, st) in steps.iter().enumerate() {
                let suffix = if steps.len() == 1 {
                    String::new()
                } else {
                    format!("-{t}")
                };
                let pol = roots[st.policy as usize];
                if let Some(v) = st.value {
                    let v = roots[v as usize];
                    emit(format!("value{suffix}.dot"), m.to_dot(&[("value", v)])?)?;
                }
                emit(
                    format!("policy{suffix}.dot"),
                    m.to_dot_with(&[("policy", pol)], &action_label)?,
                )?;
            }
        }
        PolicyBody::Pomdp { steps } => {
            for (t, set) in steps.iter().enumerate() {
                let suffix = if steps.len() == 1 {
                    String::new()
                } else {
                    format!("-{t}")
                };
                let names: Vec<String> = set
                    .iter()
                    .enumerate()
                    .map(|(i, v)| {
                        format!(
                            "alpha {i}: {}",
                            p.model.actions.get(v.action).map_or("?", String::as_str)
                        )
                    })
                    .collect();
                let rs: Vec<(&str, add::Add)> = set
                    .iter()
                    .zip(&names)
                    .map(|(v, n)| (n.as_str(), roots[v.root as usize]))
                    .collect();
                emit(format!("vectors{suffix}.dot"), m.to_dot(&rs)?)?;
            }
        }
    }
    Ok(written)
}
