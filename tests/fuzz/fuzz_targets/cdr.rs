//! Fuzz target: `pendulum_fuzz_checks::cdr` (see there for the property).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pendulum_fuzz_checks::cdr(data);
});
