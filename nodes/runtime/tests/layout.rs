//! Checks over the source tree that keep the node contract honest: no library reads the wall
//! clock (time is an argument; the exceptions are `nodes/ros/src/clock.rs`, the executor's
//! clock, and the `pendulum` tool in `nodes/cli`, which times its own offline work), and
//! every node binary is a short wiring of library parts.

use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .and_then(Path::parent)
        .expect("nodes/runtime is two levels below the workspace")
        .to_path_buf()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            if !matches!(name, "target" | "fuzz" | ".venv") {
                rust_files(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Library sources: under some crate's `src/`, not a binary (`main.rs`, `bin/`).
fn library_sources() -> Vec<PathBuf> {
    let root = workspace();
    let mut all = Vec::new();
    rust_files(&root.join("nodes"), &mut all);
    rust_files(&root.join("msgs"), &mut all);
    all.into_iter()
        .filter(|p| {
            let s = p.to_string_lossy();
            s.contains("/src/")
                && !s.ends_with("/main.rs")
                && !s.contains("/src/bin/")
                && !s.contains("/nodes/cli/")
        })
        .collect()
}

#[test]
fn no_library_reads_the_wall_clock() {
    let allowed = workspace().join("nodes/ros/src/clock.rs");
    let mut offenders = Vec::new();
    for p in library_sources() {
        if p == allowed {
            continue;
        }
        let text = std::fs::read_to_string(&p).expect("readable source");
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or_default();
            if code.contains("Instant::now(") || code.contains("SystemTime::now(") {
                offenders.push(format!("{}:{}: {}", p.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "wall-clock reads in library code (take the time as an argument):\n{}",
        offenders.join("\n")
    );
}

/// The longest node binary main, in lines (the `pendulum` tool is not a node).
const MAIN_LINES_MAX: usize = 80;

#[test]
fn node_binaries_are_short_wiring() {
    let root = workspace();
    let mut all = Vec::new();
    rust_files(&root.join("nodes"), &mut all);
    let mut mains: Vec<(usize, PathBuf)> = all
        .into_iter()
        .filter(|p| {
            let s = p.to_string_lossy();
            (s.ends_with("/src/main.rs") || s.contains("/src/bin/")) && !s.contains("/nodes/cli/")
        })
        .map(|p| {
            let n = std::fs::read_to_string(&p)
                .expect("readable")
                .lines()
                .count();
            (n, p)
        })
        .collect();
    mains.sort();
    let longest = mains.last().expect("node binaries exist");
    println!(
        "longest node main: {} lines ({})",
        longest.0,
        longest.1.display()
    );
    let long: Vec<String> = mains
        .iter()
        .filter(|(n, _)| *n > MAIN_LINES_MAX)
        .map(|(n, p)| format!("{n} lines: {}", p.display()))
        .collect();
    assert!(
        long.is_empty(),
        "node mains over {MAIN_LINES_MAX} lines (move the logic into the library):\n{}",
        long.join("\n")
    );
}
