//! The running maximum and its argument in one pass: the step of a Bellman
//! backup that folds one more Q-function into the value and the policy.

use hashbrown::HashMap;

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager};

/// Memo of one [`Manager::max_with_choice`] call.
type Memo = HashMap<(u32, u32, u32), (u32, u32)>;

impl Manager {
    /// Folds `f` into a running maximum `best` whose argument is `choice`:
    /// returns `max(best, f)` and the diagram that is `index` where
    /// `f - best >= -tie` and `choice` elsewhere. The same as
    /// `max(best, f)` and `ite(threshold(f - best, -tie), index, choice)`,
    /// in one traversal instead of four, except that equal values count as a
    /// difference of 0 even when they are infinite (where `minus` would give
    /// NaN), and sub-diagrams that `best` and `f` share are not traversed (Q-functions
    /// of different actions often share most of their structure). A NaN `tie` is
    /// [`AddError::NaN`].
    pub fn max_with_choice(
        &mut self,
        best: Add,
        choice: Add,
        f: Add,
        index: f64,
        tie: f64,
    ) -> AddResult<(Add, Add)> {
        let (b, c, g) = (self.raw(best)?, self.raw(choice)?, self.raw(f)?);
        if tie.is_nan() {
            return Err(AddError::NaN);
        }
        let idx = self.leaf(index)?;
        let mut memo = Memo::new();
        let (v, p) = self.max_choice_rec(b, c, g, idx, tie, &mut memo)?;
        Ok((self.wrap(v), self.wrap(p)))
    }

    fn max_choice_rec(
        &mut self,
        b: u32,
        c: u32,
        g: u32,
        idx: u32,
        tie: f64,
        memo: &mut Memo,
    ) -> AddResult<(u32, u32)> {
        if b == g {
            return Ok((b, if 0.0 >= -tie { idx } else { c }));
        }
        if Self::is_leaf(b) && Self::is_leaf(g) {
            let (x, y) = (self.leaf_value(b), self.leaf_value(g));
            // Distinct leaves: `y - x` is a number (NaN needs equal infinities).
            let v = if y > x { g } else { b };
            return Ok((v, if y - x >= -tie { idx } else { c }));
        }
        if let Some(&r) = memo.get(&(b, c, g)) {
            return Ok(r);
        }
        let v = self.level(b).min(self.level(g)).min(self.level(c));
        let ar = self.arity_of_level(v);
        // Binary children in place; wider nodes in vectors (which allocate only
        // when pushed to).
        let (mut two_v, mut two_p) = ([0u32; 2], [0u32; 2]);
        let (mut vs, mut ps) = (Vec::new(), Vec::new());
        for j in 0..ar {
            let (x, y) = self.max_choice_rec(
                self.cof(b, v, j),
                self.cof(c, v, j),
                self.cof(g, v, j),
                idx,
                tie,
                memo,
            )?;
            if ar == 2 {
                (two_v[j], two_p[j]) = (x, y);
            } else {
                vs.push(x);
                ps.push(y);
            }
        }
        let r = if ar == 2 {
            (self.mk(v, &two_v)?, self.mk(v, &two_p)?)
        } else {
            (self.mk(v, &vs)?, self.mk(v, &ps)?)
        };
        memo.insert((b, c, g), r);
        Ok(r)
    }
}
