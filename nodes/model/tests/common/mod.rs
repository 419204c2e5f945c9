//! Shared test helpers.
#![allow(dead_code)]

use pendulum_model::{rig::builtin, CartPendulum, Rig};

/// Paper 1, Table 2 (three links), from the shipped rig file.
pub fn table2() -> Rig {
    Rig::from_yaml_str(builtin::TRIPLE_TABLE2).expect("shipped rig parses")
}

/// Table 2 model, optionally with friction set to zero.
pub fn triple(friction: bool) -> CartPendulum {
    let mut rig = table2();
    if !friction {
        for l in &mut rig.links {
            l.friction = 0.0;
        }
    }
    CartPendulum::new(&rig).unwrap()
}

/// Small deterministic PRNG (xorshift64*), uniform in [lo, hi).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.max(1))
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        lo + (hi - lo) * (v as f64 / (1u64 << 53) as f64)
    }
}
