//! The running maximum and its argument in one pass: the step of a Bellman
//! backup that folds one more Q-function into the value and the policy.

use hashbrown::HashMap;

use crate::error::{AddError, AddResult};
use crate::manager::{Add, Manager};

/// Memo of one [`Manager::max_with_choices`] call.
type Memo = HashMap<(u32, u32, u32, u32), (u32, u32)>;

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
        let idx = self.constant(index)?;
        self.max_with_choices(best, choice, f, idx, tie)
    }

    /// [`max_with_choice`](Self::max_with_choice) where `f` brings a choice
    /// diagram of its own (`f_choice`, taken where `f` wins) instead of one
    /// index: how partial maxima, each with its argument, are combined.
    pub fn max_with_choices(
        &mut self,
        best: Add,
        choice: Add,
        f: Add,
        f_choice: Add,
        tie: f64,
    ) -> AddResult<(Add, Add)> {
        let (b, c, g, gc) = (
            self.raw(best)?,
            self.raw(choice)?,
            self.raw(f)?,
            self.raw(f_choice)?,
        );
        if tie.is_nan() {
            return Err(AddError::NaN);
        }
        let mut memo = Memo::new();
        let (v, p) = self.max_choice_rec([b, c, g, gc], tie, &mut memo)?;
        Ok((self.wrap(v), self.wrap(p)))
    }

    /// `ops` = (best, choice, f, f's choice).
    fn max_choice_rec(
        &mut self,
        ops: [u32; 4],
        tie: f64,
        memo: &mut Memo,
    ) -> AddResult<(u32, u32)> {
        let [b, c, g, gc] = ops;
        if b == g {
            return Ok((b, if 0.0 >= -tie { gc } else { c }));
        }
        if Self::is_leaf(b) && Self::is_leaf(g) {
            let (x, y) = (self.leaf_value(b), self.leaf_value(g));
            // Distinct leaves: `y - x` is a number (NaN needs equal infinities).
            let v = if y > x { g } else { b };
            return Ok((v, if y - x >= -tie { gc } else { c }));
        }
        if let Some(&r) = memo.get(&(b, c, g, gc)) {
            return Ok(r);
        }
        let v = ops
            .iter()
            .map(|&x| self.level(x))
            .min()
            .expect("four operands");
        let ar = self.arity_of_level(v);
        // Binary children in place; wider nodes in vectors (which allocate only
        // when pushed to).
        let (mut two_v, mut two_p) = ([0u32; 2], [0u32; 2]);
        let (mut vs, mut ps) = (Vec::new(), Vec::new());
        for j in 0..ar {
            let sub = ops.map(|x| self.cof(x, v, j));
            let (x, y) = self.max_choice_rec(sub, tie, memo)?;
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
        memo.insert((b, c, g, gc), r);
        Ok(r)
    }
}
