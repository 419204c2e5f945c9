//! Every fuzz target's check over its committed corpus (`tests/fuzz/corpus/<target>/`): the
//! inputs the fuzzer found interesting, and the regressions it found, replayed on each test run.

use std::path::Path;

#[test]
fn corpora_replay_without_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz/corpus");
    let mut total = 0;
    for (name, check) in pendulum_fuzz_checks::TARGETS {
        let dir = root.join(name);
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let p = e.expect("dir entry").path();
            if p.is_file() {
                check(&std::fs::read(&p).expect("readable"));
                n += 1;
            }
        }
        assert!(n > 0, "{name}: empty corpus");
        total += n;
    }
    println!("{total} corpus inputs replayed");
}
