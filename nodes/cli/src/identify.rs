//! `pendulum identify` and `pendulum validate`: the rig's model parameters from recorded runs
//! (library `pendulum_identify`), and the open-loop check of a model on a held-out run.

use std::path::Path;

use anyhow::{bail, Context as _};
use pendulum_identify::{
    bag_namespace, identify, validate, Combos, Experiment, FitOptions, FitReport, ValidationReport,
};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_plot::{Figure, Panel, Series, Style};
use pendulum_recorder::read_bag;
use pendulum_runtime::cli as parse;

use crate::values::{count, MAX_ACCEL_WINDOW, MAX_FIT_ITERATIONS};
use crate::CliError;

/// Identify the rig's model parameters from recorded runs and write the identified rig.
///
/// Fits the model's identifiable combinations (a_ii, b_i, joint frictions c_i, pivot distances L_i;
/// b_1 fixes the scale) to the encoder angles of the recordings, with the recorded cart
/// acceleration as the input: multiple shooting + Levenberg-Marquardt, exact Jacobians. Prints each
/// parameter with its relative standard error, 95 % interval and the experiments that identify it;
/// a parameter whose relative standard error exceeds --max-rel-se is not identified and stays at
/// the start value. Writes RIG.yaml (the start rig's masses kept, see pendulum_identify::combos)
/// only if it is physical. Progress goes to stderr.
#[derive(clap::Args, Debug, Clone)]
pub struct IdentifyArgs {
    /// Recordings (MCAP) to fit.
    #[arg(value_name = "BAG", required = true)]
    pub bags: Vec<String>,
    /// Start rig (YAML): the initial values, the masses kept and the sensors.
    #[arg(long, value_name = "START.yaml")]
    pub rig: String,
    /// The identified rig file to write.
    #[arg(long, value_name = "RIG.yaml")]
    pub out: String,
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// Multiple-shooting segment length [s], > 0.
    #[arg(long, value_name = "S", default_value_t = FitOptions::default().segment_s, value_parser = parse::positive)]
    pub segment: f64,
    /// A parameter whose relative standard error exceeds F (> 0) is not identified.
    #[arg(long, value_name = "F", default_value_t = FitOptions::default().max_rel_se, value_parser = parse::positive)]
    pub max_rel_se: f64,
    /// Encoder noise assumed besides quantisation, std [counts], >= 0 (weights only).
    #[arg(long, value_name = "COUNTS", default_value_t = FitOptions::default().noise_counts, value_parser = parse::non_negative)]
    pub noise: f64,
    /// Most Levenberg-Marquardt iterations per fit, 1..=10000.
    #[arg(long, value_name = "N", default_value_t = FitOptions::default().max_iterations, value_parser = count::<1, MAX_FIT_ITERATIONS>)]
    pub max_iterations: usize,
    /// Also write the fit report (JSON) here.
    #[arg(long, value_name = "REPORT.json")]
    pub json: Option<String>,
    /// Name of the identified rig (default: the stem of --out).
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// For simulated recordings: the true rig, to print each combination's error against.
    #[arg(long, value_name = "RIG0.yaml")]
    pub truth: Option<String>,
}

/// Where the recordings are read from and what the fit's input is (`identify`, and
/// `validate` on a recording).
#[derive(clap::Args, Debug, Clone)]
pub struct RecordingArgs {
    /// Channel map (YAML) of the recordings (default: cart on encoder 0, links on 1..,
    /// acceleration on DAC 0).
    #[arg(long, value_name = "FILE")]
    pub channels: Option<String>,
    /// Rig namespace (default: the one found in each recording).
    #[arg(long, value_name = "NS")]
    pub ns: Option<String>,
    /// The input: the commanded cart acceleration (an ideal drive), or the cart acceleration
    /// measured by the cart encoder (for a drive that does not follow the command, e.g. a
    /// velocity loop). Default: commanded.
    #[arg(long, value_enum, value_name = "commanded|cart")]
    pub input: Option<InputArg>,
    /// With --input cart: half window W of the Savitzky-Golay second derivative [samples],
    /// 2..=1000 (default 15: 2W samples).
    #[arg(long, value_name = "W", value_parser = count::<2, MAX_ACCEL_WINDOW>)]
    pub accel_window: Option<usize>,
}

/// `--input`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputArg {
    /// The commanded acceleration.
    Commanded,
    /// The cart encoder's acceleration.
    Cart,
}

/// Default `--accel-window` [samples].
const ACCEL_WINDOW: usize = 15;

impl RecordingArgs {
    /// The fit's input; --accel-window without --input cart is a usage error (it would be
    /// ignored).
    fn input(&self) -> Result<Input, CliError> {
        match (self.input.unwrap_or(InputArg::Commanded), self.accel_window) {
            (InputArg::Commanded, None) => Ok(Input::Commanded),
            (InputArg::Commanded, Some(_)) => {
                Err(CliError::usage("--accel-window needs --input cart"))
            }
            (InputArg::Cart, w) => Ok(Input::Cart(w.unwrap_or(ACCEL_WINDOW))),
        }
    }

    /// Whether any of these options was given (they mean nothing without a recording).
    fn any_given(&self) -> bool {
        self.channels.is_some()
            || self.ns.is_some()
            || self.input.is_some()
            || self.accel_window.is_some()
    }
}

/// Check a rig's model on a held-out recording, or a plan on a simulated plant.
///
/// On a recording: replays the recorded cart acceleration open loop on the rig's model from
/// the recorded start and reports when simulated and recorded angles part by more than
/// --threshold-deg, and the RMS over the first 2 s. The initial rates are fitted over the
/// first --init-window s; --baseline compares a second rig (e.g. the start of the
/// identification); --plot draws recorded and simulated angles and the error.
///
/// With --plan PLAN.json --plant PLANT.yaml (no recording): lockstep swing-ups of PLAN (made
/// by `pendulum plan` for --rig) with the estimator and controller designed on --rig, on the
/// simulated plant PLANT (e.g. the true rig of a simulated identification): the 2-DOF run
/// (success = balanced within 2 deg for 10 s after T) and the feedforward-only run (paper 1's
/// measure: how long it follows the plan, to 10 deg).
#[derive(clap::Args, Debug, Clone)]
pub struct ValidateArgs {
    /// The held-out recording (MCAP); not with --plan.
    #[arg(
        value_name = "BAG",
        required_unless_present = "plan",
        conflicts_with = "plan"
    )]
    pub bag: Option<String>,
    /// The rig (YAML) to validate.
    #[arg(long, value_name = "RIG.yaml")]
    pub rig: String,
    /// On a recording: a second rig to compare (e.g. the start of the identification).
    #[arg(long, value_name = "RIG0.yaml", conflicts_with = "plan")]
    pub baseline: Option<String>,
    /// On a recording: draw recorded and simulated angles and the error (PNG).
    #[arg(long, value_name = "OUT.png", conflicts_with = "plan")]
    pub plot: Option<String>,
    /// On a recording: simulated and recorded angles part at this error [deg], > 0.
    #[arg(long, value_name = "D", default_value_t = 5.0, value_parser = parse::positive, conflicts_with = "plan")]
    pub threshold_deg: f64,
    /// On a recording: the initial rates are fitted over the first S s, > 0.
    #[arg(long, value_name = "S", default_value_t = 0.2, value_parser = parse::positive, conflicts_with = "plan")]
    pub init_window: f64,
    /// On a recording: write the report (JSON) here.
    #[arg(long, value_name = "OUT.json", conflicts_with = "plan")]
    pub json: Option<String>,
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// The plan (JSON from `pendulum plan --out` for --rig) to run in lockstep on --plant.
    #[arg(long, value_name = "PLAN.json", requires = "plant")]
    pub plan: Option<String>,
    /// With --plan: the simulated plant's rig (YAML).
    #[arg(long, value_name = "PLANT.yaml", requires = "plan")]
    pub plant: Option<String>,
    /// With --plan: std of the simulated encoder noise [counts], >= 0.
    #[arg(long, value_name = "COUNTS", default_value_t = 0.5, value_parser = parse::non_negative, requires = "plan")]
    pub noise: f64,
}

/// Where the fit's input comes from.
#[derive(Debug, Clone, Copy)]
enum Input {
    /// The commanded acceleration (ideal drive).
    Commanded,
    /// The cart encoder's acceleration (Savitzky–Golay, half window in samples).
    Cart(usize),
}

fn load_experiment(
    path: &str,
    ns: Option<&str>,
    channels: Option<&str>,
    rig: &Rig,
    input: Input,
) -> anyhow::Result<Experiment> {
    let bag = read_bag(Path::new(path)).with_context(|| format!("cannot read {path}"))?;
    if !bag.is_complete() {
        log::warn!(
            "{path} is not a finished recording ({}); using what is readable",
            bag.end.reason
        );
    }
    let ns = match ns {
        Some(n) => n.to_string(),
        None => bag_namespace(&bag)?,
    };
    let n = rig.links.len();
    let map = ChannelMap::load_or_default(channels, n)?;
    let name = Path::new(path)
        .file_stem()
        .map_or_else(|| path.to_string(), |s| s.to_string_lossy().into_owned());
    let e = Experiment::from_bag(&name, &bag, &ns, &map, &rig.sensors)?;
    Ok(match input {
        Input::Commanded => e,
        Input::Cart(w) => e.with_measured_input(w)?,
    })
}

/// Runs `pendulum identify`.
pub fn run(a: &IdentifyArgs) -> Result<(), CliError> {
    let input = a.recording.input()?;
    let opts = FitOptions {
        segment_s: a.segment,
        max_rel_se: a.max_rel_se,
        noise_counts: a.noise,
        max_iterations: a.max_iterations,
        ..FitOptions::default()
    };
    let name = a.name.clone().unwrap_or_else(|| {
        Path::new(&a.out).file_stem().map_or_else(
            || "identified".to_string(),
            |s| s.to_string_lossy().into_owned(),
        )
    });
    Ok(identify_cmd(
        &a.rig,
        &a.out,
        &a.bags,
        a.recording.ns.as_deref(),
        a.recording.channels.as_deref(),
        a.json.clone(),
        a.truth.as_deref(),
        &name,
        &opts,
        input,
    )?)
}

#[allow(clippy::too_many_arguments)]
fn identify_cmd(
    rig_path: &str,
    out: &str,
    bags: &[String],
    ns: Option<&str>,
    channels: Option<&str>,
    json: Option<String>,
    truth: Option<&str>,
    name: &str,
    opts: &FitOptions,
    input: Input,
) -> anyhow::Result<()> {
    let truth = truth.map(Rig::load).transpose()?;
    let start = Rig::load(rig_path)?;
    let mut exps = Vec::new();
    for b in bags {
        let e = load_experiment(b, ns, channels, &start, input)?;
        log::info!(
            "identify: {}: {} samples ({:.2} s), links moved by {} counts",
            e.name,
            e.len(),
            e.duration(),
            e.motion_counts()
                .iter()
                .map(|m| format!("{m:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        exps.push(e);
    }
    let sc = Combos::from_rig(&start)?;
    let t0 = std::time::Instant::now();
    let rep = identify(&exps, &sc, opts, &mut |p| {
        log::info!(
            "identify: pass {} iteration {:2}: cost {:.6e}, rms {:.3} counts, \
             continuity defect {:.2e}, lambda {:.1e}",
            p.pass,
            p.iteration,
            p.cost,
            p.rms_counts,
            p.max_defect,
            p.lambda
        )
    })?;
    log::info!(
        "identify: {} iterations in {:.1} s{}",
        rep.iterations,
        t0.elapsed().as_secs_f64(),
        if rep.converged {
            ""
        } else {
            " (iteration limit reached before convergence)"
        }
    );
    print_report(&rep);
    if rep.sigma_factor > 2.0 {
        println!(
            "WARNING: the residuals are {:.1} times the assumed encoder noise: the model does not \
             explain the data (more noise than --noise says, or the drive does not follow the \
             commanded acceleration: try --input cart); the standard errors are scaled by it",
            rep.sigma_factor
        );
    }
    if let Some(t) = &truth {
        println!(
            "against the true rig {} (what is identified is compared):",
            t.name
        );
        let unidentified: Vec<&str> = rep
            .params
            .iter()
            .filter(|p| !p.identified)
            .map(|p| p.name.as_str())
            .collect();
        for ((n, v, u), (_, w, _)) in rep
            .combos
            .scale_free()
            .iter()
            .zip(Combos::from_rig(t)?.scale_free())
        {
            let fixed = unidentified
                .iter()
                .any(|p| n.starts_with(&format!("{p}/")) || n == p);
            println!(
                "  {n:<8} {v:>13.6e} true {w:>13.6e} {u:<4} error {:+.4} %{}",
                100.0 * (v / w - 1.0),
                if fixed { "  (not identified)" } else { "" }
            );
        }
    }
    let rig = rep
        .combos
        .to_rig(&start, name)
        .context("no rig file written")?;
    let text = rig_yaml(&rig, &rep, rig_path, bags);
    // The planner and controllers read it with the same parser: check before writing.
    Rig::from_yaml_str(&text).context("internal: the written rig does not parse back")?;
    std::fs::write(out, text).with_context(|| format!("cannot write {out}"))?;
    println!("rig written: {out}");
    if let Some(j) = json {
        std::fs::write(&j, serde_json::to_string_pretty(&rep).context("json")?)
            .with_context(|| format!("cannot write {j}"))?;
        println!("report written: {j}");
    }
    Ok(())
}

fn print_report(rep: &FitReport) {
    println!(
        "fit: variance factor s = {:.3} (1: residuals as large as the assumed encoder noise), \
         largest continuity defect {:.2e} sigma",
        rep.sigma_factor, rep.max_defect
    );
    for e in &rep.experiments {
        println!(
            "  {}: {} samples, {} segments, rms residual {} counts",
            e.name,
            e.samples,
            e.segments,
            e.rms_counts
                .iter()
                .map(|r| format!("{r:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    println!(
        "{:<5} {:>13} {:>13} {:>10} {:>27}  identified by",
        "param", "start", "identified", "rel. s.e.", "95 % interval"
    );
    for p in &rep.params {
        if p.identified {
            println!(
                "{:<5} {:>13.6e} {:>13.6e} {:>9.4}% [{:.6e}, {:.6e}]  {}",
                p.name,
                p.start,
                p.value,
                100.0 * p.rel_std_error,
                p.ci95.0,
                p.ci95.1,
                p.identified_by.join(", ")
            );
        } else {
            println!(
                "{:<5} {:>13.6e} {:>13}  NOT IDENTIFIED: {}",
                p.name,
                p.start,
                "-",
                p.why_not.as_deref().unwrap_or("")
            );
        }
    }
    if !rep.fixed.is_empty() {
        println!(
            "note: {} fixed at the start value; the other estimates are conditional on it",
            rep.fixed.join(", ")
        );
    }
    if rep.combos.n_links() == 3 {
        println!(
            "paper 1's names: a11 = h1+h4, a22 = h2+h5, a33 = h3, b1 = h6, b2 = h7, b3 = h8, \
             a12 = L1 b2 = h9, a13 = L1 b3 = h10, a23 = L2 b3 = h11"
        );
    }
    println!("scale-free combinations (what the data determine):");
    for ((n, s, u), (_, v, _)) in rep.start.scale_free().iter().zip(rep.combos.scale_free()) {
        println!(
            "  {n:<8} {s:>13.6e} -> {v:>13.6e} {u:<4} ({:+.2} %)",
            100.0 * (v / s - 1.0)
        );
    }
}

fn rig_yaml(rig: &Rig, rep: &FitReport, start: &str, bags: &[String]) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# Identified by `pendulum identify` from {} recording(s): {}\n\
         # start rig: {start}. Convention: the start rig's masses and top-link length are kept\n\
         # (not identifiable with the cart acceleration as the input); centres of mass,\n\
         # inertias and frictions carry the identified combinations.\n",
        bags.len(),
        bags.join(", ")
    ));
    // The fit's scale is the start rig's b1; the rig below is the same dynamics scaled by k.
    let k = Combos::from_rig(rig).map_or(f64::NAN, |c| c.b[0] / rep.combos.b[0]);
    s.push_str(&format!(
        "# Fitted (in the fit's scale, b1 = the start's {:.6e} kg m; the links below carry a, b, c\n\
         # multiplied by k = {k:.6}, which changes nothing in the dynamics, and L as is):\n",
        rep.combos.b[0]
    ));
    for p in &rep.params {
        s.push_str(&match p.identified {
            true => format!(
                "#   {} = {:.6e} (rel. s.e. {:.3} %)\n",
                p.name,
                p.value,
                100.0 * p.rel_std_error
            ),
            false => format!(
                "#   {} not identified: the start's {:.6e} kept (relative to b1)\n",
                p.name, p.start
            ),
        });
    }
    s.push_str(&format!(
        "name: {}\ngravity: {}\nlinks:\n",
        rig.name, rig.gravity
    ));
    for l in &rig.links {
        s.push_str(&format!(
            "  - {{ length: {:e}, mass: {:e}, com: {:e}, inertia: {:e}, friction: {:e} }}\n",
            l.length, l.mass, l.com, l.inertia, l.friction
        ));
    }
    s.push_str(&format!(
        "limits: {{ position: {}, velocity: {}, acceleration: {} }}\nsensors:\n  \
         cart_counts_per_metre: {}\n  link_counts_per_rev: [{}]\n",
        rig.limits.position,
        rig.limits.velocity,
        rig.limits.acceleration,
        rig.sensors.cart_counts_per_metre,
        rig.sensors
            .link_counts_per_rev
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    s
}

/// Runs `pendulum validate`.
pub fn run_validate(a: &ValidateArgs) -> Result<(), CliError> {
    match (&a.plan, &a.plant, &a.bag) {
        (Some(plan), Some(plant), None) => {
            // The recording's own options conflict with --plan in the declaration; these
            // are shared with `identify` (which has no --plan), so they are checked here.
            if a.recording.any_given() {
                return Err(CliError::usage(
                    "validate --plan: --channels, --ns, --input and --accel-window are for a recording",
                ));
            }
            Ok(swingup_check(&a.rig, plan, plant, a.noise)?)
        }
        (None, None, Some(bag)) => {
            let input = a.recording.input()?;
            Ok(validate_cmd(
                &a.rig,
                a.baseline.clone(),
                a.plot.clone(),
                a.json.clone(),
                bag,
                a.recording.ns.as_deref(),
                a.recording.channels.as_deref(),
                a.threshold_deg,
                a.init_window,
                input,
            )?)
        }
        // clap's requires/conflicts rule the other combinations out.
        _ => Err(CliError::usage(
            "validate: a recording, or --plan and --plant together without one",
        )),
    }
}

#[allow(clippy::too_many_arguments)]
fn validate_cmd(
    rig_path: &str,
    baseline: Option<String>,
    plot: Option<String>,
    json: Option<String>,
    bag: &str,
    ns: Option<&str>,
    channels: Option<&str>,
    thr_deg: f64,
    init: f64,
    input: Input,
) -> anyhow::Result<()> {
    let rig = Rig::load(rig_path)?;
    let ex = load_experiment(bag, ns, channels, &rig, input)?;
    let mut reports: Vec<(String, ValidationReport)> = Vec::new();
    let stem = |p: &str| {
        Path::new(p)
            .file_stem()
            .map_or_else(|| p.to_string(), |s| s.to_string_lossy().into_owned())
    };
    let mut rigs = vec![(rig_path.to_string(), rig)];
    if let Some(b) = &baseline {
        let r = Rig::load(b)?;
        if r.links.len() != rigs[0].1.links.len() {
            bail!(
                "{b}: {} links, {rig_path} has {}",
                r.links.len(),
                rigs[0].1.links.len()
            );
        }
        rigs.push((b.clone(), r));
    }
    for (p, r) in &rigs {
        let v = validate(&ex, &Combos::from_rig(r)?, thr_deg.to_radians(), init, 2.0)?;
        println!(
            "{p}: on {} ({:.2} s): {}; rms over the first {} s: {} deg",
            ex.name,
            ex.duration(),
            match (v.parted_at_s, v.parted_link) {
                (Some(t), Some(i)) => format!(
                    "simulated and recorded theta{} part by {thr_deg} deg at t = {t:.3} s",
                    i + 1
                ),
                _ => format!("simulated and recorded angles stay within {thr_deg} deg throughout"),
            },
            v.rms_window_s,
            v.rms_rad
                .iter()
                .map(|r| format!("{:.3}", r.to_degrees()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        reports.push((p.clone(), v));
    }
    if let Some(out) = plot {
        let labelled: Vec<(String, ValidationReport)> =
            reports.iter().map(|(p, r)| (stem(p), r.clone())).collect();
        validation_figure(&labelled, thr_deg)
            .save_png(Path::new(&out))
            .with_context(|| format!("cannot write {out}"))?;
        println!("plot written: {out}");
    }
    if let Some(j) = json {
        let v: Vec<serde_json::Value> = reports
            .iter()
            .map(|(p, r)| {
                serde_json::json!({
                    "rig": p, "experiment": r.name, "threshold_rad": r.threshold_rad,
                    "parted_at_s": r.parted_at_s, "parted_link": r.parted_link,
                    "rms_rad": r.rms_rad, "rms_window_s": r.rms_window_s, "x0": r.x0,
                })
            })
            .collect();
        std::fs::write(&j, serde_json::to_string_pretty(&v).context("json")?)
            .with_context(|| format!("cannot write {j}"))?;
    }
    Ok(())
}

fn validation_figure(reports: &[(String, ValidationReport)], thr_deg: f64) -> Figure {
    let first = &reports[0].1;
    let n = first.theta_meas.len();
    let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
    let mut fig = Figure::new(
        format!(
            "validation: {} (open-loop replay of the recorded input)",
            first.name
        ),
        1200,
        300 * (n as u32 + 1),
    )
    .with_x_label("t [s]");
    for i in 0..n {
        let mut p = Panel::new(format!("theta{}", i + 1), "deg").with_series(Series::new(
            "recorded",
            first.t.clone(),
            deg(&first.theta_meas[i]),
            Style::palette(0),
        ));
        for (k, (name, r)) in reports.iter().enumerate() {
            p = p.with_series(Series::new(
                format!("simulated: {name}"),
                r.t.clone(),
                deg(&r.theta_sim[i]),
                Style::palette(k + 1).into_dashed(),
            ));
        }
        fig = fig.with_panel(p);
    }
    let mut p = Panel::new("largest |simulated - recorded|", "deg");
    for (k, (name, r)) in reports.iter().enumerate() {
        let err: Vec<f64> = (0..r.t.len())
            .map(|j| {
                (0..n)
                    .map(|i| (r.theta_sim[i][j] - r.theta_meas[i][j]).abs().to_degrees())
                    .fold(0.0, f64::max)
            })
            .collect();
        p = p.with_series(Series::new(
            name.clone(),
            r.t.clone(),
            err,
            Style::palette(k + 1),
        ));
    }
    p = p.with_series(Series::new(
        format!("threshold {thr_deg} deg"),
        vec![first.t[0], *first.t.last().unwrap_or(&0.0)],
        vec![thr_deg, thr_deg],
        Style::palette(0).into_dashed(),
    ));
    fig.with_panel(p)
}

/// Lockstep swing-ups of a plan made for `rig_path` on the plant `plant_path`: 2-DOF and
/// feedforward only.
fn swingup_check(
    rig_path: &str,
    plan_path: &str,
    plant_path: &str,
    noise: f64,
) -> anyhow::Result<()> {
    let rig_text =
        std::fs::read_to_string(rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let model = Rig::from_yaml_str(&rig_text).with_context(|| rig_path.to_string())?;
    let plant = Rig::load(plant_path)?;
    let (file, plan) = crate::sweep::load_plan(plan_path)?;
    if file.rig_hash != pendulum_model::rig::text_hash(&rig_text) {
        bail!(
            "{plan_path} was made for rig {} (hash {}), not for {rig_path}",
            file.rig_name,
            file.rig_hash
        );
    }
    if plant.links.len() != model.links.len() {
        bail!(
            "{plant_path} has {} links, {rig_path} {}",
            plant.links.len(),
            model.links.len()
        );
    }
    for ff in [false, true] {
        let r = crate::scenario::SwingupRun {
            model: model.clone(),
            plant: plant.clone(),
            plan: plan.clone(),
            feedforward_only: ff,
            start_error: vec![0.0; model.links.len()],
            noise_counts: noise,
            seed: 1,
            estimator: pendulum_estimator::EstimatorConfig {
                filter: pendulum_estimator::FilterKind::Ekf,
                ..pendulum_estimator::EstimatorConfig::default()
            },
            hold_s: 0.0,
            balance_s: 10.0,
            settle_s: 0.0,
            tolerance_deg: 2.0,
            rate_hz: 1000.0,
            balance_weights: None,
            max_tracking_error: None,
        };
        let o = crate::scenario::run(&r)?;
        println!(
            "{}: plan T = {:.3} s on plant {}: {} (final mode {}, {}); tracking max {} deg; \
             10 deg off the plan at {}; after T max error {} deg",
            if ff { "feedforward only" } else { "2-DOF" },
            o.swingup_time_s,
            plant.name,
            if o.success { "SUCCESS" } else { "failed" },
            o.final_mode,
            o.reason,
            o.tracking_max_deg
                .iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            o.divergence_time_s
                .map_or("never".to_string(), |t| format!("t = {t:.3} s")),
            o.max_error_after_t_deg
                .iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}
