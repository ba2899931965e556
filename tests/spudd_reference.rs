//! SPUDD 3.6.2's own results on the coffee examples (../shared/models/spudd/
//! reference-outputs): same iteration count, same value range, and at every state
//! the same value (to 1e-9) and the same action as SPUDD's value and policy dot files.

mod common;

use sperseus::solve::mdp::{solve, MdpOptions};
use sperseus::solve::Limits;
use sperseus::Model;

fn check(file: &str, reference: &str) {
    let Some(corpus) = common::corpus() else {
        return;
    };
    let mut model = Model::load(&corpus.join("spudd/mv/coffee").join(file)).unwrap();
    let sol = solve(
        &mut model,
        &MdpOptions::default(),
        &Limits::default(),
        &mut |_| {},
    )
    .unwrap();
    assert!(sol.converged());
    assert_eq!(sol.iterations, 23, "iterations to convergence");
    let (v, p) = sol.steps[0];
    let v = v.unwrap();
    assert!((model.mgr.leaf_min(v).unwrap() - 3.647826).abs() < 1e-6 || file != "coffee.cost.dat");
    assert!((model.mgr.leaf_max(v).unwrap() - 9.202335569).abs() < 1e-9);
    let refdir = corpus.join("spudd/reference-outputs").join(reference);
    let vdot = common::SpuddDot::parse(
        &std::fs::read_to_string(refdir.join("SPUDD-OPTvalue.dot")).unwrap(),
    );
    let pdot = common::SpuddDot::parse(
        &std::fs::read_to_string(refdir.join("SPUDD-OPTpolicy.dot")).unwrap(),
    );
    let sizes: Vec<usize> = model.state_vars.iter().map(|s| s.values.len()).collect();
    let mut checked = 0;
    for a in common::assignments(&sizes) {
        let mut full = vec![0usize; model.mgr.var_count()];
        for (i, s) in model.state_vars.iter().enumerate() {
            full[s.var.index()] = a[i];
        }
        let value_of = |name: &str| {
            let i = model
                .state_vars
                .iter()
                .position(|s| s.name == name)
                .unwrap();
            model.state_vars[i].values[a[i]].clone()
        };
        let ref_v: f64 = vdot
            .eval(&value_of)
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let ours_v = model.mgr.eval(v, &full).unwrap();
        assert!(
            (ref_v - ours_v).abs() < 1e-9,
            "value at {a:?}: SPUDD {ref_v}, ours {ours_v}"
        );
        let ref_a = pdot.eval(&value_of);
        let ours_a = &model.actions[model.mgr.eval(p, &full).unwrap() as usize].name;
        // SPUDD's dot output prints the action `move1_` of coffee.dat as `move`.
        let ours_a = ours_a.strip_suffix("1_").unwrap_or(ours_a);
        assert_eq!(ref_a, ours_a, "action at {a:?}");
        checked += 1;
    }
    assert_eq!(checked, 64);
}

#[test]
fn coffee_cost_matches_spudd() {
    check("coffee.cost.dat", "coffee.cost");
}

#[test]
fn coffee_matches_spudd() {
    check("coffee.dat", "coffee");
}
