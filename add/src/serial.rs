//! Serialisation of a set of diagrams that share nodes, through serde.
//!
//! An [`AddTable`] lists the variables used (by name and domain size), then one
//! entry per distinct node in topological order (children before parents), each a
//! leaf value or a variable with its children as indices of earlier entries, then
//! the roots. Importing maps variables by name into the target manager, so a table
//! can be read by a manager whose variable order differs.
//!
//! A [`PackedTable`] holds the same content in flat arrays (a quarter of the
//! memory), checks it as it is built, and serialises exactly as the
//! [`AddTable`] with the same content.

mod packed;

pub use packed::{Marks, PackedTable, TableEntry};

use hashbrown::HashMap;
use serde::{Deserialize, Serialize};

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager};

/// A variable as recorded in a table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableVar {
    /// Variable name.
    pub name: String,
    /// Number of values.
    pub arity: usize,
}

/// One node of a table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TableNode {
    /// A leaf value.
    Leaf(f64),
    /// A decision on `TableAdd::vars[var]` with one child per value (entry indices).
    Node(u32, Vec<u32>),
}

/// A set of diagrams over one shared node table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AddTable {
    /// Variables used by the nodes.
    pub vars: Vec<TableVar>,
    /// Nodes, children before parents.
    pub nodes: Vec<TableNode>,
    /// One entry index per exported diagram, in export order.
    pub roots: Vec<u32>,
}

impl Manager {
    /// Exports `fs` into one table whose nodes they share.
    pub fn export(&self, fs: &[Add]) -> AddResult<AddTable> {
        let roots_raw = fs
            .iter()
            .map(|&f| self.raw(f))
            .collect::<AddResult<Vec<_>>>()?;
        let mut index: HashMap<u32, u32> = HashMap::new();
        let mut var_index: HashMap<u32, u32> = HashMap::new();
        let mut table = AddTable {
            vars: Vec::new(),
            nodes: Vec::new(),
            roots: Vec::new(),
        };
        for &r in &roots_raw {
            // Iterative post-order.
            let mut stack: Vec<(u32, bool)> = vec![(r, false)];
            while let Some((x, expanded)) = stack.pop() {
                if index.contains_key(&x) {
                    continue;
                }
                if Self::is_leaf(x) {
                    index.insert(x, table.nodes.len() as u32);
                    table.nodes.push(TableNode::Leaf(self.leaf_value(x)));
                    continue;
                }
                if !expanded {
                    stack.push((x, true));
                    for &k in self.kids(x).iter().rev() {
                        if !index.contains_key(&k) {
                            stack.push((k, false));
                        }
                    }
                    continue;
                }
                let v = self.level(x);
                let vi = *var_index.entry(v).or_insert_with(|| {
                    table.vars.push(TableVar {
                        name: self.vars[v as usize].name.clone(),
                        arity: self.vars[v as usize].arity as usize,
                    });
                    (table.vars.len() - 1) as u32
                });
                let kids = self.kids(x).iter().map(|k| index[k]).collect();
                index.insert(x, table.nodes.len() as u32);
                table.nodes.push(TableNode::Node(vi, kids));
            }
            table.roots.push(index[&r]);
        }
        Ok(table)
    }

    /// Imports a table: variables are matched by name (and must have the recorded
    /// domain size). Returns one handle per root. Malformed tables are errors.
    pub fn import(&mut self, table: &AddTable) -> AddResult<Vec<Add>> {
        let mut vars = Vec::with_capacity(table.vars.len());
        for tv in &table.vars {
            let v = self.find_var(&tv.name).ok_or_else(|| {
                AddError::Invalid(format!("unknown variable `{}` in table", tv.name))
            })?;
            if self.arity(v) != tv.arity {
                return Err(AddError::Invalid(format!(
                    "variable `{}` has {} values, the table says {}",
                    tv.name,
                    self.arity(v),
                    tv.arity
                )));
            }
            vars.push(v);
        }
        let mut ids: Vec<u32> = Vec::with_capacity(table.nodes.len());
        for (i, n) in table.nodes.iter().enumerate() {
            let id = match n {
                TableNode::Leaf(x) => self.leaf(*x)?,
                TableNode::Node(vi, kids) => {
                    let v = *vars.get(*vi as usize).ok_or_else(|| {
                        AddError::Invalid(format!("node {i}: bad variable index {vi}"))
                    })?;
                    if kids.len() != self.arity(v) {
                        return Err(AddError::Invalid(format!(
                            "node {i}: {} children, expected {}",
                            kids.len(),
                            self.arity(v)
                        )));
                    }
                    let mut ks = Vec::with_capacity(kids.len());
                    for &k in kids {
                        if k as usize >= i {
                            return Err(AddError::Invalid(format!(
                                "node {i}: child {k} is not an earlier entry"
                            )));
                        }
                        ks.push(ids[k as usize]);
                    }
                    self.mux_rec(v.0, &ks)?
                }
            };
            ids.push(id);
        }
        table
            .roots
            .iter()
            .map(|&r| {
                ids.get(r as usize)
                    .map(|&id| self.wrap(id))
                    .ok_or_else(|| AddError::Invalid(format!("root {r} out of range")))
            })
            .collect()
    }
}
