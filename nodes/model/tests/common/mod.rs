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

/// The model's seeded generator, uniform in (lo, hi).
pub struct Rng(pendulum_model::SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(pendulum_model::SplitMix64::new(seed))
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.uniform_in(lo, hi)
    }
}
