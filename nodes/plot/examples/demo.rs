//! Writes `/tmp/plot_demo.png`: a five-panel cart-pendulum style figure of sine waves with a
//! dashed "plan" overlaid on a solid "run" (20 s at 1 kHz, one spike and one NaN gap).

use std::f64::consts::PI;
use std::path::Path;

use pendulum_plot::{Figure, Panel, PlotError, Series, Style};

fn main() -> Result<(), PlotError> {
    let n = 20_001;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
    let wave = |amp: f64, freq: f64, phase: f64| -> Vec<f64> {
        t.iter()
            .map(|t| amp * (2.0 * PI * freq * t + phase).sin() * (-t / 15.0).exp())
            .collect()
    };

    let mut y_run = wave(0.3, 0.25, 0.0);
    y_run[12_345] = 0.45; // a one-sample spike must survive decimation
    let mut theta2 = wave(8.0, 1.1, 1.0);
    for v in &mut theta2[7_000..7_400] {
        *v = f64::NAN; // a gap in the data
    }
    let u: Vec<f64> = t
        .iter()
        .map(|t| 4.0 * (2.0 * PI * 0.8 * t).cos() + 0.5 * (37.0 * t).sin())
        .collect();

    let panel = |title: &str, unit: &str, plan: Vec<f64>, run: Vec<f64>| {
        Panel::new(title, unit)
            .with_series(Series::new(
                "plan",
                t.clone(),
                plan,
                Style::palette(1).into_dashed(),
            ))
            .with_series(Series::new("run", t.clone(), run, Style::palette(0)))
    };

    let fig = Figure::new("Triple pendulum on cart: plan vs run (demo)", 1200, 900)
        .with_panel(panel("cart position y", "m", wave(0.28, 0.25, 0.1), y_run))
        .with_panel(panel(
            "theta1",
            "deg",
            wave(14.0, 0.6, 0.2),
            wave(15.0, 0.6, 0.0),
        ))
        .with_panel(
            Panel::new("theta2", "deg")
                .with_line("theta2", t.clone(), theta2)
                .with_line("theta3", t.clone(), wave(-5.0, 1.7, 0.0)),
        )
        .with_panel(Panel::new("theta3", "deg").with_series(Series::new(
            "constant 0.25",
            t.clone(),
            vec![0.25; n],
            Style::palette(2),
        )))
        .with_panel(Panel::new("control u", "m/s^2").with_series(Series::new(
            "u (limit +-5 m/s^2)",
            t.clone(),
            u,
            Style::palette(3),
        )));

    let path = Path::new("/tmp/plot_demo.png");
    fig.save_png(path)?;
    println!("wrote {}", path.display());
    Ok(())
}
