//! Fuzz target: the model loader for Cassandra's `.pomdp` format, parsing and compiling (`Model::from_bytes` as every command
//! calls it), must never panic on arbitrary bytes, and its errors must render.
//! Seeds: `fuzz/seeds.sh`. Run with `fuzz/run.sh model_pomdp SECONDS`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    match sperseus::Model::from_bytes("fuzz.pomdp", data) {
        Ok(m) => {
            for w in &m.warnings {
                let _ = w.render();
            }
        }
        Err(e) => {
            let _ = e.render();
        }
    }
});
