//! Replays the committed fuzz corpus (`fuzz/corpus/decode/`, seeds and inputs the fuzzer
//! found interesting) through the fuzz target's check, so that CI runs it as a regression
//! test without the fuzzer.

use std::path::Path;

#[test]
fn fuzz_corpus_replays_without_panic() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        let data = std::fs::read(&p).unwrap();
        let r = std::panic::catch_unwind(|| pendulum_bridge::protocol::fuzz_check(&data));
        assert!(r.is_ok(), "corpus input {} panics", p.display());
        n += 1;
    }
    assert!(n >= 20, "corpus has only {n} inputs");
}
