//! A stable fingerprint of a compiled model, recorded in policy files so that a
//! policy is only ever run on the model it was solved for.
//!
//! FNV-1a (64 bit) over a canonical byte stream: variable and value names, action
//! and information-factor names, discount, horizon, and the shared node table of
//! every model diagram in a fixed order. Reformatting a file or renaming a `dd`
//! does not change it; changing a probability, a name or the discount does.

use super::Model;

struct Fnv(u64);

impl Fnv {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }
    fn str(&mut self, s: &str) {
        self.write(&(s.len() as u64).to_le_bytes());
        self.write(s.as_bytes());
    }
}

/// The fingerprint of `model`, as 16 hex digits.
pub fn fingerprint(model: &Model) -> String {
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    for v in &model.state_vars {
        h.str("state");
        h.str(&v.name);
        v.values.iter().for_each(|x| h.str(x));
    }
    for v in &model.obs_vars {
        h.str("obs");
        h.str(&v.name);
        v.values.iter().for_each(|x| h.str(x));
    }
    let mut roots = Vec::new();
    for a in &model.actions {
        h.str("action");
        h.str(&a.name);
        roots.extend_from_slice(&a.cpts);
        roots.extend_from_slice(&a.obs);
        roots.push(a.reward);
    }
    for f in &model.ir_factors {
        h.str("ir");
        h.str(&f.name);
        f.values.iter().for_each(|x| h.str(x));
        roots.extend_from_slice(&f.rewards);
    }
    roots.push(model.init);
    // Only when present, so other models keep their fingerprint.
    if !model.known_at_start.is_empty() {
        h.str("known at start");
        for &i in &model.known_at_start {
            h.write(&(i as u64).to_le_bytes());
        }
    }
    // Constraints only when present, so models without them keep their fingerprint.
    if let Some(c) = &model.constraints {
        h.str("constraints");
        h.write(&serde_json::to_vec(&(&c.rules, &c.unobservable)).unwrap_or_default());
    }
    h.write(&model.discount.to_bits().to_le_bytes());
    h.write(&u64::from(model.horizon.unwrap_or(0)).to_le_bytes());
    match model.mgr.export(&roots) {
        Ok(table) => {
            let bytes = serde_json::to_vec(&table).unwrap_or_default();
            h.write(&bytes);
        }
        Err(e) => h.str(&e.to_string()),
    }
    format!("{:016x}", h.0)
}
