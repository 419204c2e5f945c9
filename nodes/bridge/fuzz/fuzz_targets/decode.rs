//! Fuzz target: any bytes, fed to the stream decoder in the chunking the first byte picks and
//! to the datagram decoder, must never panic; every frame that decodes must re-encode to bytes
//! that decode to the same frame.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pendulum_bridge::protocol::fuzz_check(data);
});
