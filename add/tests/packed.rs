//! `PackedTable`: the same entries as `Manager::export`, the same serde form
//! as `AddTable`, the same handles on import, and malformed tables refused.

mod common;

use add::{Add, AddError, AddTable, Manager, Marks, PackedTable, TableEntry, TableNode, TableVar};
use common::Space;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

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

/// Random diagrams over mixed arities that share nodes.
fn random_set(seed: u64) -> (Manager, Space, Vec<Add>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut m = Manager::new();
    let s = Space::random(&mut m, &mut rng, 3, 7);
    let pool: Vec<f64> = (0..12).map(|i| i as f64 * 0.5 - 2.0).collect();
    let mut fs: Vec<Add> = (0..5)
        .map(|_| s.random_add(&mut m, &mut rng, 5, &pool).0)
        .collect();
    for _ in 0..5 {
        let a = fs[rng.gen_range(0..fs.len())];
        let b = fs[rng.gen_range(0..fs.len())];
        fs.push(m.plus(a, b).unwrap());
    }
    // The same diagram twice: two roots, one entry.
    fs.push(fs[0]);
    (m, s, fs)
}

#[test]
fn packed_export_is_export() {
    for seed in 0..20 {
        let (mut m, _, fs) = random_set(seed);
        let t = m.export(&fs).unwrap();
        let p = m.export_packed(&fs).unwrap();
        assert_eq!(p.to_table(), t, "seed {seed}");
        assert_eq!(PackedTable::from_table(&t).unwrap(), p, "seed {seed}");
        assert_eq!(p.len(), t.nodes.len());
        assert_eq!(p.roots(), &t.roots[..]);
        let leaves = t
            .nodes
            .iter()
            .filter(|n| matches!(n, TableNode::Leaf(_)))
            .count();
        assert_eq!(p.leaf_count(), leaves);
        // The same serde form, so text written from either is the same.
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(json, serde_json::to_string(&t).unwrap(), "seed {seed}");
        let back: PackedTable = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p);
        // The same handles (hash-consing in the same manager).
        assert_eq!(m.import_packed(&p).unwrap(), fs, "seed {seed}");
        // Entry counts as the manager counts nodes.
        let mut marks = Marks::default();
        for (&f, &r) in fs.iter().zip(p.roots()) {
            assert_eq!(p.reachable_count(r, &mut marks), m.node_count(f).unwrap());
        }
    }
}

#[test]
fn import_into_a_fresh_manager() {
    let (m, s, fs) = random_set(7);
    let p = m.export_packed(&fs).unwrap();
    let mut m2 = Manager::new();
    // Declared in another order, with an extra variable: matched by name.
    m2.new_var("extra", 4).unwrap();
    for i in (0..s.n()).rev() {
        m2.new_var(&format!("v{i}"), s.arities[i]).unwrap();
    }
    let got = m2.import_packed(&p).unwrap();
    let vars2: Vec<add::Var> = (0..s.n())
        .map(|i| m2.find_var(&format!("v{i}")).unwrap())
        .collect();
    for (g, f) in got.iter().zip(&fs) {
        assert_eq!(
            m2.to_dense(*g, &vars2).unwrap(),
            m.to_dense(*f, &s.vars).unwrap()
        );
    }
    // A variable the manager lacks, or with another domain size.
    let mut m3 = Manager::new();
    m3.new_var("v0", 5).unwrap();
    assert!(matches!(m3.import_packed(&p), Err(AddError::Invalid(_))));
}

#[test]
fn builder_refuses_broken_entries() {
    let vars = vec![TableVar {
        name: "x".into(),
        arity: 2,
    }];
    let mut p = PackedTable::new(vars);
    let invalid = |r: Result<u32, AddError>| matches!(r, Err(AddError::Invalid(_)));
    assert!(invalid(p.push_node(0, &[0, 0])), "no entries yet");
    assert_eq!(p.push_leaf(1.0).unwrap(), 0);
    assert_eq!(p.push_leaf(2.0).unwrap(), 1);
    assert!(invalid(p.push_node(1, &[0, 1])), "variable not recorded");
    assert!(invalid(p.push_node(0, &[0])), "too few children");
    assert!(invalid(p.push_node(0, &[0, 1, 1])), "too many children");
    assert!(invalid(p.push_node(0, &[0, 2])), "not an earlier entry");
    assert_eq!(p.push_node(0, &[0, 1]).unwrap(), 2);
    assert!(p.push_root(3).is_err());
    p.push_root(2).unwrap();
    // Nothing of the refused entries was kept.
    assert_eq!(p.len(), 3);
    assert_eq!(p.kid_count(), 2);
    assert_eq!(p.entry(2), Some(TableEntry::Node(0, &[0, 1])));
    assert_eq!(p.entry(1), Some(TableEntry::Leaf(2.0)));
    assert_eq!(p.entry(3), None);
    assert_eq!(p.kids_of(2), &[0, 1]);
    assert!(p.kids_of(0).is_empty() && p.kids_of(9).is_empty());
}

#[test]
fn malformed_tables_are_refused() {
    use TableNode::{Leaf, Node};
    let bad = [
        table(&[("v0", 2)], vec![Node(0, vec![1, 1]), Leaf(1.0)], vec![0]),
        table(&[("v0", 2)], vec![Leaf(1.0), Node(0, vec![0, 1])], vec![1]),
        table(&[("v0", 2)], vec![Leaf(1.0), Node(0, vec![0, 99])], vec![1]),
        table(
            &[("v0", 2)],
            vec![Leaf(1.0), Leaf(2.0), Node(1, vec![0, 1])],
            vec![2],
        ),
        table(&[], vec![Leaf(1.0), Node(u32::MAX, vec![0, 0])], vec![1]),
        table(
            &[("v1", 3)],
            vec![Leaf(1.0), Leaf(2.0), Node(0, vec![0, 1])],
            vec![2],
        ),
        table(&[("v1", 3)], vec![Leaf(1.0), Node(0, vec![])], vec![1]),
        table(&[], vec![Leaf(1.0)], vec![1]),
        table(&[], vec![], vec![0]),
        // A node with too few children followed by one with too many (the
        // count is not fooled by the total being right).
        table(
            &[("v0", 2)],
            vec![
                Leaf(1.0),
                Leaf(2.0),
                Node(0, vec![0]),
                Node(0, vec![0, 1, 1]),
            ],
            vec![3],
        ),
    ];
    for (i, t) in bad.iter().enumerate() {
        assert!(
            matches!(PackedTable::from_table(t), Err(AddError::Invalid(_))),
            "table {i}"
        );
        // Through serde too, with a message.
        let json = serde_json::to_string(t).unwrap();
        let err = serde_json::from_str::<PackedTable>(&json).unwrap_err();
        assert!(!err.to_string().is_empty(), "table {i}");
    }
    // Fields in another order, duplicated or missing.
    let ok = r#"{"roots": [2], "nodes": [{"Leaf": 1.0}, {"Leaf": 2.0}, {"Node": [0, [0, 1]]}],
                 "vars": [{"name": "v0", "arity": 2}]}"#;
    let p: PackedTable = serde_json::from_str(ok).unwrap();
    assert_eq!(p.len(), 3);
    assert_eq!(p.roots(), &[2]);
    assert!(serde_json::from_str::<PackedTable>(r#"{"roots": [], "nodes": []}"#).is_err());
    assert!(serde_json::from_str::<PackedTable>(
        r#"{"roots": [], "nodes": [], "vars": [], "roots": []}"#
    )
    .is_err());
    assert!(serde_json::from_str::<PackedTable>(r#"{"vars": 3}"#).is_err());
}

#[test]
fn importing_some_roots() {
    for seed in 0..10 {
        let (m, s, fs) = random_set(seed);
        let p = m.export_packed(&fs).unwrap();
        // In a fresh manager: a subset first, then everything.
        let mut m2 = Manager::new();
        Space::declare(&mut m2, &s.arities);
        let some: Vec<u32> = (0..fs.len() as u32).filter(|r| r % 3 != 1).rev().collect();
        let part = m2.import_packed_roots(&p, &some).unwrap();
        let nodes_part = m2.stats().nodes;
        let all = m2.import_packed(&p).unwrap();
        for (&r, h) in some.iter().zip(&part) {
            assert_eq!(*h, all[r as usize], "seed {seed}: root {r}");
        }
        assert!(nodes_part <= m2.stats().nodes);
        assert!(m2.import_packed_roots(&p, &[]).unwrap().is_empty());
        assert!(matches!(
            m2.import_packed_roots(&p, &[fs.len() as u32]),
            Err(AddError::Invalid(_))
        ));
    }
}
