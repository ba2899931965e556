//! Fuzz target: the policy reader (binary, compressed binary and RON text,
//! told apart by content) must never panic on arbitrary bytes; a file it
//! accepts must summarise and encode back to bytes that read as the same
//! policy, and its RON text must go through both binary forms unchanged.
//! Seeds: `fuzz/seeds.sh`. Run with `cargo +nightly fuzz run policy`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sperseus::policy::{Format, PolicyFile};

fuzz_target!(|data: &[u8]| {
    let Ok(p) = PolicyFile::from_bytes("fuzz.policy", data.to_vec()) else {
        return;
    };
    let _ = sperseus::policy::show(&p);
    // Bit-exact comparison through the uncompressed encoding (a NaN in the
    // solver information is not equal to itself under PartialEq).
    let bin = p.to_bytes(Format::Bin);
    let again = PolicyFile::from_bytes("again", bin.clone()).expect("a re-encoded policy reads");
    assert_eq!(again.to_bytes(Format::Bin), bin, "re-encoding changed the policy");
    // RON -> binary -> RON, byte for byte. (Text writes every NaN alike, so
    // the comparison starts from the text.)
    let ron = p.to_ron();
    let back = PolicyFile::from_bytes("ron", ron.clone().into_bytes()).expect("its RON reads");
    assert_eq!(back.to_ron(), ron, "RON -> RON changed the text");
    for f in [Format::Bin, Format::Zst] {
        let b = PolicyFile::from_bytes("via", back.to_bytes(f)).expect("its binary form reads");
        assert_eq!(b.to_ron(), ron, "RON -> {f} -> RON changed the text");
    }
});
