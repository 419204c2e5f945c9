//! End-to-end rendering tests through the public API.

use pendulum_plot::{
    nice_ticks, Dash, Figure, Image, Panel, PlotError, Rgb, Series, Style, PALETTE,
};

fn decode(bytes: Vec<u8>) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut buf).expect("PNG frame");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn pixel(raw: &[u8], width: u32, x: u32, y: u32) -> Rgb {
    let i = (y as usize * width as usize + x as usize) * 3;
    Rgb::new(raw[i], raw[i + 1], raw[i + 2])
}

fn linspace(n: usize, t_end: f64) -> Vec<f64> {
    (0..n).map(|i| t_end * i as f64 / (n - 1) as f64).collect()
}

/// Two panels; the first has a ramp 0..1 and a constant line at 0.5 over t = 0..10.
fn two_panel_figure() -> Figure {
    let t = linspace(101, 10.0);
    let ramp: Vec<f64> = t.iter().map(|t| t / 10.0).collect();
    let half = vec![0.5; t.len()];
    let wave: Vec<f64> = t.iter().map(|t| (t * 2.0).sin() * 20.0).collect();
    Figure::new("Test figure", 900, 600)
        .with_panel(
            Panel::new("y", "m")
                .with_series(Series::new("ramp", t.clone(), ramp, Style::palette(0)))
                .with_series(Series::new("half", t.clone(), half, Style::palette(3))),
        )
        .with_panel(Panel::new("theta1", "deg").with_line("run", t, wave))
}

#[test]
fn png_decodes_with_requested_size() {
    let fig = two_panel_figure();
    let (w, h, raw) = decode(fig.to_png().unwrap());
    assert_eq!((w, h), (900, 600));
    assert_eq!(raw.len(), 900 * 600 * 3);
    assert_eq!(raw, fig.render_rgb().unwrap().into_raw());
}

#[test]
fn horizontal_line_pixel_has_series_colour_and_background_is_white() {
    let fig = two_panel_figure();
    let layout = fig.layout().unwrap();
    let (w, _, raw) = decode(fig.to_png().unwrap());
    let p0 = &layout.panels[0];

    // The constant series at v = 0.5, sampled at t = 2 (where the ramp is at 0.2, far away).
    let (x, y) = p0.value_to_pixel(2.0, 0.5);
    let (x, y) = (x.round() as u32, y.round() as u32);
    assert!(p0.plot.contains(x, y));
    assert_eq!(pixel(&raw, w, x, y), PALETTE[3]);
    // Further along too, and it is 2 px thick (the row below as well).
    let x7 = p0.x_to_pixel(7.3).round() as u32;
    assert_eq!(pixel(&raw, w, x7, y), PALETTE[3]);
    assert_eq!(pixel(&raw, w, x7, y + 1), PALETTE[3]);

    // The ramp passes through (5, 0.5) under the later-drawn constant; check (8, 0.8).
    let (rx, ry) = p0.value_to_pixel(8.0, 0.8);
    assert_eq!(
        pixel(&raw, w, rx.round() as u32, ry.round() as u32),
        PALETTE[0]
    );

    // Background: the image corner, and a plot pixel away from lines and grid.
    assert_eq!(pixel(&raw, w, 0, 0), Rgb::WHITE);
    assert_eq!(pixel(&raw, w, w - 1, 599), Rgb::WHITE);
    // Midway between grid lines, above the ramp (v > t / 10) and away from the 0.5 line.
    let mid = |ticks: &[f64], i: usize| 0.5 * (ticks[i] + ticks[i + 1]);
    let bt = mid(&p0.x_ticks, 0);
    let bv = mid(&p0.y_ticks, p0.y_ticks.len() - 2);
    assert!(bv > 0.6 && bt < 0.25 * p0.x_range.max, "{bt} {bv}");
    let (bx, by) = p0.value_to_pixel(bt, bv);
    assert_eq!(
        pixel(&raw, w, bx.round() as u32, by.round() as u32),
        Rgb::WHITE
    );
}

#[test]
fn shared_x_range_and_stacked_panels() {
    let mut fig = two_panel_figure();
    fig.panels[1].series[0].t.iter_mut().for_each(|t| *t += 5.0); // 5..15
    let layout = fig.layout().unwrap();
    let (a, b) = (&layout.panels[0], &layout.panels[1]);
    assert_eq!((a.x_range.min, a.x_range.max), (0.0, 15.0));
    assert_eq!(a.x_range, b.x_range);
    assert_eq!(a.plot.x, b.plot.x);
    assert_eq!(a.plot.width, b.plot.width);
    assert!(a.plot.bottom() < b.plot.y);
    assert!(b.plot.bottom() < layout.height);
    // y range: data 0..1 plus 5 %.
    assert!((a.y_range.min + 0.05).abs() < 1e-12 && (a.y_range.max - 1.05).abs() < 1e-12);
    assert!(a.y_ticks.iter().all(|v| a.y_range.contains(*v)));
    assert_eq!(a.x_to_pixel(0.0), f64::from(a.plot.x));
    assert_eq!(a.x_to_pixel(15.0), f64::from(a.plot.right()));
    assert_eq!(a.y_to_pixel(a.y_range.max), f64::from(a.plot.y));
}

#[test]
fn nan_inf_empty_and_constant_series_do_not_panic() {
    let t = linspace(50, 1.0);
    let mut v: Vec<f64> = t.iter().map(|t| t * t).collect();
    v[10] = f64::NAN;
    v[20] = f64::INFINITY;
    let mut t2 = t.clone();
    t2[30] = f64::NAN;
    let fig = Figure::new("nan", 400, 300)
        .with_panel(Panel::new("a", "").with_line("v", t.clone(), v).with_line(
            "empty",
            vec![],
            vec![],
        ))
        .with_panel(Panel::new("all nan", "").with_line("n", t.clone(), vec![f64::NAN; 50]))
        .with_panel(Panel::new("const", "").with_line("c", t2, vec![3.0; 50]))
        .with_panel(Panel::new("zero", "").with_line("z", t, vec![0.0; 50]))
        .with_panel(Panel::new("", ""));
    let layout = fig.layout().unwrap();
    assert_eq!(
        (layout.panels[1].y_range.min, layout.panels[1].y_range.max),
        (0.0, 1.0)
    );
    let c = layout.panels[2].y_range;
    assert!(
        (c.min - 2.7).abs() < 1e-12 && (c.max - 3.3).abs() < 1e-12,
        "{c:?}"
    );
    assert_eq!(
        (layout.panels[3].y_range.min, layout.panels[3].y_range.max),
        (-1.0, 1.0)
    );
    let (w, h, _) = decode(fig.to_png().unwrap());
    assert_eq!((w, h), (400, 300));

    // Only non-finite data anywhere, and a single point.
    let fig = Figure::new("", 300, 200)
        .with_panel(Panel::new("x", "").with_line("n", vec![f64::NAN], vec![1.0]))
        .with_panel(Panel::new("y", "").with_line("one", vec![2.0], vec![5.0]));
    fig.render_rgb().unwrap();
}

#[test]
fn errors_instead_of_panics() {
    let fig = two_panel_figure();
    let zero = Figure {
        width: 0,
        ..fig.clone()
    };
    assert!(matches!(
        zero.render_rgb(),
        Err(PlotError::ZeroSize {
            width: 0,
            height: 600
        })
    ));
    let zero = Figure {
        height: 0,
        ..fig.clone()
    };
    assert!(matches!(zero.to_png(), Err(PlotError::ZeroSize { .. })));
    let none = Figure {
        panels: vec![],
        ..fig.clone()
    };
    assert!(matches!(none.render_rgb(), Err(PlotError::NoPanels)));
    let huge = Figure {
        width: u32::MAX,
        height: u32::MAX,
        ..fig.clone()
    };
    assert!(matches!(huge.render_rgb(), Err(PlotError::TooLarge { .. })));
    for (w, h) in [(1, 1), (30, 600), (900, 40), (2, 5000)] {
        let small = Figure {
            width: w,
            height: h,
            ..fig.clone()
        };
        assert!(
            matches!(small.render_rgb(), Err(PlotError::TooSmall { .. })),
            "{w}x{h}"
        );
    }
    let mut bad = fig.clone();
    bad.panels[1].series[0].v.pop();
    let err = bad.render_rgb().unwrap_err();
    assert!(matches!(
        err,
        PlotError::LengthMismatch { t: 101, v: 100, .. }
    ));
    assert!(err.to_string().contains("theta1"), "{err}");
    let err = fig
        .save_png(std::path::Path::new("/nonexistent-dir/x.png"))
        .unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err}");
}

#[test]
fn save_png_writes_a_file() {
    let path = std::env::temp_dir().join(format!("pendulum_plot_test_{}.png", std::process::id()));
    two_panel_figure().save_png(&path).unwrap();
    let (w, h, _) = decode(std::fs::read(&path).unwrap());
    std::fs::remove_file(&path).unwrap();
    assert_eq!((w, h), (900, 600));
}

#[test]
fn small_sizes_never_panic() {
    let fig = two_panel_figure();
    for w in (1..200).step_by(7) {
        for h in (1..200).step_by(11) {
            let f = Figure {
                width: w,
                height: h,
                ..fig.clone()
            };
            match f.render_rgb() {
                Ok(img) => assert_eq!((img.width(), img.height()), (w, h)),
                Err(PlotError::TooSmall { .. }) => {}
                Err(e) => panic!("{w}x{h}: {e}"),
            }
        }
    }
}

#[test]
fn long_series_render_quickly() {
    // 100 s at 2 kHz, five panels with a plan (dashed) and a run each.
    let t = linspace(200_001, 100.0);
    let mut fig = Figure::new("long", 1200, 900);
    for k in 0..5 {
        let run: Vec<f64> = t.iter().map(|t| (t * (k + 1) as f64).sin()).collect();
        let plan: Vec<f64> = run.iter().map(|v| v * 0.9).collect();
        fig = fig.with_panel(
            Panel::new(format!("p{k}"), "")
                .with_series(Series::new(
                    "plan",
                    t.clone(),
                    plan,
                    Style::palette(1).into_dashed(),
                ))
                .with_series(Series::new("run", t.clone(), run, Style::palette(0))),
        );
    }
    let start = std::time::Instant::now();
    let img: Image = fig.render_rgb().unwrap();
    let elapsed = start.elapsed();
    assert_eq!(img.width(), 1200);
    // Generous bound so that unoptimised test builds pass on a slow machine.
    assert!(elapsed.as_secs_f64() < 10.0, "{elapsed:?}");
}

#[test]
fn styles() {
    assert_eq!(Style::default(), Style::palette(0));
    assert_eq!(Style::palette(6), Style::palette(0));
    assert_eq!(Style::palette(2).into_dashed().dash, Dash::Dashed);
    assert_eq!(Style::dashed(Rgb::BLACK).colour, Rgb::BLACK);
    let p = Panel::new("a", "b")
        .with_line("x", vec![], vec![])
        .with_line("y", vec![], vec![]);
    assert_eq!(p.series[1].style, Style::palette(1));
}

#[test]
fn nice_tick_known_answers() {
    assert_eq!(nice_ticks(0.0, 1.0, 5), vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
    assert_eq!(nice_ticks(-3.7, 12.1, 5), vec![0.0, 5.0, 10.0]);
}
