//! The five reference workloads of add.md as fingerprint tests (sizes that run in
//! seconds under `cargo test`).

use add::workloads::*;

#[test]
fn w1_wsum_fingerprint() {
    let r = w1(96).unwrap();
    assert_eq!((r.nodes, r.leaves), (22377, 458));
}

#[test]
fn w2_maxplus_fingerprint() {
    let r = w2(24, 16, 500).unwrap();
    assert_eq!(r.sum_max_sizes, 4_111_144);
    assert_eq!(r.sum_plus_sizes, 760_558);
    assert!(
        (r.mean_operand_size - 582.6).abs() < 0.05,
        "{}",
        r.mean_operand_size
    );
}

#[test]
fn w3_sysadmin_n10_fingerprint() {
    let r = w3(10, 10, false).unwrap();
    assert_eq!(
        r.sizes,
        vec![266, 948, 1243, 1259, 1266, 1289, 1286, 1286, 1284, 1260]
    );
    assert_eq!(r.leaves, 249);
    assert_eq!(r.largest_intermediate, 6142);
    assert_eq!(r.v_all_up, 49.54976188739944);
    assert_eq!(r.v_all_down, 20.693697931012615);
}

#[test]
fn w4_matmul_k7_fingerprint() {
    let r = w4(7).unwrap();
    assert_eq!((r.a_size, r.b_size, r.c_size), (3623, 3641, 13397));
    assert_eq!(r.c_leaves, 168);
    assert_eq!(r.corner_sum, 129.0);
}

#[test]
fn w5_ringpow_fingerprint() {
    let r = w5(10, 8).unwrap();
    assert_eq!(r.sizes, vec![65, 67, 73, 89, 125, 201, 501, 2175, 6104]);
    assert_eq!(r.leaves, 361);
    assert_eq!(r.p00, 0.04981910993614015);
}

#[test]
fn w3_fused_is_bit_identical() {
    let plain = w3(10, 10, false).unwrap();
    let fused = w3(10, 10, true).unwrap();
    assert_eq!(fused.sizes, plain.sizes);
    assert_eq!(fused.leaves, plain.leaves);
    assert_eq!(fused.v_all_up.to_bits(), plain.v_all_up.to_bits());
    assert_eq!(fused.v_all_down.to_bits(), plain.v_all_down.to_bits());
    assert!(fused.largest_intermediate < plain.largest_intermediate);
}
