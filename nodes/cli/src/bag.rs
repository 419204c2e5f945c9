//! `pendulum bag …`: recover, inspect, summarise and plot recordings (MCAP files written by
//! `pendulum-recorder`).

use std::path::Path;

use anyhow::Context as _;
use pendulum_recorder::{read_bag, Bag, GapTracker};
use pendulum_ros::args::Args;

use crate::CliError;

pub mod plot;
pub mod summary;

/// Usage of the `bag` group.
pub const USAGE: &str = "\
  pendulum bag recover IN.mcap OUT.mcap
      rewrite the readable part of a cut-off or damaged recording into a finished, indexed file
  pendulum bag info FILE.mcap
      topics, types, message counts, time span, sequence gaps, metadata
  pendulum bag summary FILE.mcap [--settle S] [--ns NS] [--json OUT.json]
                       [--check-balance [--max-y M] [--max-theta-deg D]]
                       [--check-swingup [--balance-window S]]
      run summary: duration, gaps, max |y|, max |theta| after S s (default 5), final state,
      loop latency, estimator error; --ns defaults to the namespace found in the file;
      --check-balance fails (exit 1) unless |y| < M (0.05 m) and every |theta_i| < D (1 deg)
      after S s and no recorded topic has a sequence gap; --check-swingup fails unless the
      recorded swing-up reached balance and held every link within 2 deg of the target for
      S s (default 10) after T with the cart inside +-0.5 m, and no topic has a gap
  pendulum bag plot FILE.mcap OUT.png|OUT.svg [--ns NS]
      cart position, link angles (true solid, estimate dashed) and control u against time";

/// Runs `pendulum bag <args>`.
pub fn run(args: &[String]) -> Result<(), CliError> {
    let (sub, rest) = match args.split_first() {
        Some((s, r)) => (s.as_str(), r),
        None => return Err(CliError::usage("bag: no subcommand", USAGE)),
    };
    match sub {
        "recover" => recover(rest),
        "info" => info(rest),
        "summary" => summary_cmd(rest),
        "plot" => plot_cmd(rest),
        "-h" | "--help" => Err(CliError::usage("help requested", USAGE)),
        other => Err(CliError::usage(
            format!("bag: unknown subcommand {other:?}"),
            USAGE,
        )),
    }
}

/// Parses options and exactly `n` positional arguments.
fn parse(
    args: &[String],
    n: usize,
    what: &str,
    flags: &[&str],
) -> Result<(Args, Vec<String>), CliError> {
    let mut a = Args::parse(args.iter().cloned(), flags, USAGE)?;
    let pos = a.positional();
    if pos.len() != n {
        return Err(CliError::usage(
            format!(
                "bag {what}: expected {n} file argument(s), got {}",
                pos.len()
            ),
            USAGE,
        ));
    }
    Ok((a, pos))
}

fn recover(args: &[String]) -> Result<(), CliError> {
    let (a, pos) = parse(args, 2, "recover", &[])?;
    a.finish()?;
    let report = pendulum_recorder::recover(Path::new(&pos[0]), Path::new(&pos[1]))
        .context("bag recover")?;
    print!("{report}");
    Ok(())
}

fn load(path: &str) -> anyhow::Result<Bag> {
    let bag = read_bag(Path::new(path))?;
    if !bag.is_complete() {
        eprintln!(
            "pendulum: warning: {path} is not a finished recording ({}); read {} of {} bytes. \
             `pendulum bag recover` writes a finished copy.",
            bag.end.reason, bag.end.readable_bytes, bag.end.file_bytes
        );
    }
    Ok(bag)
}

/// Per-topic sequence gaps from the MCAP `sequence` field (one writer per channel assumed).
pub fn sequence_gaps(bag: &Bag) -> GapTracker {
    let mut g = GapTracker::new();
    for c in &bag.channels {
        g.register(&c.topic);
        for m in &c.messages {
            g.observe(&c.topic, c.id as u128, m.sequence as u64);
        }
    }
    g
}

fn info(args: &[String]) -> Result<(), CliError> {
    let (a, pos) = parse(args, 1, "info", &[])?;
    a.finish()?;
    let bag = load(&pos[0])?;
    println!(
        "file:     {} ({} bytes)",
        bag.path.display(),
        bag.end.file_bytes
    );
    println!("status:   {}", bag.end.reason);
    println!("profile:  {}   library: {}", bag.profile, bag.library);
    match bag.log_time_span() {
        Some((a, b)) => println!(
            "log time: {:.6} .. {:.6} s ({:.3} s)",
            a as f64 * 1e-9,
            b as f64 * 1e-9,
            (b - a) as f64 * 1e-9
        ),
        None => println!("log time: no messages"),
    }
    println!(
        "messages: {} on {} topics{}",
        bag.message_count(),
        bag.topics().len(),
        if bag.orphan_messages > 0 {
            format!(
                " ({} without a channel record, dropped)",
                bag.orphan_messages
            )
        } else {
            String::new()
        }
    );
    let gaps = sequence_gaps(&bag);
    println!(
        "  {:<32} {:<38} {:>9} {:>6} {:>8} {:>6}",
        "topic", "type", "messages", "gaps", "missing", "dups"
    );
    for c in &bag.channels {
        let g = gaps.stats(&c.topic);
        println!(
            "  {:<32} {:<38} {:>9} {:>6} {:>8} {:>6}",
            c.topic,
            c.schema_name,
            c.messages.len(),
            g.gaps,
            g.missing,
            g.duplicates
        );
    }
    println!("  (gaps from the MCAP sequence field; on topics with several publishers, e.g. /diagnostics, they interleave)");
    for (name, m) in &bag.metadata {
        println!("metadata {name}:");
        for (k, v) in m {
            println!("  {k} = {v}");
        }
    }
    Ok(())
}

fn summary_cmd(args: &[String]) -> Result<(), CliError> {
    let (mut a, pos) = parse(args, 1, "summary", &["check-balance", "check-swingup"])?;
    let settle: f64 = a.get("settle", 5.0)?;
    let ns = a.opt("ns");
    let json = a.opt("json");
    let check = a.flag("check-balance");
    let check_swingup = a.flag("check-swingup");
    let window: f64 = a.get("balance-window", 10.0)?;
    let defaults = summary::BalanceLimits::default();
    let limits = summary::BalanceLimits {
        max_y_m: a.get("max-y", defaults.max_y_m)?,
        max_theta_deg: a.get("max-theta-deg", defaults.max_theta_deg)?,
    };
    a.finish()?;
    if !(settle.is_finite() && settle >= 0.0) {
        return Err(CliError::usage(
            format!("--settle {settle}: must be a non-negative number of seconds"),
            USAGE,
        ));
    }
    let bag = load(&pos[0])?;
    let s = summary::summarise(&bag, ns.as_deref(), settle, window)?;
    print!("{}", summary::to_text(&s));
    if let Some(out) = json {
        let text = serde_json::to_string_pretty(&s).context("summary to JSON")?;
        std::fs::write(&out, text + "\n").with_context(|| format!("writing {out}"))?;
        println!("wrote {out}");
    }
    if check_swingup {
        let mut failures = vec![];
        match &s.swingup {
            None => failures.push("no plan and controller status recorded".to_string()),
            Some(w) => failures.extend(w.failure.clone()),
        }
        failures.extend(
            s.sequence_gaps
                .iter()
                .filter(|(_, g)| **g > 0)
                .map(|(t, g)| format!("{t}: {g} sequence gap(s)")),
        );
        if !failures.is_empty() {
            return Err(CliError::Failed(anyhow::anyhow!(
                "swing-up check FAILED:\n  {}",
                failures.join("\n  ")
            )));
        }
        println!("swing-up check passed: within 2 deg of the target for {window} s after T, cart inside the rail, no sequence gaps");
    }
    if check {
        let failures = summary::balance_failures(&s, &limits);
        if !failures.is_empty() {
            return Err(CliError::Failed(anyhow::anyhow!(
                "balance check FAILED:\n  {}",
                failures.join("\n  ")
            )));
        }
        println!(
            "balance check passed: |y| < {} m and |theta_i| < {} deg after {} s, no sequence gaps",
            limits.max_y_m, limits.max_theta_deg, s.settle_s
        );
    }
    Ok(())
}

fn plot_cmd(args: &[String]) -> Result<(), CliError> {
    let (mut a, pos) = parse(args, 2, "plot", &[])?;
    let ns = a.opt("ns");
    a.finish()?;
    let bag = load(&pos[0])?;
    let fig = plot::figure(&bag, ns.as_deref())?;
    let out = Path::new(&pos[1]);
    if out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
    {
        fig.save_svg(out)
    } else {
        fig.save_png(out)
    }
    .with_context(|| format!("writing {}", pos[1]))?;
    println!("wrote {}", pos[1]);
    Ok(())
}
