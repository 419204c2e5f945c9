//! `pendulum bag …`: recover, inspect, summarise and plot recordings (MCAP files written by
//! `pendulum-recorder`). The summary and the figure are computed by `pendulum_bag`; this
//! module parses the arguments, prints and writes the files.

use std::path::Path;

use anyhow::Context as _;
use pendulum_bag::{read_bag, sequence_gaps, summary, Bag};
use pendulum_runtime::cli as parse;

use crate::CliError;

/// Recover, inspect, summarise and plot recordings (MCAP files written by
/// pendulum-recorder).
#[derive(clap::Args, Debug, Clone)]
#[command(subcommand_required = true, arg_required_else_help = true)]
pub struct BagArgs {
    #[command(subcommand)]
    pub command: BagCommand,
}

/// The `bag` subcommands.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum BagCommand {
    /// Rewrite the readable part of a cut-off or damaged recording into a finished, indexed
    /// file (refuses to overwrite OUT).
    Recover {
        /// The cut-off recording.
        #[arg(value_name = "IN.mcap")]
        input: String,
        /// The finished copy to write (must not exist).
        #[arg(value_name = "OUT.mcap")]
        output: String,
    },
    /// Topics, types, message counts, time span, sequence gaps and metadata of a recording.
    Info {
        /// The recording.
        #[arg(value_name = "FILE.mcap")]
        file: String,
    },
    Summary(SummaryArgs),
    /// Cart position, link angles (true solid, estimate dashed) and control u against time.
    Plot {
        /// The recording.
        #[arg(value_name = "FILE.mcap")]
        file: String,
        /// The figure to write: PNG, or SVG if the name ends in .svg.
        #[arg(value_name = "OUT.png|OUT.svg")]
        out: String,
        /// Rig namespace (default: the one found in the file).
        #[arg(long, value_name = "NS")]
        ns: Option<String>,
    },
    /// The cart pendulum itself at regular times, drawn over each other in its plane of
    /// motion (a stroboscope picture of the run), from the true state if recorded.
    Strobe {
        /// The recording.
        #[arg(value_name = "FILE.mcap")]
        file: String,
        /// The figure to write: PNG, or SVG if the name ends in .svg.
        #[arg(value_name = "OUT.png|OUT.svg")]
        out: String,
        /// The rig file of the run (its link lengths draw the chain).
        #[arg(long, value_name = "FILE")]
        rig: String,
        /// Seconds between the poses drawn, > 0.
        #[arg(long, value_name = "S", default_value_t = 0.25, value_parser = parse::positive)]
        every: f64,
        /// Draw up to this time [s from the run's first sample] (default: the whole run).
        #[arg(long, value_name = "S", value_parser = parse::non_negative)]
        until: Option<f64>,
        /// Rig namespace (default: the one found in the file).
        #[arg(long, value_name = "NS")]
        ns: Option<String>,
    },
}

/// Run summary of a recording, optionally with a pass/fail check (exit 1 on fail).
///
/// Duration, gaps, max |y|, max |theta| after the settling time, final state, loop latency,
/// estimator error. --check-balance fails unless |y| < M and every |theta_i| < D after S s
/// and no recorded topic has a sequence gap. --check-swingup fails unless the recorded
/// swing-up reached balance and held every link within 2 deg of the target for the balance
/// window after T with the cart inside +-0.5 m, and no topic has a gap.
#[derive(clap::Args, Debug, Clone)]
pub struct SummaryArgs {
    /// The recording.
    #[arg(value_name = "FILE.mcap")]
    pub file: String,
    /// Settling time [s], >= 0: the "after S s" figures and the balance check start here.
    #[arg(long, value_name = "S", default_value_t = 5.0, value_parser = parse::non_negative)]
    pub settle: f64,
    /// Rig namespace (default: the one found in the file).
    #[arg(long, value_name = "NS")]
    pub ns: Option<String>,
    /// Also write the summary as JSON here.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<String>,
    /// Fail (exit 1) unless the pendulum stayed balanced after the settling time.
    #[arg(long)]
    pub check_balance: bool,
    /// With --check-balance: largest |y| allowed [m], > 0.
    #[arg(long, value_name = "M", default_value_t = summary::BalanceLimits::default().max_y_m,
          value_parser = parse::positive, requires = "check_balance")]
    pub max_y: f64,
    /// With --check-balance: largest |theta_i| allowed [deg], > 0.
    #[arg(long, value_name = "D", default_value_t = summary::BalanceLimits::default().max_theta_deg,
          value_parser = parse::positive, requires = "check_balance")]
    pub max_theta_deg: f64,
    /// Fail (exit 1) unless the recorded swing-up balanced.
    #[arg(long)]
    pub check_swingup: bool,
    /// Balance window after T [s], > 0, of the swing-up figures and --check-swingup.
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = parse::positive)]
    pub balance_window: f64,
}

/// Runs `pendulum bag ...`; returns the subcommand's name with the outcome (for the usage
/// line of a usage error).
pub fn run(a: &BagArgs) -> (&'static str, Result<(), CliError>) {
    match &a.command {
        BagCommand::Recover { input, output } => ("recover", recover(input, output)),
        BagCommand::Info { file } => ("info", info(file)),
        BagCommand::Summary(s) => ("summary", summary_cmd(s)),
        BagCommand::Plot { file, out, ns } => ("plot", plot_cmd(file, out, ns.as_deref())),
        BagCommand::Strobe {
            file,
            out,
            rig,
            every,
            until,
            ns,
        } => (
            "strobe",
            strobe_cmd(file, out, rig, *every, *until, ns.as_deref()),
        ),
    }
}

fn recover(input: &str, output: &str) -> Result<(), CliError> {
    let report =
        pendulum_recorder::recover(Path::new(input), Path::new(output)).context("bag recover")?;
    print!("{report}");
    Ok(())
}

fn load(path: &str) -> anyhow::Result<Bag> {
    let bag = read_bag(Path::new(path))?;
    if !bag.is_complete() {
        log::warn!(
            "{path} is not a finished recording ({}); read {} of {} bytes. \
             `pendulum bag recover` writes a finished copy.",
            bag.end.reason,
            bag.end.readable_bytes,
            bag.end.file_bytes
        );
    }
    Ok(bag)
}

fn info(file: &str) -> Result<(), CliError> {
    let bag = load(file)?;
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

fn summary_cmd(a: &SummaryArgs) -> Result<(), CliError> {
    let (settle, window) = (a.settle, a.balance_window);
    let (check, check_swingup) = (a.check_balance, a.check_swingup);
    let limits = summary::BalanceLimits {
        max_y_m: a.max_y,
        max_theta_deg: a.max_theta_deg,
    };
    let bag = load(&a.file)?;
    let s = summary::summarise(&bag, a.ns.as_deref(), settle, window)?;
    print!("{}", summary::to_text(&s));
    if let Some(out) = &a.json {
        let text = serde_json::to_string_pretty(&s).context("summary to JSON")?;
        std::fs::write(out, text + "\n").with_context(|| format!("writing {out}"))?;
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

fn plot_cmd(file: &str, out_path: &str, ns: Option<&str>) -> Result<(), CliError> {
    let bag = load(file)?;
    let fig = pendulum_bag::figure(&bag, ns)?;
    save(fig, out_path)
}

fn strobe_cmd(
    file: &str,
    out_path: &str,
    rig: &str,
    every: f64,
    until: Option<f64>,
    ns: Option<&str>,
) -> Result<(), CliError> {
    let r = pendulum_model::Rig::load(rig).with_context(|| format!("reading {rig}"))?;
    let model =
        pendulum_model::CartPendulum::new(&r).with_context(|| format!("the model of {rig}"))?;
    let bag = load(file)?;
    let fig = pendulum_bag::strobe_figure(&bag, ns, &model, every, until)?;
    save(fig, out_path)
}

/// Writes `fig` as PNG, or SVG if `out_path` ends in `.svg`.
fn save(fig: pendulum_plot::Figure, out_path: &str) -> Result<(), CliError> {
    let out = Path::new(out_path);
    if out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
    {
        fig.save_svg(out)
    } else {
        fig.save_png(out)
    }
    .with_context(|| format!("writing {out_path}"))?;
    println!("wrote {out_path}");
    Ok(())
}
