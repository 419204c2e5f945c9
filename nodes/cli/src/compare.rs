//! `pendulum compare`: recorded runs against their plan, or against each other, from MCAP files
//! alone — aligned time series, per-signal RMS, max and time-to-divergence, plots (PNG, SVG)
//! of θ1…θN, y and u planned versus actual (paper 1, Fig. 12–17), and JSON. The comparison and
//! its figure are computed by `pendulum_bag` ([`pendulum_bag::compare`]); this module parses
//! the arguments, reads the plan file, prints the table and writes the files.
//!
//! Time base: plan time τ. A run's τ = 0 is the stamp of its first `controller/status` in a
//! tracking mode (`two-dof` or `feedforward`) with plan time 0; a run without controller
//! status starts at its first sample. The reference is `--plan FILE`, else the `/<ns>/plan`
//! recorded in the first bag, else the first run (the others are compared with it).

use std::path::Path;

use anyhow::Context as _;
use pendulum_bag::{Reference, RunSignals};
use pendulum_runtime::cli as parse;

use crate::CliError;

/// Recorded runs against their plan, or against each other: errors, departure, plots.
///
/// The reference is --plan, else the plan recorded in the first bag, else the first run (the others
/// are compared with it); everything comes from the MCAP files. Prints per-signal RMS and max error
/// and the time the run departed (|error| above the threshold); writes PREFIX.json, PREFIX.png and
/// PREFIX.svg (theta1..N, y and u, planned versus actual). Time base: plan time, 0 at the
/// controller's first tracking status.
#[derive(clap::Args, Debug, Clone)]
pub struct CompareArgs {
    /// Recordings (MCAP) of the runs.
    #[arg(value_name = "RUN.mcap", required = true)]
    pub runs: Vec<String>,
    /// The reference plan file (JSON, from `pendulum plan --out`).
    #[arg(long, value_name = "PLAN.json")]
    pub plan: Option<String>,
    /// Prefix of the written files (default: next to the first bag, RUN.compare).
    #[arg(long, value_name = "PREFIX")]
    pub out: Option<String>,
    /// An angle has departed when its error exceeds this [deg], > 0.
    #[arg(long, value_name = "D", default_value_t = 10.0, value_parser = parse::positive)]
    pub threshold_deg: f64,
    /// The cart has departed when its position error exceeds this [m], > 0.
    #[arg(long, value_name = "M", default_value_t = 0.05, value_parser = parse::positive)]
    pub threshold_m: f64,
}

/// Runs `pendulum compare`.
pub fn run(a: &CompareArgs) -> Result<(), CliError> {
    let (plan_path, out) = (&a.plan, a.out.clone());
    let files = &a.runs;
    let runs: Vec<RunSignals> = files
        .iter()
        .map(|f| RunSignals::read(f))
        .collect::<Result<_, _>>()?;
    let reference = match plan_path {
        Some(p) => {
            let (_, plan) = crate::sweep::load_plan(p)?;
            Reference::choose(Some((p, &plan)), &runs)?
        }
        None => Reference::choose(None, &runs)?,
    };
    let cmp = pendulum_bag::compare(&runs, &reference, a.threshold_deg, a.threshold_m);

    // Table.
    println!("reference: {}", cmp.reference);
    for rc in &cmp.runs {
        println!("{} ({})", rc.file, rc.scenario.as_deref().unwrap_or("-"));
        println!(
            "  {:<8} {:>10} {:>10} {:>12}",
            "signal", "rms", "max", "departed [s]"
        );
        for (k, e) in &rc.signals {
            println!(
                "  {:<8} {:>10.4} {:>10.4} {:>12}  {}",
                k,
                e.rms,
                e.max,
                e.departed_at_s.map_or("-".into(), |t| format!("{t:.3}")),
                cmp.units.get(k).map(String::as_str).unwrap_or("")
            );
        }
    }

    let fig = pendulum_bag::comparison_figure(&cmp, &reference, &runs);
    let prefix = out.unwrap_or_else(|| {
        let p = Path::new(&files[0]);
        p.with_file_name(format!(
            "{}.compare",
            p.file_stem().map_or("run".into(), |s| s.to_string_lossy())
        ))
        .display()
        .to_string()
    });
    let json = format!("{prefix}.json");
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&cmp).context("JSON")? + "\n",
    )
    .with_context(|| format!("writing {json}"))?;
    fig.save_png(Path::new(&format!("{prefix}.png")))
        .with_context(|| format!("writing {prefix}.png"))?;
    fig.save_svg(Path::new(&format!("{prefix}.svg")))
        .with_context(|| format!("writing {prefix}.svg"))?;
    println!("wrote {json}, {prefix}.png, {prefix}.svg");
    Ok(())
}
