//! Cofactors (restrict) and variable renaming.

use hashbrown::HashMap;

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager, Var};

impl Manager {
    /// The cofactor of `f` with each listed variable fixed to its value.
    pub fn restrict(&mut self, f: Add, assignment: &[(Var, usize)]) -> AddResult<Add> {
        let a = self.raw(f)?;
        let mut fixed: Vec<Option<usize>> = vec![None; self.var_count()];
        for &(v, x) in assignment {
            self.check_value(v, x)?;
            fixed[v.index()] = Some(x);
        }
        let mut memo = HashMap::new();
        let r = self.restrict_rec(a, &fixed, &mut memo)?;
        Ok(self.wrap(r))
    }

    fn restrict_rec(
        &mut self,
        f: u32,
        fixed: &[Option<usize>],
        memo: &mut HashMap<u32, u32>,
    ) -> AddResult<u32> {
        if Self::is_leaf(f) {
            return Ok(f);
        }
        if let Some(&r) = memo.get(&f) {
            return Ok(r);
        }
        let v = self.level(f);
        let r = if let Some(x) = fixed[v as usize] {
            let k = self.cof(f, v, x);
            self.restrict_rec(k, fixed, memo)?
        } else {
            let kids = self.kids(f).to_vec();
            let mut out = Vec::with_capacity(kids.len());
            for k in kids {
                out.push(self.restrict_rec(k, fixed, memo)?);
            }
            self.mk(v, &out)?
        };
        memo.insert(f, r);
        Ok(r)
    }

    /// Renames variables: every `from` is replaced by its `to` (for example
    /// priming or unpriming). Pairs must have equal domain sizes and the map must be
    /// injective on `f`'s support. Order-preserving maps rebuild nodes directly;
    /// others go through the general decision-node construction.
    pub fn rename(&mut self, f: Add, pairs: &[(Var, Var)]) -> AddResult<Add> {
        let a = self.raw(f)?;
        let n = self.var_count();
        let mut map: Vec<u32> = (0..n as u32).collect();
        for &(x, y) in pairs {
            self.check_var(x)?;
            self.check_var(y)?;
            if self.arity(x) != self.arity(y) {
                return Err(AddError::Invalid(format!(
                    "cannot rename `{}` ({} values) to `{}` ({} values)",
                    self.var_name(x),
                    self.arity(x),
                    self.var_name(y),
                    self.arity(y)
                )));
            }
            map[x.index()] = y.0;
        }
        let support = self.support(f)?;
        let mut targets: Vec<u32> = support.iter().map(|v| map[v.index()]).collect();
        targets.sort_unstable();
        let len = targets.len();
        targets.dedup();
        if targets.len() != len {
            return Err(AddError::Invalid(
                "renaming is not injective on the support".into(),
            ));
        }
        let mut memo = HashMap::new();
        let r = self.rename_rec(a, &map, &mut memo)?;
        Ok(self.wrap(r))
    }

    fn rename_rec(&mut self, f: u32, map: &[u32], memo: &mut HashMap<u32, u32>) -> AddResult<u32> {
        if Self::is_leaf(f) {
            return Ok(f);
        }
        if let Some(&r) = memo.get(&f) {
            return Ok(r);
        }
        let v = self.level(f);
        let kids = self.kids(f).to_vec();
        let mut out = Vec::with_capacity(kids.len());
        for k in kids {
            out.push(self.rename_rec(k, map, memo)?);
        }
        let r = self.mux_rec(map[v as usize], &out)?;
        memo.insert(f, r);
        Ok(r)
    }
}
