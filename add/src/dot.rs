//! Graphviz DOT export.

use std::fmt::Write;

use hashbrown::HashMap;

use crate::error::AddResult;
use crate::manager::{Add, Manager};

impl Manager {
    /// Writes the diagrams `roots` (name, handle) as one Graphviz digraph. Nodes are
    /// labelled with variable names, edges with value names, leaves with values;
    /// shared nodes are drawn once.
    pub fn to_dot(&self, roots: &[(&str, Add)]) -> AddResult<String> {
        self.to_dot_with(roots, &|x| x.to_string())
    }

    /// [`to_dot`](Self::to_dot) with leaf labels chosen by `leaf_label` (e.g.
    /// action names for a policy whose leaves are action indices).
    pub fn to_dot_with(
        &self,
        roots: &[(&str, Add)],
        leaf_label: &dyn Fn(f64) -> String,
    ) -> AddResult<String> {
        let mut ids: Vec<(String, u32)> = Vec::new();
        for (name, f) in roots {
            ids.push((name.to_string(), self.raw(*f)?));
        }
        let mut out = String::from("digraph add {\n  node [fontname=\"Helvetica\"];\n");
        let mut seen: HashMap<u32, ()> = HashMap::new();
        let mut stack: Vec<u32> = Vec::new();
        for (i, (name, id)) in ids.iter().enumerate() {
            let _ = writeln!(out, "  r{i} [label=\"{}\", shape=plaintext];", escape(name));
            let _ = writeln!(out, "  r{i} -> {};", node_name(*id));
            stack.push(*id);
        }
        while let Some(x) = stack.pop() {
            if seen.insert(x, ()).is_some() {
                continue;
            }
            if Self::is_leaf(x) {
                let label = escape(&leaf_label(self.leaf_value(x)));
                let _ = writeln!(out, "  {} [label=\"{label}\", shape=box];", node_name(x));
                continue;
            }
            let v = self.level(x) as usize;
            let info = &self.vars[v];
            let _ = writeln!(
                out,
                "  {} [label=\"{}\", shape=ellipse];",
                node_name(x),
                escape(&info.name)
            );
            // Group values that lead to the same child into one edge.
            let kids = self.kids(x);
            let mut edges: Vec<(u32, Vec<&str>)> = Vec::new();
            for (j, &k) in kids.iter().enumerate() {
                match edges.iter_mut().find(|(c, _)| *c == k) {
                    Some((_, labels)) => labels.push(&info.values[j]),
                    None => edges.push((k, vec![&info.values[j]])),
                }
            }
            for (k, labels) in edges {
                let _ = writeln!(
                    out,
                    "  {} -> {} [label=\"{}\"];",
                    node_name(x),
                    node_name(k),
                    escape(&labels.join(","))
                );
                stack.push(k);
            }
        }
        out.push_str("}\n");
        Ok(out)
    }
}

fn node_name(id: u32) -> String {
    if Manager::is_leaf(id) {
        format!("l{}", id & !crate::manager::LEAF)
    } else {
        format!("n{id}")
    }
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}
