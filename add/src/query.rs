//! Read-only queries (evaluation, expectation, support, sizes, leaves), dense
//! conversion, leaf maps and approximation.

use hashbrown::HashMap;

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager, Var};

/// Largest store (in nodes) for which expectations memoise in an array indexed
/// by node id (16 bytes per node) instead of a hash map.
const SCRATCH_NODES: usize = 1 << 22;
/// Most supports remembered between collections ([`Manager::support_mask`]).
const SUPPORT_MEMO: usize = 1024;

/// One memoised expectation pass over the store (split borrows of the manager,
/// so the hot loop touches plain slices). `Err(v)`: variable `v` has no marginal
/// of the right size.
struct ExpectPass<'a> {
    nodes: &'a [crate::manager::Node],
    pool: &'a [u32],
    leaves: &'a [f64],
    vars: &'a [crate::manager::VarInfo],
    weights: &'a [&'a [f64]],
    memo: &'a mut [crate::manager::MemoSlot],
    gen: u32,
}

impl ExpectPass<'_> {
    fn expect(&mut self, id: u32) -> Result<f64, u32> {
        if Manager::is_leaf(id) {
            return Ok(self.leaves[(id & !crate::manager::LEAF) as usize]);
        }
        let slot = self.memo[id as usize];
        if slot.gen == self.gen {
            return Ok(slot.value);
        }
        let node = self.nodes[id as usize];
        let v = node.var;
        let ar = self.vars[v as usize].arity as usize;
        let w = match self.weights.get(v as usize) {
            Some(w) if w.len() == ar => *w,
            _ => return Err(v),
        };
        let mut s = 0.0;
        if ar == 2 {
            if w[0] != 0.0 {
                s += w[0] * self.expect(node.kids[0])?;
            }
            if w[1] != 0.0 {
                s += w[1] * self.expect(node.kids[1])?;
            }
        } else {
            let off = node.kids[0] as usize;
            for (j, &p) in w.iter().enumerate() {
                if p != 0.0 {
                    s += p * self.expect(self.pool[off + j])?;
                }
            }
        }
        self.memo[id as usize] = crate::manager::MemoSlot {
            gen: self.gen,
            value: s,
        };
        Ok(s)
    }
}

impl Manager {
    /// The value of `f` at a full assignment (`assignment[v]` is the value of
    /// variable `v`; entries of variables `f` does not depend on are ignored).
    pub fn eval(&self, f: Add, assignment: &[usize]) -> AddResult<f64> {
        let mut id = self.raw(f)?;
        while !Self::is_leaf(id) {
            let v = self.level(id);
            let x = *assignment.get(v as usize).ok_or_else(|| {
                AddError::Invalid(format!("assignment has no value for variable {v}"))
            })?;
            let kids = self.kids(id);
            id = *kids.get(x).ok_or_else(|| AddError::ValueOutOfRange {
                var: self.vars[v as usize].name.clone(),
                value: x,
                arity: kids.len(),
            })?;
        }
        Ok(self.leaf_value(id))
    }

    /// `E[f]` under a product of per-variable marginals: `marginals[v][j]` is the
    /// probability that variable `v` has value `j`. One memoised pass over the
    /// diagram. Variables `f` does not depend on need no marginal (they may be
    /// given as empty slices).
    pub fn expectation<M: AsRef<[f64]>>(&mut self, f: Add, marginals: &[M]) -> AddResult<f64> {
        let id = self.raw(f)?;
        if Self::is_leaf(id) {
            return Ok(self.leaf_value(id));
        }
        Ok(self.expectations(&[f], marginals)?[0])
    }

    /// [`expectation`](Self::expectation) of several diagrams under the same
    /// marginals, in one memoised pass (shared sub-diagrams are visited once).
    pub fn expectations<M: AsRef<[f64]>>(
        &mut self,
        fs: &[Add],
        marginals: &[M],
    ) -> AddResult<Vec<f64>> {
        let mut ids = Vec::with_capacity(fs.len());
        for &f in fs {
            ids.push(self.raw(f)?);
        }
        if self.nodes.len() <= SCRATCH_NODES {
            // Memo in an array indexed by node id (no hashing).
            let gen = self.new_memo();
            let weights: Vec<&[f64]> = marginals.iter().map(AsRef::as_ref).collect();
            let mut pass = ExpectPass {
                nodes: &self.nodes,
                pool: &self.pool,
                leaves: &self.leaves,
                vars: &self.vars,
                weights: &weights,
                memo: &mut self.memo,
                gen,
            };
            let mut out = Vec::with_capacity(ids.len());
            for id in ids {
                match pass.expect(id) {
                    Ok(x) => out.push(x),
                    Err(v) => return Err(self.bad_marginal(v, &weights)),
                }
            }
            return Ok(out);
        }
        let mut memo: HashMap<u32, f64> = HashMap::with_capacity(1024);
        ids.into_iter()
            .map(|id| self.expect_rec(id, marginals, &mut memo))
            .collect()
    }

    /// The error for a missing or mis-sized marginal of variable `v`.
    fn bad_marginal(&self, v: u32, weights: &[&[f64]]) -> AddError {
        match weights.get(v as usize) {
            None => AddError::Invalid(format!("no marginal for variable {v}")),
            Some(m) => AddError::Invalid(format!(
                "marginal of variable `{}` has {} entries, expected {}",
                self.vars[v as usize].name,
                m.len(),
                self.vars[v as usize].arity
            )),
        }
    }

    fn expect_rec<M: AsRef<[f64]>>(
        &self,
        id: u32,
        marginals: &[M],
        memo: &mut HashMap<u32, f64>,
    ) -> AddResult<f64> {
        if Self::is_leaf(id) {
            return Ok(self.leaf_value(id));
        }
        if let Some(&x) = memo.get(&id) {
            return Ok(x);
        }
        let v = self.level(id) as usize;
        let m = marginals
            .get(v)
            .map(AsRef::as_ref)
            .ok_or_else(|| AddError::Invalid(format!("no marginal for variable {v}")))?;
        let kids = self.kids(id);
        if m.len() != kids.len() {
            return Err(AddError::Invalid(format!(
                "marginal of variable `{}` has {} entries, expected {}",
                self.vars[v].name,
                m.len(),
                kids.len()
            )));
        }
        let mut s = 0.0;
        for (j, &k) in kids.iter().enumerate() {
            if m[j] != 0.0 {
                s += m[j] * self.expect_rec(k, marginals, memo)?;
            }
        }
        memo.insert(id, s);
        Ok(s)
    }

    /// The variables `f` depends on, in level order.
    pub fn support(&mut self, f: Add) -> AddResult<Vec<Var>> {
        let mask = self.support_mask(f)?;
        Ok(mask
            .iter()
            .enumerate()
            .filter(|(_, &b)| b)
            .map(|(i, _)| Var(i as u32))
            .collect())
    }

    /// `mask[v]` is true when `f` depends on variable `v`.
    pub fn support_mask(&mut self, f: Add) -> AddResult<Vec<bool>> {
        let id = self.raw(f)?;
        if let Some(m) = self.supports.get(&id) {
            return Ok(m.clone());
        }
        let mut mask = vec![false; self.var_count()];
        self.new_visit();
        let mut stack = vec![id];
        while let Some(x) = stack.pop() {
            if Self::is_leaf(x) || !self.visit(x) {
                continue;
            }
            mask[self.level(x) as usize] = true;
            stack.extend_from_slice(self.kids(x));
        }
        // Bounded: a long run between collections asks about many diagrams.
        if self.supports.len() >= SUPPORT_MEMO {
            self.supports.clear();
        }
        self.supports.insert(id, mask.clone());
        Ok(mask)
    }

    /// Visits the internal nodes and leaves reachable from `roots` once each.
    pub(crate) fn reach(&mut self, roots: &[u32], mut on_node: impl FnMut(&Self, u32)) {
        self.new_visit();
        let mut seen_leaf: HashMap<u32, ()> = HashMap::new();
        let mut stack: Vec<u32> = roots.to_vec();
        while let Some(x) = stack.pop() {
            if Self::is_leaf(x) {
                if seen_leaf.insert(x, ()).is_none() {
                    on_node(self, x);
                }
                continue;
            }
            if !self.visit(x) {
                continue;
            }
            on_node(self, x);
            stack.extend_from_slice(self.kids(x));
        }
    }

    /// An assignment (of the variables on one path) leading to a leaf for which
    /// `pred` holds, if there is one. Useful to explain why a diagram is invalid.
    pub fn find_path(
        &self,
        f: Add,
        pred: impl Fn(f64) -> bool,
    ) -> AddResult<Option<Vec<(Var, usize)>>> {
        let root = self.raw(f)?;
        let mut seen: HashMap<u32, ()> = HashMap::new();
        let mut path = Vec::new();
        Ok(self
            .path_rec(root, &pred, &mut seen, &mut path)
            .then_some(path))
    }

    fn path_rec(
        &self,
        id: u32,
        pred: &dyn Fn(f64) -> bool,
        seen: &mut HashMap<u32, ()>,
        path: &mut Vec<(Var, usize)>,
    ) -> bool {
        if Self::is_leaf(id) {
            return pred(self.leaf_value(id));
        }
        if seen.insert(id, ()).is_some() {
            return false;
        }
        let v = Var(self.level(id));
        for (j, &k) in self.kids(id).iter().enumerate() {
            path.push((v, j));
            if self.path_rec(k, pred, seen, path) {
                return true;
            }
            path.pop();
        }
        false
    }

    /// Number of nodes of `f`: internal nodes plus reachable leaves.
    pub fn node_count(&mut self, f: Add) -> AddResult<usize> {
        self.node_count_many(&[f])
    }

    /// Number of distinct nodes (internal plus leaves) of a set of diagrams.
    pub fn node_count_many(&mut self, fs: &[Add]) -> AddResult<usize> {
        let roots = fs
            .iter()
            .map(|&f| self.raw(f))
            .collect::<AddResult<Vec<_>>>()?;
        let mut n = 0;
        self.reach(&roots, |_, _| n += 1);
        Ok(n)
    }

    /// Number of internal (decision) nodes of `f`.
    pub fn internal_node_count(&mut self, f: Add) -> AddResult<usize> {
        let root = self.raw(f)?;
        let mut n = 0;
        self.reach(&[root], |_, x| {
            if !Self::is_leaf(x) {
                n += 1
            }
        });
        Ok(n)
    }

    /// The distinct leaf values of `f`, sorted ascending.
    pub fn leaf_values(&mut self, f: Add) -> AddResult<Vec<f64>> {
        let root = self.raw(f)?;
        let mut out = Vec::new();
        self.reach(&[root], |m, x| {
            if Self::is_leaf(x) {
                out.push(m.leaf_value(x))
            }
        });
        out.sort_by(f64::total_cmp);
        Ok(out)
    }

    /// Number of distinct leaves of `f`.
    pub fn leaf_count(&mut self, f: Add) -> AddResult<usize> {
        Ok(self.leaf_values(f)?.len())
    }

    /// Smallest leaf of `f`.
    pub fn leaf_min(&mut self, f: Add) -> AddResult<f64> {
        Ok(self.leaf_range(f)?.0)
    }

    /// Largest leaf of `f`.
    pub fn leaf_max(&mut self, f: Add) -> AddResult<f64> {
        Ok(self.leaf_range(f)?.1)
    }

    /// The smallest and the largest leaf of `f`, in one traversal (no sort).
    pub fn leaf_range(&mut self, f: Add) -> AddResult<(f64, f64)> {
        let root = self.raw(f)?;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        self.reach(&[root], |m, x| {
            if Self::is_leaf(x) {
                let v = m.leaf_value(x);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        });
        Ok((lo, hi))
    }

    /// `max |f - g|` over all assignments, without building `f - g`: the
    /// sup-norm distance of two value functions. Equal values are at distance
    /// 0, also when infinite (where `minus` would give NaN); sub-diagrams the
    /// two share are not traversed.
    pub fn max_abs_difference(&mut self, f: Add, g: Add) -> AddResult<f64> {
        let (a, b) = (self.raw(f)?, self.raw(g)?);
        let mut memo: HashMap<(u32, u32), f64> = HashMap::new();
        Ok(self.mad_rec(a, b, &mut memo))
    }

    fn mad_rec(&self, f: u32, g: u32, memo: &mut HashMap<(u32, u32), f64>) -> f64 {
        if f == g {
            return 0.0;
        }
        if Self::is_leaf(f) && Self::is_leaf(g) {
            // Distinct leaves: the difference is a number.
            return (self.leaf_value(f) - self.leaf_value(g)).abs();
        }
        let (f, g) = if f < g { (f, g) } else { (g, f) };
        if let Some(&d) = memo.get(&(f, g)) {
            return d;
        }
        let v = self.level(f).min(self.level(g));
        let mut d = 0.0f64;
        for j in 0..self.arity_of_level(v) {
            d = d.max(self.mad_rec(self.cof(f, v, j), self.cof(g, v, j), memo));
        }
        memo.insert((f, g), d);
        d
    }

    /// The top variable of `f` (`None` for a constant).
    pub fn top_var(&self, f: Add) -> AddResult<Option<Var>> {
        let id = self.raw(f)?;
        Ok((!Self::is_leaf(id)).then(|| Var(self.level(id))))
    }

    /// The children of `f`'s top node, one per value of its variable (empty for a
    /// constant).
    pub fn children(&self, f: Add) -> AddResult<Vec<Add>> {
        let id = self.raw(f)?;
        if Self::is_leaf(id) {
            return Ok(Vec::new());
        }
        Ok(self.kids(id).iter().map(|&k| self.wrap(k)).collect())
    }

    /// Replaces every leaf value `x` by `map(x)` (memoised per leaf).
    pub fn map_leaves(&mut self, f: Add, mut map: impl FnMut(f64) -> f64) -> AddResult<Add> {
        let id = self.raw(f)?;
        let mut memo: HashMap<u32, u32> = HashMap::new();
        let r = self.map_rec(id, &mut map, &mut memo)?;
        Ok(self.wrap(r))
    }

    fn map_rec(
        &mut self,
        id: u32,
        map: &mut dyn FnMut(f64) -> f64,
        memo: &mut HashMap<u32, u32>,
    ) -> AddResult<u32> {
        if let Some(&r) = memo.get(&id) {
            return Ok(r);
        }
        let r = if Self::is_leaf(id) {
            let x = map(self.leaf_value(id));
            self.leaf(x)?
        } else {
            let v = self.level(id);
            let kids = self.kids(id).to_vec();
            let mut out = Vec::with_capacity(kids.len());
            for k in kids {
                out.push(self.map_rec(k, map, memo)?);
            }
            self.mk(v, &out)?
        };
        memo.insert(id, r);
        Ok(r)
    }

    /// Merges leaves within `eps` (APRICODD-style approximation): leaves are sorted
    /// and grouped greedily so that every group spans at most `2 * eps`; each leaf
    /// becomes its group's midpoint. Leaves within `eps` of a `prescribed` value
    /// become that value instead (so prescribed values are kept exactly, as 0 in
    /// Symbolic Perseus). Returns the new diagram and the largest change made to any
    /// leaf (at most `eps`).
    pub fn approximate(&mut self, f: Add, eps: f64, prescribed: &[f64]) -> AddResult<(Add, f64)> {
        if eps.is_nan() || eps < 0.0 {
            return Err(AddError::Invalid(format!("approximation tolerance {eps}")));
        }
        let vals = self.leaf_values(f)?;
        if eps == 0.0 {
            return Ok((f, 0.0));
        }
        let mut rep: HashMap<u64, f64> = HashMap::new();
        let mut err = 0.0f64;
        // Leaves within eps of a prescribed value snap to it (the nearest one).
        let mut rest = Vec::with_capacity(vals.len());
        for &x in &vals {
            let near = prescribed
                .iter()
                .copied()
                .filter(|p| (p - x).abs() <= eps)
                .min_by(|a, b| (a - x).abs().total_cmp(&(b - x).abs()));
            match near {
                Some(p) => {
                    err = err.max((x - p).abs());
                    rep.insert(x.to_bits(), p);
                }
                None => rest.push(x),
            }
        }
        let vals = rest;
        let mut i = 0;
        while i < vals.len() {
            let lo = vals[i];
            let mut j = i;
            while j + 1 < vals.len() && vals[j + 1] - lo <= 2.0 * eps {
                j += 1;
            }
            let hi = vals[j];
            let target = lo + (hi - lo) / 2.0;
            for &x in &vals[i..=j] {
                err = err.max((x - target).abs());
                rep.insert(x.to_bits(), target);
            }
            i = j + 1;
        }
        let g = self.map_leaves(f, |x| rep[&x.to_bits()])?;
        Ok((g, err))
    }

    /// Merges leaves within `eps` downwards: leaves are sorted and grouped greedily
    /// so that every group spans at most `eps`, and each leaf becomes its group's
    /// smallest value. The result is never above `f` (so an approximated lower
    /// bound stays a lower bound) and at most `eps` below it. Returns the new
    /// diagram and the largest change made.
    pub fn approximate_down(&mut self, f: Add, eps: f64) -> AddResult<(Add, f64)> {
        if eps.is_nan() || eps < 0.0 {
            return Err(AddError::Invalid(format!("approximation tolerance {eps}")));
        }
        let vals = self.leaf_values(f)?;
        if eps == 0.0 || vals.len() < 2 {
            return Ok((f, 0.0));
        }
        let mut rep: HashMap<u64, f64> = HashMap::new();
        let mut err = 0.0f64;
        let mut i = 0;
        while i < vals.len() {
            let lo = vals[i];
            let mut j = i;
            while j + 1 < vals.len() && vals[j + 1] - lo <= eps {
                j += 1;
            }
            for &x in &vals[i..=j] {
                err = err.max(x - lo);
                rep.insert(x.to_bits(), lo);
            }
            i = j + 1;
        }
        if err == 0.0 {
            return Ok((f, 0.0));
        }
        let g = self.map_leaves(f, |x| rep[&x.to_bits()])?;
        Ok((g, err))
    }

    /// The diagram of a dense table over `vars`: `table` is in row-major order with
    /// `vars[0]` most significant. Builds bottom-up without intermediate diagrams.
    pub fn from_dense(&mut self, vars: &[Var], table: &[f64]) -> AddResult<Add> {
        let mut size = 1usize;
        for &v in vars {
            self.check_var(v)?;
            size = size
                .checked_mul(self.arity(v))
                .ok_or_else(|| AddError::Invalid("dense table too large".into()))?;
        }
        if table.len() != size {
            return Err(AddError::Invalid(format!(
                "dense table has {} entries, expected {size}",
                table.len()
            )));
        }
        let mut sorted = vars.to_vec();
        sorted.sort_by_key(|v| v.0);
        sorted.dedup();
        if sorted.len() != vars.len() {
            return Err(AddError::Invalid("repeated variable in dense table".into()));
        }
        if vars.windows(2).all(|w| w[0].0 < w[1].0) {
            let levels: Vec<u32> = vars.iter().map(|v| v.0).collect();
            return self.build_table(&levels, table);
        }
        let r = self.dense_rec(vars, table)?;
        Ok(self.wrap(r))
    }

    fn dense_rec(&mut self, vars: &[Var], table: &[f64]) -> AddResult<u32> {
        if vars.is_empty() {
            return self.leaf(table[0]);
        }
        let v = vars[0];
        let ar = self.arity(v);
        let stride = table.len() / ar;
        let mut kids = Vec::with_capacity(ar);
        for j in 0..ar {
            kids.push(self.dense_rec(&vars[1..], &table[j * stride..(j + 1) * stride])?);
        }
        self.mux_rec(v.0, &kids)
    }

    /// The size of a table of `f` over `vars` and their levels, sorted; an
    /// error (naming the `what` table) for an unknown or repeated variable, a
    /// size past `usize`, or a variable of `f` that is not in `vars`.
    fn table_levels(&self, id: u32, vars: &[Var], what: &str) -> AddResult<(usize, Vec<u32>)> {
        let mut size = 1usize;
        for &v in vars {
            self.check_var(v)?;
            size = size
                .checked_mul(self.arity(v))
                .ok_or_else(|| AddError::Invalid(format!("{what} table too large")))?;
        }
        let mut levels: Vec<u32> = vars.iter().map(|v| v.0).collect();
        levels.sort_unstable();
        levels.dedup();
        if levels.len() != vars.len() {
            return Err(AddError::Invalid(format!(
                "repeated variable in {what} table"
            )));
        }
        if let Some(v) = self.first_level_outside(id, &levels) {
            return Err(AddError::Invalid(format!(
                "the diagram depends on `{}`, which is not in the table",
                self.vars[v as usize].name
            )));
        }
        Ok((size, levels))
    }

    /// The dense table of `f` over `vars` (row-major, `vars[0]` most significant).
    /// An error when `f` depends on other variables.
    pub fn to_dense(&self, f: Add, vars: &[Var]) -> AddResult<Vec<f64>> {
        let id = self.raw(f)?;
        let (size, levels) = self.table_levels(id, vars, "dense")?;
        if vars.iter().map(|v| v.0).eq(levels.iter().copied()) {
            return Ok(self.table_of(id, &levels).data);
        }
        let n = self.var_count();
        let mut assign = vec![0usize; n];
        let mut out = Vec::with_capacity(size);
        for idx in 0..size {
            let mut rest = idx;
            for &v in vars.iter().rev() {
                let ar = self.arity(v);
                assign[v.index()] = rest % ar;
                rest /= ar;
            }
            out.push(self.eval(f, &assign)?);
        }
        Ok(out)
    }

    /// The nonzero entries of `f`'s table over `vars` as `(index, value)`,
    /// by ascending row-major index (`vars[0]` most significant): the entries
    /// of [`to_dense`](Self::to_dense) that are not zero, found without
    /// visiting the zero regions of the diagram, so the cost follows the
    /// number of nonzero entries, not the table's size; `None` as soon as
    /// there are more than `limit`. An error when `f` depends on other
    /// variables or the index would overflow.
    pub fn to_sparse(
        &self,
        f: Add,
        vars: &[Var],
        limit: usize,
    ) -> AddResult<Option<Vec<(usize, f64)>>> {
        let id = self.raw(f)?;
        let (_, levels) = self.table_levels(id, vars, "sparse")?;
        // Strides of the caller's order, then the variables in level order.
        let mut stride = vec![0usize; vars.len()];
        let mut acc = 1usize;
        for (i, v) in vars.iter().enumerate().rev() {
            stride[i] = acc;
            acc *= self.arity(*v);
        }
        let mut order: Vec<(u32, usize)> = vars.iter().map(|v| v.0).zip(stride).collect();
        order.sort_unstable();
        let mut out = Vec::new();
        if !self.sparse_rec(id, &order, 0, limit, &mut out) {
            return Ok(None);
        }
        if !vars.iter().map(|v| v.0).eq(levels.iter().copied()) {
            out.sort_unstable_by_key(|e| e.0);
        }
        Ok(Some(out))
    }

    /// Appends the nonzero entries below `id`; false once past `limit`.
    fn sparse_rec(
        &self,
        id: u32,
        order: &[(u32, usize)],
        base: usize,
        limit: usize,
        out: &mut Vec<(usize, f64)>,
    ) -> bool {
        if Self::is_leaf(id) && self.leaf_value(id) == 0.0 {
            return true;
        }
        let Some((&(level, stride), rest)) = order.split_first() else {
            out.push((base, self.leaf_value(id)));
            return out.len() <= limit;
        };
        let arity = self.arity_of_level(level);
        let on_level = !Self::is_leaf(id) && self.level(id) == level;
        for j in 0..arity {
            let kid = if on_level { self.kids(id)[j] } else { id };
            if !self.sparse_rec(kid, rest, base + j * stride, limit, out) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hash-map memo (used for stores above [`SCRATCH_NODES`]) and the array
    /// memo give the same expectations, bit for bit.
    #[test]
    fn both_memos_agree() {
        let mut m = Manager::new();
        let vars: Vec<Var> = (0..6)
            .map(|i| m.new_var(&format!("x{i}"), 2 + i % 3).unwrap())
            .collect();
        let mut fs = Vec::new();
        let mut f = m.constant(0.5).unwrap();
        for (i, &v) in vars.iter().enumerate() {
            let n = m.arity(v);
            let kids: Vec<Add> = (0..n)
                .map(|j| m.constant((i * 7 + j * 3) as f64 * 0.25 - 1.0).unwrap())
                .collect();
            let d = m.decision(v, &kids).unwrap();
            f = if i % 2 == 0 {
                m.plus(f, d).unwrap()
            } else {
                m.times(f, d).unwrap()
            };
            fs.push(f);
        }
        let marg: Vec<Vec<f64>> = vars
            .iter()
            .map(|&v| {
                let n = m.arity(v);
                (0..n)
                    .map(|j| (j + 1) as f64 / (n * (n + 1) / 2) as f64)
                    .collect()
            })
            .collect();
        let fast = m.expectations(&fs, &marg).unwrap();
        let mut memo = HashMap::new();
        for (k, &f) in fs.iter().enumerate() {
            let id = m.raw(f).unwrap();
            let slow = m.expect_rec(id, &marg, &mut memo).unwrap();
            assert_eq!(fast[k].to_bits(), slow.to_bits(), "diagram {k}");
        }
    }
}
