//! Edge cases and error values: constants, absent variables, empty sets, NaN and
//! infinities, the node limit, foreign and stale handles, bad arguments and
//! malformed tables. Every misuse must be an error value, never a panic.

mod common;

use add::{
    AbstractOp, Add, AddError, AddTable, BinOp, Manager, TableNode, TableVar, UnaryOp, Var,
    MAX_ARITY,
};
use common::*;

const INF: f64 = f64::INFINITY;

fn mgr(arities: &[usize]) -> (Manager, Space) {
    let mut m = Manager::new();
    let s = Space::declare(&mut m, arities);
    (m, s)
}

#[test]
fn constants() {
    let mut m = Manager::new();
    assert_eq!(m.constant(0.0).unwrap(), m.zero());
    assert_eq!(
        m.constant(-0.0).unwrap(),
        m.zero(),
        "-0.0 and 0.0 are one leaf"
    );
    assert_eq!(m.constant(1.0).unwrap(), m.one());
    assert_ne!(m.zero(), m.one());
    assert_eq!(m.constant_value(m.zero()).unwrap(), Some(0.0));
    assert_eq!(m.constant_value(m.one()).unwrap(), Some(1.0));
    let a = m.constant(2.5).unwrap();
    let b = m.constant(-4.0).unwrap();
    assert_eq!(m.constant(2.5).unwrap(), a, "leaves are hash-consed");
    for op in [
        BinOp::Plus,
        BinOp::Minus,
        BinOp::Times,
        BinOp::Divide,
        BinOp::Max,
        BinOp::Min,
    ] {
        for (x, y, fx, fy) in [(a, b, 2.5, -4.0), (b, a, -4.0, 2.5), (a, a, 2.5, 2.5)] {
            let r = m.apply(op, x, y).unwrap();
            assert_eq!(
                m.constant_value(r).unwrap(),
                Some(bin(op, fx, fy)),
                "{op:?}"
            );
            assert_eq!(m.node_count(r).unwrap(), 1);
        }
    }
    // Results that are -0.0 are the zero leaf.
    let m1 = m.constant(-1.0).unwrap();
    let z = m.times(m.zero(), m1).unwrap();
    assert_eq!(z, m.zero());
    let z2 = m.unary(UnaryOp::Neg, m.zero()).unwrap();
    assert_eq!(z2, m.zero());
    let z3 = m.scale(m1, -0.0).unwrap();
    assert_eq!(z3, m.zero());
    let neg = m.constant(-0.0).unwrap();
    let inf = m.divide(m.one(), neg).unwrap();
    assert_eq!(
        m.constant_value(inf).unwrap(),
        Some(INF),
        "1 / (-0.0) is 1 / 0 = +inf since -0.0 is stored as 0.0"
    );
    // Queries on constants.
    assert_eq!(m.leaf_values(a).unwrap(), vec![2.5]);
    assert_eq!(m.leaf_min(a).unwrap(), 2.5);
    assert_eq!(m.leaf_max(a).unwrap(), 2.5);
    assert_eq!(m.leaf_count(a).unwrap(), 1);
    assert_eq!(m.node_count(a).unwrap(), 1);
    assert_eq!(m.internal_node_count(a).unwrap(), 0);
    assert_eq!(m.support(a).unwrap(), Vec::<Var>::new());
    assert_eq!(m.eval(a, &[]).unwrap(), 2.5);
    let no_marg: [Vec<f64>; 0] = [];
    assert_eq!(m.expectation(a, &no_marg).unwrap(), 2.5);
    assert_eq!(m.top_var(a).unwrap(), None);
    // Operations on constants with no variables declared at all.
    assert_eq!(m.sum_out(a, &[]).unwrap(), a);
    assert_eq!(
        m.multiply_sum_out(&[a, b], &[]).unwrap(),
        m.constant(-10.0).unwrap()
    );
    assert_eq!(m.ite(m.one(), a, b).unwrap(), a);
    assert_eq!(m.ite(m.zero(), a, b).unwrap(), b);
    assert_eq!(m.ite(b, a, b).unwrap(), a, "any non-zero condition is true");
    let t = m.export(&[a]).unwrap();
    assert_eq!(m.import(&t).unwrap(), vec![a]);
    // Constants over a manager with variables.
    let x = m.new_var("x", 3).unwrap();
    let c = m.constant(7.0).unwrap();
    assert_eq!(m.sum_out(c, &[x]).unwrap(), m.constant(21.0).unwrap());
    assert_eq!(m.product_out(c, &[x]).unwrap(), m.constant(343.0).unwrap());
    assert_eq!(m.max_out(c, &[x]).unwrap(), c);
    assert_eq!(m.min_out(c, &[x]).unwrap(), c);
    assert_eq!(m.var_table(x, &[7.0, 7.0, 7.0]).unwrap(), c, "reduced");
    assert_eq!(m.decision(x, &[c, c, c]).unwrap(), c);
    assert_eq!(m.rename(c, &[(x, x)]).unwrap(), c);
    assert_eq!(m.restrict(c, &[(x, 2)]).unwrap(), c);
}

#[test]
fn variable_absent_from_one_operand() {
    let (mut m, s) = mgr(&[2, 3, 4]);
    let [x, y, z] = [s.vars[0], s.vars[1], s.vars[2]];
    let fx = m.var_table(x, &[1.0, 2.0]).unwrap();
    let fz = m.var_table(z, &[10.0, 20.0, 30.0, 40.0]).unwrap();
    let dfx: Vec<f64> = (0..s.size)
        .map(|i| [1.0, 2.0][s.assignment(i)[0]])
        .collect();
    let dfz: Vec<f64> = (0..s.size)
        .map(|i| [10.0, 20.0, 30.0, 40.0][s.assignment(i)[2]])
        .collect();
    for op in [
        BinOp::Plus,
        BinOp::Minus,
        BinOp::Times,
        BinOp::Divide,
        BinOp::Max,
        BinOp::Min,
    ] {
        let r = m.apply(op, fx, fz).unwrap();
        check(&m, &s, r, &s.binop(op, &dfx, &dfz), &format!("{op:?}"));
        let r = m.apply(op, fz, fx).unwrap();
        check(
            &m,
            &s,
            r,
            &s.binop(op, &dfz, &dfx),
            &format!("{op:?} swapped"),
        );
    }
    let p = m.times(fx, fz).unwrap();
    assert_eq!(m.support(p).unwrap(), vec![x, z]);
    // Summing out a variable absent everywhere multiplies by its domain size.
    let r = m.sum_out(p, &[y]).unwrap();
    let want = s.binop(
        BinOp::Times,
        &s.binop(BinOp::Times, &dfx, &dfz),
        &s.constant(3.0),
    );
    check(&m, &s, r, &want, "sum_out absent y");
    let r = m.mul_sum_out(fx, fz, &[y]).unwrap();
    check(&m, &s, r, &want, "mul_sum_out absent y");
    let r = m.mul_sum_out(fx, fz, &[x, y]).unwrap();
    let want = s.abstract_vars(AbstractOp::Sum, &s.binop(BinOp::Times, &dfx, &dfz), &[0, 1]);
    check(&m, &s, r, &want, "mul_sum_out x and absent y");
    // max/min out over an absent variable: identity.
    assert_eq!(m.max_out(p, &[y]).unwrap(), p);
    assert_eq!(m.min_out(p, &[y]).unwrap(), p);
    // product_out over an absent variable: power.
    let r = m.product_out(fx, &[y]).unwrap();
    check(
        &m,
        &s,
        r,
        &s.unary(
            UnaryOp::MulConst(1.0),
            &dfx.iter().map(|v| v * v * v).collect::<Vec<_>>(),
        ),
        "product_out absent",
    );
    // Restricting a variable f does not depend on.
    assert_eq!(m.restrict(fx, &[(y, 2), (z, 3)]).unwrap(), fx);
    // multiply_sum_out with an order variable no factor mentions.
    let r = m.multiply_sum_out(&[fx], &[y, x]).unwrap();
    assert_eq!(m.constant_value(r).unwrap(), Some(9.0));
    // eval ignores entries of variables f does not depend on, even out-of-range ones.
    assert_eq!(m.eval(fx, &[1, 99, 99]).unwrap(), 2.0);
}

#[test]
fn empty_variable_sets() {
    let (mut m, s) = mgr(&[2, 3, 2]);
    let f = m
        .from_dense(
            &s.vars,
            &(0..s.size).map(|i| (i % 5) as f64).collect::<Vec<_>>(),
        )
        .unwrap();
    let g = m.var_table(s.vars[1], &[1.0, -1.0, 2.0]).unwrap();
    for op in [
        AbstractOp::Sum,
        AbstractOp::Max,
        AbstractOp::Min,
        AbstractOp::Product,
    ] {
        assert_eq!(m.abstract_vars(op, f, &[]).unwrap(), f, "{op:?}");
    }
    assert_eq!(m.sum_out(f, &[]).unwrap(), f);
    assert_eq!(m.max_out(f, &[]).unwrap(), f);
    assert_eq!(m.min_out(f, &[]).unwrap(), f);
    assert_eq!(m.product_out(f, &[]).unwrap(), f);
    let fg = m.times(f, g).unwrap();
    assert_eq!(m.mul_sum_out(f, g, &[]).unwrap(), fg);
    assert_eq!(m.multiply_sum_out(&[f, g], &[]).unwrap(), fg);
    assert_eq!(m.multiply_sum_out(&[f], &[]).unwrap(), f);
    assert_eq!(m.multiply_sum_out(&[], &[]).unwrap(), m.one());
    let r = m.multiply_sum_out(&[], &[s.vars[1]]).unwrap();
    assert_eq!(m.constant_value(r).unwrap(), Some(3.0));
    assert_eq!(m.restrict(f, &[]).unwrap(), f);
    assert_eq!(m.rename(f, &[]).unwrap(), f);
    assert_eq!(m.fold(BinOp::Plus, &[]).unwrap(), None);
    assert_eq!(m.fold(BinOp::Plus, &[f]).unwrap(), Some(f));
    // from_dense over no variables: a constant.
    assert_eq!(m.from_dense(&[], &[4.0]).unwrap(), m.constant(4.0).unwrap());
    assert!(m.from_dense(&[], &[]).is_err());
}

#[test]
fn nan_is_refused() {
    let (mut m, s) = mgr(&[2, 3]);
    let [x, y] = [s.vars[0], s.vars[1]];
    assert_eq!(m.constant(f64::NAN), Err(AddError::NaN));
    assert_eq!(m.var_table(x, &[1.0, f64::NAN]), Err(AddError::NaN));
    assert_eq!(m.from_dense(&[x], &[f64::NAN, 0.0]), Err(AddError::NaN));
    let inf = m.constant(INF).unwrap();
    let ninf = m.constant(-INF).unwrap();
    assert_eq!(m.minus(inf, inf), Err(AddError::NaN), "inf - inf");
    assert_eq!(m.plus(inf, ninf), Err(AddError::NaN), "inf + -inf");
    assert_eq!(m.divide(inf, inf), Err(AddError::NaN), "inf / inf");
    // 0 * x = 0 by the crate's convention, infinities included.
    assert_eq!(m.times(inf, m.zero()).unwrap(), m.zero(), "inf * 0");
    assert_eq!(m.divide(m.zero(), m.zero()), Err(AddError::NaN), "0 / 0");
    assert_eq!(m.add_const(inf, -INF), Err(AddError::NaN));
    assert_eq!(m.scale(inf, 0.0).unwrap(), m.zero());
    assert_eq!(
        m.unary(UnaryOp::AddConst(f64::NAN), m.one()),
        Err(AddError::NaN)
    );
    // Inside diagrams.
    let a = m.var_table(x, &[INF, 1.0]).unwrap();
    let b = m.var_table(x, &[-INF, 2.0]).unwrap();
    assert_eq!(m.plus(a, b), Err(AddError::NaN));
    let c = m.var_table(y, &[0.0, 1.0, 2.0]).unwrap();
    assert_eq!(m.divide(c, c), Err(AddError::NaN), "0/0 at y=0");
    let ac0 = m.times(a, c).unwrap();
    assert_eq!(
        m.eval(ac0, &[0, 0]).unwrap(),
        0.0,
        "inf * 0 at x=0, y=0 is 0"
    );
    let ac = m.plus(a, c).unwrap();
    assert_eq!(m.sum_out(ac, &[]).unwrap(), ac);
    let ab = m.var_table(x, &[INF, -INF]).unwrap();
    assert_eq!(m.sum_out(ab, &[x]), Err(AddError::NaN), "inf + -inf over x");
    assert_eq!(m.mul_sum_out(ab, m.one(), &[x]), Err(AddError::NaN));
    assert_eq!(
        m.map_leaves(c, |v| if v == 1.0 { f64::NAN } else { v }),
        Err(AddError::NaN)
    );
    assert!(matches!(
        m.approximate(c, f64::NAN, &[]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.approximate(c, -1.0, &[]),
        Err(AddError::Invalid(_))
    ));
    // The manager is still usable after NaN errors.
    let r = m.plus(a, c).unwrap();
    assert_eq!(m.eval(r, &[1, 2]).unwrap(), 3.0);
    assert_eq!(m.eval(r, &[0, 2]).unwrap(), INF);
}

/// `f - f` and `0 * f` must follow pointwise arithmetic like the constant cases:
/// where `f` is infinite, `inf - inf` and `0 * inf` are NaN, hence an error.
#[test]
fn nan_inside_diagrams_not_hidden_by_shortcuts() {
    let (mut m, s) = mgr(&[2]);
    let x = s.vars[0];
    let inf = m.constant(INF).unwrap();
    assert_eq!(m.minus(inf, inf), Err(AddError::NaN));
    let a = m.var_table(x, &[INF, 1.0]).unwrap();
    // Pointwise: at x = 0 this is inf - inf.
    assert_eq!(
        m.minus(a, a),
        Err(AddError::NaN),
        "f - f with an infinite leaf"
    );
}

#[test]
fn zero_annihilates_infinities_consistently() {
    // The documented convention: 0 * x = 0 for every x, at leaves and through the
    // zero shortcut alike, so the result does not depend on the path taken.
    let (mut m, s) = mgr(&[2]);
    let x = s.vars[0];
    let inf = m.constant(INF).unwrap();
    assert_eq!(m.times(m.zero(), inf).unwrap(), m.zero());
    let a = m.var_table(x, &[INF, 1.0]).unwrap();
    assert_eq!(
        m.times(m.zero(), a).unwrap(),
        m.zero(),
        "0 * f with an infinite leaf"
    );
    let z = m.var_table(x, &[0.0, 2.0]).unwrap();
    let r = m.times(z, a).unwrap();
    assert_eq!(m.eval(r, &[0]).unwrap(), 0.0);
    assert_eq!(m.eval(r, &[1]).unwrap(), 2.0);
    assert_eq!(m.mul_sum_out(z, a, &[x]).unwrap(), m.constant(2.0).unwrap());
}

#[test]
fn infinities_are_allowed() {
    let (mut m, s) = mgr(&[2, 3]);
    let [x, y] = [s.vars[0], s.vars[1]];
    let inf = m.constant(INF).unwrap();
    let ninf = m.constant(-INF).unwrap();
    assert_eq!(m.constant_value(inf).unwrap(), Some(INF));
    let one = m.one();
    assert_eq!(m.divide(one, m.zero()).unwrap(), inf);
    let m1 = m.constant(-1.0).unwrap();
    assert_eq!(m.divide(m1, m.zero()).unwrap(), ninf);
    let a = m.var_table(x, &[INF, 1.0]).unwrap();
    let b = m.var_table(y, &[-INF, 0.0, 5.0]).unwrap();
    let r = m.max(a, b).unwrap();
    assert_eq!(m.eval(r, &[0, 0]).unwrap(), INF);
    assert_eq!(m.eval(r, &[1, 0]).unwrap(), 1.0);
    assert_eq!(m.eval(r, &[1, 2]).unwrap(), 5.0);
    let r = m.min(a, b).unwrap();
    assert_eq!(m.leaf_min(r).unwrap(), -INF);
    assert_eq!(m.leaf_max(a).unwrap(), INF);
    let r = m.sum_out(a, &[x, y]).unwrap();
    assert_eq!(m.constant_value(r).unwrap(), Some(INF));
    let r = m.max_out(b, &[y]).unwrap();
    assert_eq!(m.constant_value(r).unwrap(), Some(5.0));
    let r = m.min_out(b, &[y]).unwrap();
    assert_eq!(m.constant_value(r).unwrap(), Some(-INF));
    let t = m.threshold(b, 0.0).unwrap();
    assert_eq!(m.to_dense(t, &[y]).unwrap(), vec![0.0, 1.0, 1.0]);
    // A zero marginal hides an infinite leaf in the expectation.
    let e = m.expectation(a, &[vec![0.0, 1.0], vec![]]).unwrap();
    assert_eq!(e, 1.0);
    let e = m.expectation(a, &[vec![0.5, 0.5], vec![]]).unwrap();
    assert_eq!(e, INF);
    let t = m.export(&[a, b]).unwrap();
    assert_eq!(m.import(&t).unwrap(), vec![a, b]);
    let json = serde_json::to_string(&t);
    // JSON cannot carry infinities as numbers; serde_json writes null. Either an
    // error or a lossy table is acceptable here; the in-memory table is exact.
    let _ = json;
}

/// A decision on a variable with more than two values whose children mention a
/// variable above it, with an infinite leaf: the function is well defined
/// (no NaN anywhere), so building it must succeed.
#[test]
fn multivalued_decision_with_infinite_child() {
    let (mut m, s) = mgr(&[2, 3]);
    let [x, y] = [s.vars[0], s.vars[1]];
    let k0 = m.var_table(x, &[INF, 1.0]).unwrap();
    let k1 = m.constant(2.0).unwrap();
    let k2 = m.constant(3.0).unwrap();
    let r = m.decision(y, &[k0, k1, k2]);
    let r = r.expect("decision(y, [ite on x with inf, 2, 3])");
    assert_eq!(
        m.to_dense(r, &[x, y]).unwrap(),
        vec![INF, 2.0, 3.0, 1.0, 2.0, 3.0]
    );
}

/// The same construction reached through `from_dense` with the variables given
/// out of level order (a 3-valued variable first, a variable above it second).
#[test]
fn multivalued_infinite_leaf_from_dense_out_of_order() {
    let (mut m, s) = mgr(&[3, 2, 3]);
    let [_, x, b] = [s.vars[0], s.vars[1], s.vars[2]];
    // Binary outer variable: fine.
    let r = m
        .from_dense(&[x, s.vars[0]], &[INF, 1.0, 2.0, 3.0, 4.0, 5.0])
        .unwrap();
    assert_eq!(m.eval(r, &[0, 0, 0]).unwrap(), INF);
    // 3-valued outer variable b below x.
    let r = m.from_dense(&[b, x], &[INF, 1.0, 2.0, 3.0, 4.0, 5.0]);
    let r = r.expect("from_dense([b, x]) with an infinite entry");
    assert_eq!(
        m.to_dense(r, &[b, x]).unwrap(),
        vec![INF, 1.0, 2.0, 3.0, 4.0, 5.0]
    );
}

/// And through a non-order-preserving rename onto a 3-valued variable.
#[test]
fn multivalued_infinite_leaf_rename() {
    let (mut m, s) = mgr(&[3, 2, 3]);
    let [a, x, b] = [s.vars[0], s.vars[1], s.vars[2]];
    // A function of (a, x), a above x; rename a -> b, which is below x.
    let f = m
        .from_dense(&[a, x], &[INF, 1.0, 2.0, 3.0, 4.0, 5.0])
        .unwrap();
    let g = m
        .rename(f, &[(a, b)])
        .expect("rename a -> b below x, infinite leaf");
    assert_eq!(
        m.to_dense(g, &[b, x]).unwrap(),
        vec![INF, 1.0, 2.0, 3.0, 4.0, 5.0]
    );
}

/// `sum_i 2^i x_i`: as many distinct leaves as assignments.
fn build(m: &mut Manager, vars: &[Var]) -> Result<Add, AddError> {
    let mut acc = m.zero();
    for (i, &v) in vars.iter().enumerate() {
        let t = m.var_table(v, &[0.0, (1u64 << i) as f64])?;
        acc = m.plus(acc, t)?;
    }
    Ok(acc)
}

/// A manager with `n` binary variables and a small diagram over the first.
fn binary_space(n: usize) -> (Manager, Vec<Var>, Add) {
    let mut m = Manager::new();
    let vars: Vec<Var> = (0..n)
        .map(|i| m.new_var(&format!("x{i}"), 2).unwrap())
        .collect();
    let small = m.var_table(vars[0], &[3.0, 4.0]).unwrap();
    (m, vars, small)
}

#[test]
fn node_limit() {
    let n = 16;
    let (mut m, vars, small) = binary_space(n);
    let base = m.stats();
    let limit = base.nodes + base.leaves + 200;
    m.set_node_limit(Some(limit));
    assert_eq!(m.node_limit(), Some(limit));
    // 2^16 distinct leaves: far beyond the limit.
    let r = build(&mut m, &vars);
    assert_eq!(r, Err(AddError::NodeLimit { limit }));
    let st = m.stats();
    assert!(st.nodes + st.leaves <= limit);
    // Still consistent: an existing diagram is intact and small ops work.
    assert_eq!(m.eval(small, &vec![1; n]).unwrap(), 4.0);
    let same = m.max(small, small).unwrap();
    assert_eq!(same, small);
    // The store is full: even a new leaf is refused.
    assert_eq!(m.plus(small, small), Err(AddError::NodeLimit { limit }));
    let mut roots = vec![small];
    m.gc(&mut roots).unwrap();
    let two = m.plus(roots[0], roots[0]).unwrap();
    assert_eq!(m.eval(two, &vec![0; n]).unwrap(), 6.0);
    roots.push(two);
    // Collect, raise the limit, retry: the same build succeeds.
    m.gc(&mut roots).unwrap();
    let st = m.stats();
    assert!(st.nodes + st.leaves < limit);
    assert!(build(&mut m, &vars).is_err(), "still too small after gc");
    m.gc(&mut roots).unwrap();
    m.set_node_limit(Some(1 << 20));
    let r = build(&mut m, &vars).unwrap();
    assert_eq!(m.leaf_count(r).unwrap(), 1 << n);
    for k in [0usize, 1, 12345, 65535] {
        let a: Vec<usize> = (0..n).map(|i| (k >> i) & 1).collect();
        assert_eq!(m.eval(r, &a).unwrap(), k as f64);
    }
    assert_eq!(m.eval(roots[0], &vec![0; n]).unwrap(), 3.0);
    m.set_node_limit(None);
    assert_eq!(m.node_limit(), None);
    // A tiny limit: even a fresh leaf fails, but existing leaves are found.
    let mut roots2 = vec![r];
    m.gc(&mut roots2).unwrap();
    let st = m.stats();
    m.set_node_limit(Some(st.nodes + st.leaves));
    assert_eq!(
        m.constant(0.123),
        Err(AddError::NodeLimit {
            limit: st.nodes + st.leaves
        })
    );
    assert_eq!(m.constant(1.0).unwrap(), m.one());
    assert_eq!(m.constant(7.0).unwrap(), m.constant(7.0).unwrap());
}

/// A build limit stops an operation that would pass it (as an error, the
/// manager consistent); below it, or without it, the same operation succeeds.
#[test]
fn build_limit() {
    let n = 16;
    let (mut m, vars, small) = binary_space(n);
    // 2^16 distinct leaves and as many nodes: far more than 10000 constructions.
    let limit = m.built() + 10_000;
    m.set_build_limit(Some(limit));
    assert_eq!(build(&mut m, &vars), Err(AddError::BuildLimit { limit }));
    assert!(
        m.built() <= limit + 8192,
        "checked every few thousand constructions"
    );
    assert_eq!(m.eval(small, &vec![1; n]).unwrap(), 4.0);
    let mut roots = vec![small];
    m.gc(&mut roots).unwrap();
    // Room enough: the same build succeeds.
    m.set_build_limit(Some(m.built() + 1_000_000));
    let r = build(&mut m, &vars).unwrap();
    assert_eq!(m.leaf_count(r).unwrap(), 1 << n);
    m.set_build_limit(None);
    let again = build(&mut m, &vars).unwrap();
    assert_eq!(again, r);
}

#[test]
fn foreign_handles_are_refused() {
    let (mut m1, s1) = mgr(&[2, 3]);
    let (mut m2, s2) = mgr(&[2, 3]);
    let f1 = m1.var_table(s1.vars[0], &[1.0, 2.0]).unwrap();
    let f2 = m2.var_table(s2.vars[0], &[1.0, 2.0]).unwrap();
    assert_ne!(m1.zero(), m2.zero(), "handles carry their manager");
    assert_ne!(f1, f2);
    assert!(!m2.is_valid(f1));
    let e = Err(AddError::ForeignHandle);
    assert_eq!(m2.plus(f1, f2), e);
    assert_eq!(m2.plus(f2, f1), e);
    assert_eq!(m2.plus(m1.zero(), f2), e);
    assert_eq!(m2.unary(UnaryOp::Neg, f1), e);
    assert_eq!(m2.ite(f1, f2, f2), e);
    assert_eq!(m2.ite(f2, f1, f2), e);
    assert_eq!(m2.decision(s2.vars[0], &[f2, f1]), e);
    assert_eq!(m2.restrict(f1, &[]), e);
    assert_eq!(m2.sum_out(f1, &[]), e);
    assert_eq!(m2.mul_sum_out(f2, f1, &[]), e);
    assert_eq!(m2.multiply_sum_out(&[f2, f1], &[]), e);
    assert_eq!(m2.rename(f1, &[]), e);
    assert_eq!(m2.eval(f1, &[0, 0]), Err(AddError::ForeignHandle));
    assert_eq!(
        m2.expectation(f1, &[vec![0.5, 0.5], vec![]]),
        Err(AddError::ForeignHandle)
    );
    assert_eq!(m2.support(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.node_count(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.node_count_many(&[f2, f1]), Err(AddError::ForeignHandle));
    assert_eq!(m2.leaf_values(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.constant_value(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.top_var(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.children(f1), Err(AddError::ForeignHandle));
    assert_eq!(m2.map_leaves(f1, |x| x), e);
    assert_eq!(m2.approximate(f1, 0.5, &[]), Err(AddError::ForeignHandle));
    assert!(m2.export(&[f1]).is_err());
    assert!(m2.to_dot(&[("f", f1)]).is_err());
    // gc with a foreign root refuses and collects nothing.
    let mut roots = vec![f2, f1];
    assert_eq!(m2.gc(&mut roots).map(|_| ()), Err(AddError::ForeignHandle));
    assert!(m2.is_valid(f2));
    assert_eq!(m2.eval(f2, &[1, 0]).unwrap(), 2.0);
    // A table exported from one manager imports into the other (by name).
    let t = m1.export(&[f1]).unwrap();
    assert_eq!(m2.import(&t).unwrap(), vec![f2]);
}

#[test]
fn stale_handles_after_gc() {
    let (mut m, s) = mgr(&[2, 3, 2]);
    let f = m.var_table(s.vars[0], &[1.0, 2.0]).unwrap();
    let g = m.var_table(s.vars[1], &[1.0, 2.0, 3.0]).unwrap();
    let h = m.plus(f, g).unwrap();
    let old_zero = m.zero();
    let mut roots = vec![h];
    m.gc(&mut roots).unwrap();
    let h2 = roots[0];
    assert!(m.is_valid(h2));
    assert!(!m.is_valid(h), "the root's old copy is stale too");
    assert!(!m.is_valid(f) && !m.is_valid(g));
    assert!(!m.is_valid(old_zero));
    assert!(m.is_valid(m.zero()));
    let e = Err(AddError::StaleHandle);
    assert_eq!(m.plus(f, h2), e);
    assert_eq!(m.plus(h2, g), e);
    assert_eq!(m.unary(UnaryOp::Abs, f), e);
    assert_eq!(m.ite(h2, f, h2), e);
    assert_eq!(m.decision(s.vars[0], &[h2, f]), e);
    assert_eq!(m.restrict(f, &[]), e);
    assert_eq!(m.max_out(f, &[]), e);
    assert_eq!(m.mul_sum_out(h2, f, &[]), e);
    assert_eq!(m.multiply_sum_out(&[f], &[]), e);
    assert_eq!(m.rename(f, &[]), e);
    assert_eq!(m.map_leaves(f, |x| x), e);
    assert_eq!(m.eval(f, &[0, 0, 0]), Err(AddError::StaleHandle));
    assert_eq!(
        m.expectation(f, &[vec![0.5, 0.5]]),
        Err(AddError::StaleHandle)
    );
    assert_eq!(m.support(f), Err(AddError::StaleHandle));
    assert_eq!(m.leaf_max(f), Err(AddError::StaleHandle));
    assert_eq!(m.internal_node_count(f), Err(AddError::StaleHandle));
    assert_eq!(m.constant_value(old_zero), Err(AddError::StaleHandle));
    assert_eq!(m.approximate(f, 0.5, &[]), Err(AddError::StaleHandle));
    assert!(m.export(&[f]).is_err());
    assert!(m.to_dot(&[("f", f)]).is_err());
    assert_eq!(m.to_dense(f, &s.vars), Err(AddError::StaleHandle));
    // gc with a stale root refuses and collects nothing.
    let mut bad = vec![h2, f];
    assert_eq!(m.gc(&mut bad).map(|_| ()), Err(AddError::StaleHandle));
    assert!(m.is_valid(h2));
    assert_eq!(m.eval(h2, &[1, 2, 0]).unwrap(), 5.0);
    // The survivor keeps its function and is canonical.
    let f = m.var_table(s.vars[0], &[1.0, 2.0]).unwrap();
    let g = m.var_table(s.vars[1], &[1.0, 2.0, 3.0]).unwrap();
    assert_eq!(m.plus(g, f).unwrap(), h2);
    // Every root kind of the Roots trait.
    let mut tuple = (h2, Some(f), vec![g], [m.one()], Box::new(f));
    m.gc(&mut tuple).unwrap();
    assert!(m.is_valid(tuple.0) && m.is_valid(tuple.1.unwrap()) && m.is_valid(tuple.2[0]));
    assert_eq!(tuple.4.as_ref(), &tuple.1.unwrap());
    assert_eq!(m.eval(tuple.0, &[1, 2, 0]).unwrap(), 5.0);
    // An empty root set collects everything but the constants 0 and 1.
    let st = m.gc(&mut ()).unwrap();
    assert_eq!(st.nodes_after, 0);
    assert_eq!(st.leaves_after, 2);
    assert_eq!(m.stats().gcs, 3);
}

/// With zero tolerance `approximate` returns its argument; it must still refuse
/// a stale handle rather than hand it back as valid output.
#[test]
fn approximate_zero_eps_checks_handle() {
    let (mut m, s) = mgr(&[2]);
    let f = m.var_table(s.vars[0], &[1.0, 2.0]).unwrap();
    m.gc(&mut ()).unwrap();
    assert_eq!(m.approximate(f, 0.0, &[]), Err(AddError::StaleHandle));
    let (m2, _) = mgr(&[2]);
    let mut m2 = m2;
    let g = m2.var_table(Var(0), &[1.0, 2.0]).unwrap();
    assert_eq!(m.approximate(g, 0.0, &[]), Err(AddError::ForeignHandle));
}

#[test]
fn bad_variables_and_arguments() {
    let mut m = Manager::new();
    assert!(matches!(
        m.new_var("a", 1),
        Err(AddError::BadArity { arity: 1, .. })
    ));
    assert!(matches!(
        m.new_var("a", 0),
        Err(AddError::BadArity { arity: 0, .. })
    ));
    assert!(matches!(
        m.new_var_with_values("a", &["only"]),
        Err(AddError::BadArity { .. })
    ));
    assert!(matches!(
        m.new_var("a", MAX_ARITY + 1),
        Err(AddError::BadArity { max: MAX_ARITY, .. })
    ));
    assert_eq!(m.var_count(), 0, "failed declarations declare nothing");
    let x = m.new_var("x", 2).unwrap();
    let y = m.new_var_with_values("y", &["lo", "mid", "hi"]).unwrap();
    assert_eq!(m.new_var("x", 3), Err(AddError::DuplicateVar("x".into())));
    assert_eq!(
        m.new_var_with_values("y", &["a", "b"]),
        Err(AddError::DuplicateVar("y".into()))
    );
    assert_eq!(m.var_count(), 2);
    assert_eq!(m.find_var("y"), Some(y));
    assert_eq!(m.find_var("nope"), None);
    assert_eq!(m.var_values(y), &["lo", "mid", "hi"]);
    assert_eq!(m.arity(y), 3);
    assert_eq!(m.var_name(x), "x");
    // Wrong number of entries.
    assert!(matches!(
        m.var_table(y, &[1.0, 2.0]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.var_table(y, &[1.0, 2.0, 3.0, 4.0]),
        Err(AddError::Invalid(_))
    ));
    let one = m.one();
    assert!(matches!(
        m.decision(y, &[one, one]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.decision(x, &[one, one, one]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.from_dense(&[x, y], &[0.0; 5]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.from_dense(&[x, x], &[0.0; 4]),
        Err(AddError::Invalid(_))
    ));
    // Unknown variables.
    let ghost = Var(99);
    assert_eq!(
        m.var_table(ghost, &[1.0, 2.0]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(m.indicator(ghost, 0), Err(AddError::UnknownVar(99)));
    assert_eq!(
        m.decision(ghost, &[one, one]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(m.sum_out(one, &[ghost]), Err(AddError::UnknownVar(99)));
    assert_eq!(
        m.mul_sum_out(one, one, &[x, ghost]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(
        m.multiply_sum_out(&[one], &[ghost]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(
        m.restrict(one, &[(ghost, 0)]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(m.rename(one, &[(x, ghost)]), Err(AddError::UnknownVar(99)));
    assert_eq!(
        m.from_dense(&[ghost], &[0.0, 0.0]),
        Err(AddError::UnknownVar(99))
    );
    assert_eq!(m.to_dense(one, &[ghost]), Err(AddError::UnknownVar(99)));
    // Out-of-range values.
    let f = m.var_table(y, &[1.0, 2.0, 3.0]).unwrap();
    assert!(matches!(
        m.restrict(f, &[(y, 3)]),
        Err(AddError::ValueOutOfRange {
            value: 3,
            arity: 3,
            ..
        })
    ));
    assert!(matches!(
        m.restrict(f, &[(x, 2)]),
        Err(AddError::ValueOutOfRange {
            value: 2,
            arity: 2,
            ..
        })
    ));
    assert!(matches!(
        m.indicator(y, 3),
        Err(AddError::ValueOutOfRange { .. })
    ));
    assert!(matches!(
        m.indicator(x, usize::MAX),
        Err(AddError::ValueOutOfRange { .. })
    ));
    assert!(matches!(
        m.eval(f, &[0, 3]),
        Err(AddError::ValueOutOfRange { value: 3, .. })
    ));
    assert!(
        matches!(m.eval(f, &[0]), Err(AddError::Invalid(_))),
        "assignment too short"
    );
    // Marginals of the wrong shape.
    assert!(matches!(
        m.expectation(f, &[vec![1.0, 0.0]]),
        Err(AddError::Invalid(_))
    ));
    assert!(matches!(
        m.expectation(f, &[vec![1.0, 0.0], vec![0.5, 0.5]]),
        Err(AddError::Invalid(_))
    ));
    assert_eq!(
        m.expectation(f, &[vec![], vec![0.5, 0.25, 0.25]]).unwrap(),
        1.75
    );
    // Renaming between variables of different arity, or non-injectively.
    let z = m.new_var("z", 3).unwrap();
    assert!(matches!(m.rename(f, &[(y, x)]), Err(AddError::Invalid(_))));
    assert!(matches!(m.rename(f, &[(x, y)]), Err(AddError::Invalid(_))));
    let g = m.var_table(z, &[0.0, 1.0, 5.0]).unwrap();
    let fg = m.plus(f, g).unwrap();
    assert!(
        matches!(m.rename(fg, &[(y, z)]), Err(AddError::Invalid(_))),
        "y and z collide"
    );
    let swapped = m.rename(fg, &[(y, z), (z, y)]).unwrap();
    assert_eq!(m.eval(swapped, &[0, 2, 0]).unwrap(), 6.0);
    assert_eq!(m.eval(swapped, &[0, 0, 2]).unwrap(), 3.0);
}

fn table(vars: &[(&str, usize)], nodes: Vec<TableNode>, roots: Vec<u32>) -> AddTable {
    AddTable {
        vars: vars
            .iter()
            .map(|&(n, a)| TableVar {
                name: n.to_string(),
                arity: a,
            })
            .collect(),
        nodes,
        roots,
    }
}

#[test]
fn malformed_tables_are_errors() {
    let (mut m, s) = mgr(&[2, 3]);
    let invalid = |r: Result<Vec<Add>, AddError>| matches!(r, Err(AddError::Invalid(_)));
    use TableNode::{Leaf, Node};
    // A well-formed table for reference.
    let ok = table(
        &[("v0", 2)],
        vec![Leaf(1.0), Leaf(2.0), Node(0, vec![0, 1])],
        vec![2],
    );
    let r = m.import(&ok).unwrap();
    assert_eq!(m.to_dense(r[0], &[s.vars[0]]).unwrap(), vec![1.0, 2.0]);
    // Child index not earlier: forward reference and self reference.
    let t = table(&[("v0", 2)], vec![Node(0, vec![1, 1]), Leaf(1.0)], vec![0]);
    assert!(invalid(m.import(&t)));
    let t = table(&[("v0", 2)], vec![Leaf(1.0), Node(0, vec![0, 1])], vec![1]);
    assert!(invalid(m.import(&t)), "self reference");
    let t = table(&[("v0", 2)], vec![Leaf(1.0), Node(0, vec![0, 99])], vec![1]);
    assert!(invalid(m.import(&t)));
    // Bad variable index.
    let t = table(
        &[("v0", 2)],
        vec![Leaf(1.0), Leaf(2.0), Node(1, vec![0, 1])],
        vec![2],
    );
    assert!(invalid(m.import(&t)));
    let t = table(&[], vec![Leaf(1.0), Node(u32::MAX, vec![0, 0])], vec![1]);
    assert!(invalid(m.import(&t)));
    // Unknown variable name.
    let t = table(&[("nope", 2)], vec![Leaf(1.0)], vec![0]);
    assert!(invalid(m.import(&t)));
    // Arity mismatch with the manager's variable.
    let t = table(
        &[("v1", 2)],
        vec![Leaf(1.0), Leaf(2.0), Node(0, vec![0, 1])],
        vec![2],
    );
    assert!(invalid(m.import(&t)));
    // Wrong number of children for the variable.
    let t = table(
        &[("v1", 3)],
        vec![Leaf(1.0), Leaf(2.0), Node(0, vec![0, 1])],
        vec![2],
    );
    assert!(invalid(m.import(&t)));
    let t = table(&[("v1", 3)], vec![Leaf(1.0), Node(0, vec![])], vec![1]);
    assert!(invalid(m.import(&t)));
    // Root out of range.
    let t = table(&[], vec![Leaf(1.0)], vec![1]);
    assert!(invalid(m.import(&t)));
    let t = table(&[], vec![], vec![0]);
    assert!(invalid(m.import(&t)));
    // A NaN leaf.
    let t = table(&[], vec![Leaf(f64::NAN)], vec![0]);
    assert_eq!(m.import(&t), Err(AddError::NaN));
    // A table that names one variable twice is still a valid decision structure
    // (children may mention the node's own variable): it must not panic.
    let t = table(
        &[("v0", 2), ("v0", 2)],
        vec![
            Leaf(1.0),
            Leaf(2.0),
            Node(1, vec![0, 1]),
            Node(0, vec![2, 0]),
        ],
        vec![3],
    );
    let r = m.import(&t).unwrap();
    // At v0 = 0 the inner node sees v0 = 0 too: 1.0; at v0 = 1: 1.0.
    assert_eq!(m.to_dense(r[0], &[s.vars[0]]).unwrap(), vec![1.0, 1.0]);
    // Children given in a non-level order (a node on v0 below a node on v1).
    let t = table(
        &[("v0", 2), ("v1", 3)],
        vec![
            Leaf(1.0),
            Leaf(2.0),
            Leaf(3.0),
            Node(0, vec![0, 1]),
            Node(1, vec![3, 2, 0]),
        ],
        vec![4],
    );
    let r = m.import(&t).unwrap();
    assert_eq!(
        m.to_dense(r[0], &s.vars).unwrap(),
        vec![1.0, 3.0, 1.0, 2.0, 3.0, 1.0]
    );
    // JSON garbage is a serde error, not a panic.
    assert!(serde_json::from_str::<AddTable>("{\"vars\": 3}").is_err());
    // The manager is fine after all that.
    let again = m.import(&ok).unwrap();
    assert_eq!(m.eval(again[0], &[1, 0]).unwrap(), 2.0);
}

#[test]
fn gc_stats_and_renumbering() {
    let (mut m, s) = mgr(&[2, 3, 4, 2]);
    let dense: Vec<f64> = (0..s.size).map(|i| (i % 7) as f64).collect();
    let f = m.from_dense(&s.vars, &dense).unwrap();
    let mut garbage = Vec::new();
    for k in 0..10 {
        let c = m.constant(k as f64 + 0.5).unwrap();
        garbage.push(m.plus(f, c).unwrap());
    }
    let before = m.stats();
    let mut roots = [f];
    let st = m.gc(&mut roots).unwrap();
    assert_eq!(st.nodes_before, before.nodes);
    assert_eq!(st.leaves_before, before.leaves);
    assert!(st.nodes_after < st.nodes_before);
    assert_eq!(st.leaves_after, 7, "leaves 0..6 (0 and 1 always kept)");
    let f = roots[0];
    check(&m, &s, f, &dense, "after gc");
    assert_eq!(m.from_dense(&s.vars, &dense).unwrap(), f);
    assert_eq!(m.stats().nodes, m.internal_node_count(f).unwrap());
    for g in garbage {
        assert_eq!(m.node_count(g), Err(AddError::StaleHandle));
    }
}
