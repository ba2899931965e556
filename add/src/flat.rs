//! Diagrams flattened into arrays, for many expectations of one fixed set.
//!
//! A point-based solver evaluates the same set of diagrams (its alpha vectors)
//! under thousands of products of marginals. [`Manager::expectations`] is one
//! memoised recursive pass over the store per call; a [`FlatSet`] does the same
//! sum as one sequential sweep over a compact copy of the set's shared nodes,
//! children before parents, with no memo to reset and no recursion. It holds
//! values, not node ids, so it stays valid across garbage collections.

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager, LEAF};
use hashbrown::HashMap;

/// The union of some diagrams' nodes in topological order (see the module
/// documentation). Built by [`Manager::flatten`].
#[derive(Clone, Debug, Default)]
pub struct FlatSet {
    /// Leaf values: slots `0..leaves.len()`.
    leaves: Vec<f64>,
    /// Internal slots (numbered after the leaves), children first: variable and
    /// the offset of the children's slots in `kids`.
    internal: Vec<(u32, u32)>,
    /// Child slots of the internal slots (arity of the variable each).
    kids: Vec<u32>,
    /// The slot of each diagram, in the order given to `flatten`.
    roots: Vec<u32>,
    /// Arity of every variable an internal slot tests (0: not tested).
    arity: Vec<u32>,
    /// The store's variable names (for error messages).
    names: Vec<String>,
}

impl FlatSet {
    /// Number of diagrams.
    pub fn len(&self) -> usize {
        self.roots.len()
    }

    /// Whether the set holds no diagram.
    pub fn is_empty(&self) -> bool {
        self.roots.is_empty()
    }

    /// Slots (distinct leaves and internal nodes) of the set.
    pub fn slots(&self) -> usize {
        self.leaves.len() + self.internal.len()
    }

    /// `E[f]` of every diagram `f` of the set under the product of marginals
    /// `marginals` (indexed by variable, like [`Manager::expectations`], whose
    /// results these equal bit for bit).
    pub fn expectations<M: AsRef<[f64]>>(&self, marginals: &[M]) -> AddResult<Vec<f64>> {
        let mut values = Vec::new();
        self.expectations_into(marginals, &mut values)?;
        Ok(self.roots.iter().map(|&r| values[r as usize]).collect())
    }

    /// The largest expectation and the first diagram that has it (`None` for
    /// an empty set).
    pub fn best<M: AsRef<[f64]>>(&self, marginals: &[M]) -> AddResult<Option<(usize, f64)>> {
        let mut values = Vec::new();
        self.expectations_into(marginals, &mut values)?;
        let mut best: Option<(usize, f64)> = None;
        for (k, &r) in self.roots.iter().enumerate() {
            let x = values[r as usize];
            if best.is_none_or(|(_, b)| x > b) {
                best = Some((k, x));
            }
        }
        Ok(best)
    }

    /// Every slot's expectation into `values`.
    fn expectations_into<M: AsRef<[f64]>>(
        &self,
        marginals: &[M],
        values: &mut Vec<f64>,
    ) -> AddResult<()> {
        for (v, &ar) in self.arity.iter().enumerate() {
            if ar == 0 {
                continue;
            }
            match marginals.get(v).map(AsRef::as_ref) {
                Some(m) if m.len() == ar as usize => {}
                Some(m) => {
                    return Err(AddError::Invalid(format!(
                        "marginal of variable `{}` has {} entries, expected {ar}",
                        self.names[v],
                        m.len()
                    )))
                }
                None => return Err(AddError::Invalid(format!("no marginal for variable {v}"))),
            }
        }
        values.clear();
        values.reserve(self.slots());
        values.extend_from_slice(&self.leaves);
        for &(v, off) in &self.internal {
            let w = marginals[v as usize].as_ref();
            let kids = &self.kids[off as usize..off as usize + w.len()];
            // Zero weights are skipped (0 * inf = 0, as in the store).
            let mut s = 0.0;
            for (&p, &k) in w.iter().zip(kids) {
                if p != 0.0 {
                    s += p * values[k as usize];
                }
            }
            values.push(s);
        }
        Ok(())
    }
}

impl Manager {
    /// Flattens `fs` into a [`FlatSet`] (shared nodes once).
    pub fn flatten(&mut self, fs: &[Add]) -> AddResult<FlatSet> {
        let mut ids = Vec::with_capacity(fs.len());
        for &f in fs {
            ids.push(self.raw(f)?);
        }
        // Leaves first (their slots are fixed before any internal slot).
        let mut leaf_slot: HashMap<u32, u32> = HashMap::new();
        let mut leaves = Vec::new();
        self.reach(&ids, |m, x| {
            if Self::is_leaf(x) {
                leaf_slot.insert(x, leaves.len() as u32);
                leaves.push(m.leaf_value(x));
            }
        });
        let n_leaves = leaves.len() as u32;
        let mut slot: HashMap<u32, u32> = HashMap::new();
        let mut internal = Vec::new();
        let mut kids = Vec::new();
        let mut arity = vec![0u32; self.vars.len()];
        let slot_of = |x: u32, slot: &HashMap<u32, u32>| -> u32 {
            if Self::is_leaf(x) {
                leaf_slot[&x]
            } else {
                slot[&x]
            }
        };
        // Iterative post-order: a node gets its slot after all its children.
        let mut roots = Vec::with_capacity(ids.len());
        for &r in &ids {
            let mut stack: Vec<(u32, bool)> = vec![(r, false)];
            while let Some((x, expanded)) = stack.pop() {
                if x & LEAF != 0 || slot.contains_key(&x) {
                    continue;
                }
                if expanded {
                    let v = self.level(x);
                    arity[v as usize] = self.arity_of_level(v) as u32;
                    let off = kids.len() as u32;
                    for &k in self.kids(x) {
                        kids.push(slot_of(k, &slot));
                    }
                    slot.insert(x, n_leaves + internal.len() as u32);
                    internal.push((v, off));
                } else {
                    stack.push((x, true));
                    for &k in self.kids(x).iter().rev() {
                        if k & LEAF == 0 && !slot.contains_key(&k) {
                            stack.push((k, false));
                        }
                    }
                }
            }
            roots.push(slot_of(r, &slot));
        }
        Ok(FlatSet {
            leaves,
            internal,
            kids,
            roots,
            arity,
            names: self.vars.iter().map(|v| v.name.clone()).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn survives_collection_and_checks_marginals() {
        let mut m = Manager::new();
        let x = m.new_var("x", 2).unwrap();
        let y = m.new_var("y", 3).unwrap();
        let fx = m.var_table(x, &[1.0, 2.0]).unwrap();
        let fy = m.var_table(y, &[10.0, 20.0, 30.0]).unwrap();
        let s = m.plus(fx, fy).unwrap();
        let p = m.times(fx, fy).unwrap();
        let flat = m.flatten(&[s, p, fx]).unwrap();
        let marg = vec![vec![0.25, 0.75], vec![0.5, 0.0, 0.5]];
        let want = m.expectations(&[s, p, fx], &marg).unwrap();
        m.gc(&mut ()).unwrap();
        assert_eq!(flat.expectations(&marg).unwrap(), want);
        assert!(want[1] > want[0] && want[0] > want[2]);
        assert_eq!(flat.best(&marg).unwrap(), Some((1, want[1])));
        let short = vec![vec![0.25, 0.75], vec![0.5, 0.5]];
        let e = flat.expectations(&short).unwrap_err().to_string();
        assert!(e.contains("`y` has 2 entries, expected 3"), "{e}");
        assert!(flat.expectations(&marg[..1]).is_err());
        let empty = m.flatten(&[]).unwrap();
        assert!(empty.is_empty());
        assert_eq!(empty.best(&marg).unwrap(), None);
    }
}
