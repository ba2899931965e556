//! Fuzz target: the model parser must never panic on arbitrary bytes. Run with `cargo fuzz run parse`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(e) = sperseus::format::parse_str("fuzz.dat", data) {
        // Rendering must not panic either.
        let _ = e.render();
    }
});
