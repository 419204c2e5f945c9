//! `pendulum bag plot`: a figure of the run against t [s] from the first sample: cart
//! position y [m], one panel per link angle θi [deg] (true state solid, estimate dashed when
//! both are recorded), and the control u [m/s²] from `rcp/command`.

use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::JointState;
use pendulum_plot::{Figure, Panel, Series, Style};
use pendulum_recorder::{Bag, RUN_METADATA};

use super::summary::{joint, Run};

/// The DAC channel and scale [(m/s²)/V] of the control: the `run` metadata keys `accel_dac`
/// and `accel_per_volt` if present, else [`ChannelMap::default`].
pub fn control_scale(bag: &Bag) -> anyhow::Result<(usize, f64)> {
    let d = ChannelMap::default();
    let meta = bag.metadata(RUN_METADATA);
    let get = |k: &str| meta.and_then(|m| m.get(k));
    let dac = match get("accel_dac") {
        None => d.accel_dac,
        Some(v) => v
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&c| c < pendulum_msgs::DAC_CHANNELS)
            .ok_or_else(|| {
                anyhow::anyhow!("run metadata accel_dac = {v:?} is not a DAC channel 0..4")
            })?,
    };
    let scale = match get("accel_per_volt") {
        None => d.accel_per_volt,
        Some(v) => v
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite())
            .ok_or_else(|| {
                anyhow::anyhow!("run metadata accel_per_volt = {v:?} is not a number")
            })?,
    };
    Ok((dac, scale))
}

/// (t [s], value) of joint `name`'s position in `states`, scaled by `k`.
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

/// The figure of `bag`'s run (rig namespace `ns`, found in the file if `None`).
pub fn figure(bag: &Bag, ns: Option<&str>) -> anyhow::Result<Figure> {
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
