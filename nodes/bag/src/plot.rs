//! The figures of runs, against t \[s\]:
//!
//! * [`figure`] (`pendulum bag plot`): a cart run from its first sample: cart position y \[m\],
//!   one panel per link angle θi \[deg\] (true state solid, estimate dashed when both are
//!   recorded), and the control u \[m/s²\] from `rcp/command`.
//! * [`comparison_figure`] (`pendulum compare`): on plan time, one panel per signal θ1…θN
//!   \[deg\], y \[m\], u \[m/s²\], the reference dashed black, each run solid (paper 1,
//!   Fig. 12–17).
//! * [`rotary_figure`] (`pendulum-deadbeat-report`): rotary runs: pendulum α \[deg\], arm θ
//!   \[rad\] with the first run's set-point, motor voltage \[V\], controller mode.
//! * [`strobe_figure`] (`pendulum bag strobe`): the cart pendulum itself at regular times, drawn
//!   over each other in the plane of motion (along the rail \[m\], up \[m\]), as a
//!   stroboscope would show a run.

use std::path::Path;

use pendulum_model::CartPendulum;
use pendulum_msgs::JointState;
use pendulum_plot::{Figure, Panel, Rgb, Series, Style};

use crate::compare::{Comparison, Reference};
use crate::read::{Bag, RUN_METADATA};
use crate::rotary::RunSeries;
use crate::run::{control_scale, joint, Run};
use crate::signals::RunSignals;
use crate::BagError;

/// (t \[s\], value) of joint `name`'s position in `states`, scaled by `k`.
fn series(run: &Run, states: &[JointState], name: &str, k: f64) -> (Vec<f64>, Vec<f64>) {
    states
        .iter()
        .filter_map(|js| {
            let i = joint(js, name)?;
            let p = *js.position.get(i)?;
            Some((run.t(js.header.stamp.as_nanos()), p * k))
        })
        .unzip()
}

/// The figure of `bag`'s run (rig namespace `ns`, found in the file if `None`; see the
/// module): 1400 px wide, one panel each for y, every θi and u.
pub fn figure(bag: &Bag, ns: Option<&str>) -> Result<Figure, BagError> {
    let run = Run::load(bag, ns)?;
    let (dac, per_volt) = control_scale(bag)?;
    let truth = run.true_state.as_deref().filter(|v| !v.is_empty());
    let est = run.estimate.as_deref().filter(|v| !v.is_empty());
    let names: Vec<String> = truth
        .or(est)
        .and_then(|v| v.first())
        .map(|js| js.name.clone())
        .unwrap_or_default();
    let title = match bag.metadata(RUN_METADATA).and_then(|m| m.get("scenario")) {
        Some(s) => format!("{} - {}", s, bag.path.display()),
        None => bag.path.display().to_string(),
    };
    let links: Vec<&String> = names.iter().filter(|n| n.starts_with("theta")).collect();
    let n_panels = 2 + links.len();
    let mut fig =
        Figure::new(title, 1400, (170 * n_panels as u32 + 120).max(500)).with_x_label("t [s]");

    let panel_for = |title: &str, unit: &str, name: &str, k: f64| {
        let mut p = Panel::new(title, unit);
        if let Some(tr) = truth {
            let (t, v) = series(&run, tr, name, k);
            p = p.with_series(Series::new("true", t, v, Style::palette(0)));
        }
        if let Some(es) = est {
            let (t, v) = series(&run, es, name, k);
            let style = if truth.is_some() {
                Style::palette(1).into_dashed()
            } else {
                Style::palette(0)
            };
            p = p.with_series(Series::new("estimate", t, v, style));
        }
        p
    };
    fig = fig.with_panel(panel_for("cart position y", "m", "cart", 1.0));
    for name in &links {
        fig = fig.with_panel(panel_for(name, "deg", name, 180.0 / std::f64::consts::PI));
    }
    let (t, u): (Vec<f64>, Vec<f64>) = run
        .commands
        .iter()
        .map(|c| {
            (
                run.t(c.header.stamp.as_nanos()),
                c.dac[dac] as f64 * per_volt,
            )
        })
        .unzip();
    let label = if run.commands.is_empty() {
        "u: no rcp/command recorded".to_string()
    } else {
        format!("u = dac[{dac}] * {per_volt}")
    };
    fig = fig.with_panel(Panel::new("control u", "m/s^2").with_series(Series::new(
        label,
        t,
        u,
        Style::palette(3),
    )));
    Ok(fig)
}

/// The comparison figure of `runs` against `reference` ([`crate::compare()`]'s `cmp`): 1400 px
/// wide, one panel per reference signal, angles first, then y, then u; each run labelled with
/// its file stem.
pub fn comparison_figure(cmp: &Comparison, reference: &Reference, runs: &[RunSignals]) -> Figure {
    let keys: Vec<&String> = {
        let mut k: Vec<&String> = reference
            .signals
            .keys()
            .filter(|k| k.starts_with("theta"))
            .collect();
        k.extend(reference.signals.keys().filter(|k| *k == "y"));
        k.extend(reference.signals.keys().filter(|k| *k == "u"));
        k
    };
    let files: Vec<&str> = runs.iter().map(|r| r.file.as_str()).collect();
    let mut fig = Figure::new(
        format!("{} vs {}", files.join(", "), cmp.reference),
        1400,
        260 * keys.len() as u32 + 120,
    );
    for k in keys {
        let unit = cmp.units.get(k).cloned().unwrap_or_default();
        let mut panel = Panel::new(k.clone(), unit);
        let rs = &reference.signals[k];
        panel = panel.with_series(Series::new(
            "reference",
            rs.t.clone(),
            rs.v.clone(),
            Style::solid(Rgb::BLACK).into_dashed(),
        ));
        for (i, r) in runs.iter().enumerate() {
            if let Some(s) = r.signals.get(k) {
                let label = Path::new(&r.file)
                    .file_stem()
                    .map_or(r.file.clone(), |s| s.to_string_lossy().into_owned());
                panel = panel.with_series(Series::new(
                    label,
                    s.t.clone(),
                    s.v.clone(),
                    Style::palette(i),
                ));
            }
        }
        fig = fig.with_panel(panel);
    }
    fig
}

/// The figure of rotary runs, each `(label, series)`, titled `rotary pendulum: L1 vs L2 …`:
/// 1200 × 1000 px, panels α \[deg\], θ \[rad\] (with the first run's set-point dashed), voltage
/// \[V\] and mode, against time \[s\].
pub fn rotary_figure(runs: &[(String, RunSeries)]) -> Figure {
    let mut pa = Panel::new("pendulum alpha (from upright)", "deg");
    let mut pt = Panel::new("arm theta", "rad");
    let mut pv = Panel::new("motor voltage", "V");
    let mut pm = Panel::new("mode (0 swing-up, 1 deadbeat, 2 hold, 3 LQ)", "");
    for (i, (l, r)) in runs.iter().enumerate() {
        let st = Style::palette(i);
        pa = pa.with_series(Series::new(
            l.clone(),
            r.t.clone(),
            r.alpha.iter().map(|a| a.to_degrees()).collect(),
            st,
        ));
        pt = pt.with_series(Series::new(l.clone(), r.t.clone(), r.arm.clone(), st));
        if i == 0 {
            pt = pt.with_series(Series::new(
                "set-point",
                r.ts.clone(),
                r.setpoint.clone(),
                Style::palette(5).into_dashed(),
            ));
        }
        pv = pv.with_series(Series::new(l.clone(), r.ts.clone(), r.voltage.clone(), st));
        pm = pm.with_series(Series::new(l.clone(), r.ts.clone(), r.mode.clone(), st));
    }
    let labels: Vec<&str> = runs.iter().map(|(l, _)| l.as_str()).collect();
    Figure::new(
        format!("rotary pendulum: {}", labels.join(" vs ")),
        1200,
        1000,
    )
    .with_panel(pa)
    .with_panel(pt)
    .with_panel(pv)
    .with_panel(pm)
    .with_x_label("time [s]")
}

/// The stroboscope picture of `bag`'s run (namespace `ns` as [`figure`]): the chain of `model`
/// (its rig's link lengths) at every `every` seconds from the run's time origin (its first
/// `rcp/sample`, as [`figure`]) up to `until` (the whole run if `None`), from the true state if recorded, else the estimate. One panel
/// in the plane of motion: the links as lines from the cart's pivot (a short bar marks the
/// cart), earlier poses in lighter grey, the last one in colour; 1400 × 700 px, x along the
/// rail \[m\], up \[m\].
pub fn strobe_figure(
    bag: &Bag,
    ns: Option<&str>,
    model: &CartPendulum,
    every: f64,
    until: Option<f64>,
) -> Result<Figure, BagError> {
    let run = Run::load(bag, ns)?;
    let states = run
        .true_state
        .as_deref()
        .filter(|v| !v.is_empty())
        .or(run.estimate.as_deref().filter(|v| !v.is_empty()))
        .ok_or_else(|| BagError::NoData {
            file: bag.path.display().to_string(),
            what: "no joint states recorded",
        })?;
    let n = model.n_links();
    let mut frames: Vec<(f64, Vec<[f64; 2]>)> = Vec::new();
    let mut next = 0.0;
    for js in states {
        let t = run.t(js.header.stamp.as_nanos());
        if until.is_some_and(|u| t > u) {
            break;
        }
        if t + 1e-9 < next {
            continue;
        }
        let q: Option<Vec<f64>> = std::iter::once("cart".to_string())
            .chain((1..=n).map(|i| format!("theta{i}")))
            .map(|name| joint(js, &name).and_then(|i| js.position.get(i).copied()))
            .collect();
        if let Some(points) = q.and_then(|q| model.joint_points(q[0], &q[1..]).ok()) {
            frames.push((t, points));
            next = t + every;
        }
    }
    let Some((t_last, _)) = frames.last().cloned() else {
        return Err(BagError::NoData {
            file: bag.path.display().to_string(),
            what: "no joint state with the rig's joints",
        });
    };
    // All but the last pose in one grey series (NaN breaks the line between poses), the
    // carts as short bars, the last pose in colour.
    let (mut gx, mut gz, mut cx, mut cz) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (_, pts) in &frames[..frames.len() - 1] {
        for p in pts {
            gx.push(p[0]);
            gz.push(p[1]);
        }
        gx.push(f64::NAN);
        gz.push(f64::NAN);
    }
    for (_, pts) in &frames {
        let y = pts[0][0];
        cx.extend([y - 0.05, y + 0.05, f64::NAN]);
        cz.extend([0.0, 0.0, f64::NAN]);
    }
    let last = &frames[frames.len() - 1].1;
    let title = format!(
        "{} poses every {every} s, 0 to {t_last:.2} s - {}",
        frames.len(),
        bag.path.display()
    );
    let panel = Panel::new("the pendulum in its plane of motion", "up [m]")
        .with_series(Series::new(
            "earlier poses",
            gx,
            gz,
            Style::solid(Rgb::new(170, 170, 170)),
        ))
        .with_series(Series::new("cart", cx, cz, Style::palette(3)))
        .with_series(Series::new(
            format!("at {t_last:.2} s"),
            last.iter().map(|p| p[0]).collect(),
            last.iter().map(|p| p[1]).collect(),
            Style::palette(0),
        ));
    Ok(Figure::new(title, 1400, 700)
        .with_panel(panel)
        .with_x_label("along the rail [m]"))
}
