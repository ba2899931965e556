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
    /// Per internal slot, the variables its diagram tests, as a bit set of
    /// `words` words, for [`FlatSet::best_near`]; empty until
    /// [`FlatSet::with_dependents`].
    below: Vec<u64>,
    /// Words per bit set of `below`.
    words: usize,
}

/// Working memory of [`FlatSet::best_near`]: the slot values under the base
/// marginals, and a copy of them that the evaluations change and restore.
#[derive(Clone, Debug, Default)]
pub struct NearScratch {
    base: Vec<f64>,
    work: Vec<f64>,
    dirty: Vec<u32>,
    /// The changed variables of the last evaluation, as a bit set.
    mask: Vec<u64>,
    /// Set when an evaluation recomputed most slots: the later ones of this
    /// base make full passes into `full` (cheaper then).
    dense: bool,
    full: Vec<f64>,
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
        Ok(self.best_of(&values))
    }

    /// The set with, per internal slot, the variables its diagram tests: what
    /// [`best_near`](Self::best_near) needs (one pass over the slots, and a
    /// bit set of the store's variables per slot).
    pub fn with_dependents(mut self) -> Self {
        let words = self.arity.len().div_ceil(64);
        let n_leaves = self.leaves.len();
        // Variables below each internal slot, as bit sets (children first, so
        // a slot's children are done before it).
        let mut below = vec![0u64; self.internal.len() * words];
        for (i, &(v, off)) in self.internal.iter().enumerate() {
            let (done, rest) = below.split_at_mut(i * words);
            let own = &mut rest[..words];
            own[v as usize / 64] |= 1 << (v % 64);
            let ar = self.arity[v as usize] as usize;
            for &k in &self.kids[off as usize..off as usize + ar] {
                if let Some(j) = (k as usize).checked_sub(n_leaves) {
                    for (o, &b) in own.iter_mut().zip(&done[j * words..(j + 1) * words]) {
                        *o |= b;
                    }
                }
            }
        }
        self.below = below;
        self.words = words;
        self
    }

    /// Makes `marginals` the base of later [`best_near`](Self::best_near)
    /// calls with `scratch`, and returns [`best`](Self::best) under them.
    pub fn best_base<M: AsRef<[f64]>>(
        &self,
        marginals: &[M],
        scratch: &mut NearScratch,
    ) -> AddResult<Option<(usize, f64)>> {
        self.expectations_into(marginals, &mut scratch.base)?;
        scratch.work.clone_from(&scratch.base);
        scratch.dense = false;
        Ok(self.best_of(&scratch.base))
    }

    /// [`best`](Self::best) under `marginals`, which equal the base of
    /// `scratch` ([`best_base`](Self::best_base)) except at the variables
    /// `changed`: only the slots whose diagram tests one of them are
    /// recomputed, so the values equal `best`'s bit for bit. Once a call
    /// recomputes nearly all slots (7/8), the later ones of the same base
    /// make full passes, which cost less then. Needs
    /// [`with_dependents`](Self::with_dependents) (else it is `best`).
    pub fn best_near<M: AsRef<[f64]>>(
        &self,
        marginals: &[M],
        changed: &[usize],
        scratch: &mut NearScratch,
    ) -> AddResult<Option<(usize, f64)>> {
        if self.below.is_empty() || scratch.work.len() != self.slots() {
            return self.best(marginals);
        }
        if scratch.dense {
            self.expectations_into(marginals, &mut scratch.full)?;
            return Ok(self.best_of(&scratch.full));
        }
        self.check_marginals(marginals, changed.iter().copied())?;
        let words = self.words;
        let mask = &mut scratch.mask;
        mask.clear();
        mask.resize(words, 0);
        for &v in changed {
            if v < self.arity.len() {
                mask[v / 64] |= 1 << (v % 64);
            }
        }
        let n_leaves = self.leaves.len();
        let NearScratch {
            base,
            work,
            dirty,
            mask,
            dense,
            ..
        } = scratch;
        dirty.clear();
        for (i, (&(v, off), bits)) in self
            .internal
            .iter()
            .zip(self.below.chunks_exact(words))
            .enumerate()
        {
            if bits.iter().zip(mask.iter()).all(|(&b, &m)| b & m == 0) {
                continue;
            }
            let w = marginals[v as usize].as_ref();
            let kids = &self.kids[off as usize..off as usize + w.len()];
            work[n_leaves + i] = weighted(w, kids, work);
            dirty.push(i as u32);
        }
        let best = self.best_of(work);
        *dense = 8 * dirty.len() > 7 * self.internal.len();
        for &i in dirty.iter() {
            let at = n_leaves + i as usize;
            work[at] = base[at];
        }
        Ok(best)
    }

    /// The largest root value of `values` and the first root that has it.
    fn best_of(&self, values: &[f64]) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (k, &r) in self.roots.iter().enumerate() {
            let x = values[r as usize];
            if best.is_none_or(|(_, b)| x > b) {
                best = Some((k, x));
            }
        }
        best
    }

    /// Checks that the marginals of the variables `vars` that the set tests
    /// have the variables' arities.
    fn check_marginals<M: AsRef<[f64]>>(
        &self,
        marginals: &[M],
        vars: impl Iterator<Item = usize>,
    ) -> AddResult<()> {
        for v in vars {
            let ar = self.arity.get(v).copied().unwrap_or(0);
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
        Ok(())
    }

    /// Every slot's expectation into `values`.
    fn expectations_into<M: AsRef<[f64]>>(
        &self,
        marginals: &[M],
        values: &mut Vec<f64>,
    ) -> AddResult<()> {
        self.check_marginals(marginals, 0..self.arity.len())?;
        values.clear();
        values.reserve(self.slots());
        values.extend_from_slice(&self.leaves);
        for &(v, off) in &self.internal {
            let w = marginals[v as usize].as_ref();
            let kids = &self.kids[off as usize..off as usize + w.len()];
            let s = weighted(w, kids, values);
            values.push(s);
        }
        Ok(())
    }
}

/// `sum_i w_i * values[kids_i]`, skipping zero weights (0 * inf = 0, as in
/// the store).
#[inline(always)]
fn weighted(w: &[f64], kids: &[u32], values: &[f64]) -> f64 {
    let mut s = 0.0;
    for (&p, &k) in w.iter().zip(kids) {
        if p != 0.0 {
            s += p * values[k as usize];
        }
    }
    s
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
            below: Vec::new(),
            words: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Var;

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

    /// `best_near` equals `best` bit for bit, for random sets of shared
    /// diagrams under random changes of random variables, with the scratch
    /// reused across many calls (seeded).
    #[test]
    fn near_evaluations_equal_full_ones() {
        use rand::rngs::StdRng;
        use rand::{Rng, SeedableRng};
        let mut rng = StdRng::seed_from_u64(7);
        for round in 0..20 {
            let mut m = Manager::new();
            let arities: Vec<usize> = (0..7).map(|_| rng.gen_range(2..4)).collect();
            let vars: Vec<Var> = arities
                .iter()
                .enumerate()
                .map(|(i, &a)| m.new_var(&format!("v{i}"), a).unwrap())
                .collect();
            // Sums and maxima of small random tables over variable pairs, so
            // the diagrams share nodes.
            let mut parts = Vec::new();
            for _ in 0..6 {
                let i = rng.gen_range(0..vars.len());
                let j = (i + rng.gen_range(1..vars.len())) % vars.len();
                let (a, b) = (vars[i.min(j)], vars[i.max(j)]);
                let n = arities[i] * arities[j];
                // Few distinct leaves, so equal values (ties) happen.
                let t: Vec<f64> = (0..n).map(|_| f64::from(rng.gen_range(0..4u8))).collect();
                parts.push(m.from_dense(&[a, b], &t).unwrap());
            }
            let mut fs = Vec::new();
            for _ in 0..5 {
                let x = parts[rng.gen_range(0..parts.len())];
                let y = parts[rng.gen_range(0..parts.len())];
                let f = if rng.gen() { m.plus(x, y) } else { m.max(x, y) };
                fs.push(f.unwrap());
            }
            let flat = m.flatten(&fs).unwrap().with_dependents();
            let marg = |rng: &mut StdRng| -> Vec<Vec<f64>> {
                arities
                    .iter()
                    .map(|&a| {
                        let mut row: Vec<f64> = (0..a)
                            .map(|_| if rng.gen_bool(0.2) { 0.0 } else { rng.gen() })
                            .collect();
                        let t: f64 = row.iter().sum::<f64>().max(1e-9);
                        row.iter_mut().for_each(|x| *x /= t);
                        row
                    })
                    .collect()
            };
            let base = marg(&mut rng);
            let mut scratch = NearScratch::default();
            assert_eq!(
                flat.best_base(&base, &mut scratch).unwrap(),
                flat.best(&base).unwrap()
            );
            for _ in 0..30 {
                let other = marg(&mut rng);
                let mut now = base.clone();
                let mut changed = Vec::new();
                for v in 0..arities.len() {
                    if rng.gen_bool(0.3) {
                        now[v] = other[v].clone();
                        changed.push(v);
                    }
                }
                let near = flat.best_near(&now, &changed, &mut scratch).unwrap();
                let full = flat.best(&now).unwrap();
                assert_eq!(
                    near.map(|(k, x)| (k, x.to_bits())),
                    full.map(|(k, x)| (k, x.to_bits())),
                    "round {round}, changed {changed:?}"
                );
            }
            // Without the dependents it falls back on the full pass.
            let plain = m.flatten(&fs).unwrap();
            let mut s2 = NearScratch::default();
            plain.best_base(&base, &mut s2).unwrap();
            let now = marg(&mut rng);
            assert_eq!(
                plain.best_near(&now, &[0], &mut s2).unwrap(),
                plain.best(&now).unwrap()
            );
        }
    }
}
