//! Dependency-light time-series plots rendered to PNG.
//!
//! A [`Figure`] is a stack of [`Panel`]s that share one x axis (time); each panel holds any
//! number of [`Series`] (e.g. "plan" dashed and "run" solid). Rendering needs no fonts or
//! system libraries: text is drawn with a built-in 5×8 bitmap font and the image is encoded
//! with the pure-Rust `png` crate.
//!
//! ```
//! use pendulum_plot::{Figure, Panel, Series, Style};
//!
//! let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
//! let y: Vec<f64> = t.iter().map(|t| 0.2 * t.sin()).collect();
//! let fig = Figure::new("cart", 800, 400)
//!     .with_panel(Panel::new("y", "m").with_series(Series::new("run", t.clone(), y, Style::palette(0))));
//! let png = fig.to_png().unwrap();
//! assert_eq!(&png[1..4], b"PNG");
//! ```
//!
//! # What is drawn
//!
//! * The figure title centred at the top (larger text).
//! * Per panel: a header line with `title [unit]` on the left and a legend (colour sample
//!   plus label for every series with a non-empty label) on the right; a framed plot area
//!   with a light grid at the tick values (the `0` line a little darker), tick marks and
//!   numeric tick labels on the y axis.
//! * The shared x axis: tick marks on every panel, numeric labels and
//!   [`Figure::x_label`] under the last panel only.
//!
//! # Ranges and ticks
//!
//! The x range is the union of the time stamps of all finite points of all series (no
//! margin). Each panel's y range is its data range widened by 5 % on both sides. A constant
//! (zero-span) range `c` becomes `c ± 10 % |c|`, or `-1..1` for `c == 0`; a panel (or figure)
//! without any finite point uses `0..1`. Tick values come from [`nice_ticks`] and lie
//! inside those ranges.
//!
//! Points where `t` or `v` is NaN or infinite are skipped and break the line. Long series
//! are decimated per pixel column (first, min, max and last point of every column are kept),
//! so spikes survive and 200 000-point series render in milliseconds.
//!
//! # Text
//!
//! The font covers printable ASCII (0x20–0x7E). Any other character is drawn as a hollow
//! box, so write names in ASCII: `"theta1"` instead of `"θ1"`, `"deg"` instead of `"°"`,
//! `"m/s^2"` instead of `"m/s²"`, `"u"` for `"µ"`.
//!
//! Text is drawn at an integer scale chosen from the figure size ([`Layout::text_scale`]):
//! 1 below 1000 px (width, or 4/3 × height if smaller), 2 up to 1500 px and so on; the
//! figure title uses one step more.

#![warn(missing_docs)]

mod font;
mod raster;
mod svg;
mod ticks;

use std::path::{Path, PathBuf};

pub use raster::Image;
pub use ticks::{format_tick, nice_step, nice_ticks};

use raster::{Clip, Pen};

/// Largest number of pixels (`width × height`) a figure may have (64 Mpx, ~200 MB of RGB).
pub const MAX_PIXELS: u64 = 1 << 26;

/// Smallest plot-area width in pixels; narrower figures are [`PlotError::TooSmall`].
pub const MIN_PLOT_WIDTH: u32 = 16;

/// Smallest per-panel plot-area height in pixels; lower figures are [`PlotError::TooSmall`].
pub const MIN_PLOT_HEIGHT: u32 = 8;

/// An 8-bit RGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rgb {
    /// Red channel.
    pub r: u8,
    /// Green channel.
    pub g: u8,
    /// Blue channel.
    pub b: u8,
}

impl Rgb {
    /// White, the figure background.
    pub const WHITE: Rgb = Rgb::new(255, 255, 255);
    /// Black.
    pub const BLACK: Rgb = Rgb::new(0, 0, 0);

    /// A colour from its red, green and blue channels.
    pub const fn new(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b }
    }
}

/// Default series colours (the first six of the "tab10" palette): blue, orange, green,
/// red, purple, brown.
pub const PALETTE: [Rgb; 6] = [
    Rgb::new(31, 119, 180),
    Rgb::new(255, 127, 14),
    Rgb::new(44, 160, 44),
    Rgb::new(214, 39, 40),
    Rgb::new(148, 103, 189),
    Rgb::new(140, 86, 75),
];

const TEXT: Rgb = Rgb::new(25, 25, 25);
const AXIS: Rgb = Rgb::new(70, 70, 70);
const GRID: Rgb = Rgb::new(226, 226, 226);
const ZERO_GRID: Rgb = Rgb::new(185, 185, 185);

/// Line pattern of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Dash {
    /// A continuous line.
    #[default]
    Solid,
    /// A dashed line (e.g. for a plan or reference overlaid on a run).
    Dashed,
}

/// How a series is drawn: colour and line pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Style {
    /// Line colour.
    pub colour: Rgb,
    /// Line pattern.
    pub dash: Dash,
}

impl Style {
    /// A solid line in `colour`.
    pub const fn solid(colour: Rgb) -> Self {
        Self {
            colour,
            dash: Dash::Solid,
        }
    }

    /// A dashed line in `colour`.
    pub const fn dashed(colour: Rgb) -> Self {
        Self {
            colour,
            dash: Dash::Dashed,
        }
    }

    /// A solid line in palette colour `i` (wrapping around [`PALETTE`]).
    pub const fn palette(i: usize) -> Self {
        Self::solid(PALETTE[i % PALETTE.len()])
    }

    /// The same colour, dashed.
    pub const fn into_dashed(self) -> Self {
        Self::dashed(self.colour)
    }
}

impl Default for Style {
    /// A solid line in the first palette colour.
    fn default() -> Self {
        Self::palette(0)
    }
}

/// One time series: samples `(t[i], v[i])` drawn as a line.
///
/// `t` and `v` must have the same length (else rendering fails with
/// [`PlotError::LengthMismatch`]); they may be empty. `t` is expected to be increasing;
/// non-finite samples break the line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend label (ASCII, see the crate docs); an empty label omits the legend entry.
    pub label: String,
    /// Time stamps (x values).
    pub t: Vec<f64>,
    /// Values (y values).
    pub v: Vec<f64>,
    /// Colour and line pattern.
    pub style: Style,
}

impl Series {
    /// A series from its label, time stamps, values and style.
    pub fn new(label: impl Into<String>, t: Vec<f64>, v: Vec<f64>, style: Style) -> Self {
        Self {
            label: label.into(),
            t,
            v,
            style,
        }
    }
}

/// One panel of a figure: a plot area with its own y axis.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Panel title shown in the header, e.g. `"theta1"`.
    pub title: String,
    /// Unit shown after the title in brackets, e.g. `"deg"` gives `"theta1 [deg]"`; empty
    /// for none.
    pub unit: String,
    /// The series drawn in this panel, in drawing order (later ones on top).
    pub series: Vec<Series>,
}

impl Panel {
    /// An empty panel with a title and unit.
    pub fn new(title: impl Into<String>, unit: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            unit: unit.into(),
            series: Vec::new(),
        }
    }

    /// Adds a series (builder style).
    pub fn with_series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// Adds a solid series coloured by its index in this panel ([`Style::palette`]).
    pub fn with_line(self, label: impl Into<String>, t: Vec<f64>, v: Vec<f64>) -> Self {
        let style = Style::palette(self.series.len());
        self.with_series(Series::new(label, t, v, style))
    }
}

/// A figure: vertically stacked panels sharing the x axis, rendered to an RGB image or PNG.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Title centred at the top; empty for none.
    pub title: String,
    /// Panels from top to bottom; at least one is required.
    pub panels: Vec<Panel>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Label of the shared x axis under the last panel, e.g. `"t [s]"`; empty for none.
    pub x_label: String,
}

/// Why a figure could not be rendered or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The figure has no panels.
    #[error("figure has no panels")]
    NoPanels,
    /// Width or height is zero.
    #[error("figure size {width}x{height} has a zero dimension")]
    ZeroSize {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
    },
    /// The figure has more than [`MAX_PIXELS`] pixels.
    #[error("figure size {width}x{height} exceeds the limit of {MAX_PIXELS} pixels")]
    TooLarge {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
    },
    /// After margins, text and headers there is less than [`MIN_PLOT_WIDTH`] ×
    /// [`MIN_PLOT_HEIGHT`] left for each panel's plot area.
    #[error("figure size {width}x{height} is too small for {panels} panel(s)")]
    TooSmall {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// Number of panels.
        panels: usize,
    },
    /// A series has different numbers of time stamps and values.
    #[error("series {series:?} in panel {panel:?} has {t} time stamps but {v} values")]
    LengthMismatch {
        /// Title of the panel holding the series.
        panel: String,
        /// Label of the series.
        series: String,
        /// `t.len()`.
        t: usize,
        /// `v.len()`.
        v: usize,
    },
    /// The PNG encoder failed.
    #[error("PNG encoding failed: {0}")]
    Encode(#[from] png::EncodingError),
    /// Writing the PNG file failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// A closed value interval `min..=max` of an axis (`min < max` for rendered figures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisRange {
    /// Value at the left/bottom edge of the plot area.
    pub min: f64,
    /// Value at the right/top edge of the plot area.
    pub max: f64,
}

impl AxisRange {
    /// `max - min`.
    pub fn span(&self) -> f64 {
        self.max - self.min
    }

    /// Whether `value` lies in `min..=max`.
    pub fn contains(&self, value: f64) -> bool {
        value >= self.min && value <= self.max
    }
}

/// A pixel rectangle: columns `x..x + width`, rows `y..y + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Leftmost column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl Rect {
    /// Whether pixel (`x`, `y`) lies inside.
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x && y >= self.y && x - self.x < self.width && y - self.y < self.height
    }

    /// Last column inside (`x + width - 1`).
    pub fn right(&self) -> u32 {
        self.x + self.width.saturating_sub(1)
    }

    /// Last row inside (`y + height - 1`).
    pub fn bottom(&self) -> u32 {
        self.y + self.height.saturating_sub(1)
    }

    fn clip(&self) -> Clip {
        Clip {
            x0: i64::from(self.x),
            y0: i64::from(self.y),
            x1: i64::from(self.right()),
            y1: i64::from(self.bottom()),
        }
    }
}

/// Where one panel is drawn and how its values map to pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelLayout {
    /// The data area; the frame is drawn just outside it. Lines are clipped to it.
    pub plot: Rect,
    /// The shared x (time) range.
    pub x_range: AxisRange,
    /// This panel's y range.
    pub y_range: AxisRange,
    /// x tick values (shared by all panels).
    pub x_ticks: Vec<f64>,
    /// y tick values.
    pub y_ticks: Vec<f64>,
}

impl PanelLayout {
    /// Column of time `t`: `x_range.min` maps to `plot.x`, `x_range.max` to
    /// `plot.right()`. Integer results are pixel centres; round to get the pixel.
    pub fn x_to_pixel(&self, t: f64) -> f64 {
        let frac = (t - self.x_range.min) / self.x_range.span();
        f64::from(self.plot.x) + frac * f64::from(self.plot.width.saturating_sub(1))
    }

    /// Row of value `v`: `y_range.max` maps to `plot.y`, `y_range.min` to
    /// `plot.bottom()`. Integer results are pixel centres; round to get the pixel.
    pub fn y_to_pixel(&self, v: f64) -> f64 {
        let frac = (self.y_range.max - v) / self.y_range.span();
        f64::from(self.plot.y) + frac * f64::from(self.plot.height.saturating_sub(1))
    }

    /// `(x_to_pixel(t), y_to_pixel(v))`.
    ///
    /// A series is drawn through the rounded positions with 2-pixel-thick lines (thicker at
    /// text scale ≥ 3): the rounded pixel itself always carries the series colour (unless a
    /// later series covers it), the second pixel lies below (shallow lines) or to the right
    /// (steep lines).
    pub fn value_to_pixel(&self, t: f64, v: f64) -> (f64, f64) {
        (self.x_to_pixel(t), self.y_to_pixel(v))
    }
}

/// The computed geometry of a figure (see [`Figure::layout`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Integer scale of the bitmap font (the title uses `text_scale + 1`).
    pub text_scale: u32,
    /// One entry per panel, top to bottom.
    pub panels: Vec<PanelLayout>,
}

/// Pixel sizes derived from the text scale.
#[derive(Debug, Clone, Copy)]
struct Metrics {
    s: u32,
    title_s: u32,
    pad: u32,
    tick: u32,
    /// Height of one line of text (glyph cell incl. descender).
    text_h: u32,
    /// Horizontal advance of one character.
    char_w: u32,
    /// Header above each plot area (title + legend), frame included.
    header: u32,
    /// Space under a plot area before the next header, frame and tick marks included.
    gap: u32,
    thickness: u32,
}

impl Metrics {
    fn new(s: u32) -> Self {
        let pad = 4 * s;
        let tick = 3 * s + 1;
        let text_h = font::GLYPH_H * s;
        Self {
            s,
            title_s: s + 1,
            pad,
            tick,
            text_h,
            char_w: font::ADVANCE * s,
            header: pad + text_h + s + 2,
            gap: 1 + tick + s,
            thickness: s.max(2),
        }
    }

    fn title_h(&self, title: &str) -> u32 {
        if title.is_empty() {
            self.pad
        } else {
            2 * self.pad + font::GLYPH_H * self.title_s
        }
    }

    fn bottom_h(&self, x_label: &str) -> u32 {
        let label = if x_label.is_empty() {
            0
        } else {
            3 * self.s + self.text_h
        };
        1 + self.tick + 2 * self.s + self.text_h + label + self.pad
    }
}

/// Font scale for a figure of this size (see the crate docs).
fn text_scale(width: u32, height: u32) -> u32 {
    let eff = u64::from(width).min(u64::from(height) * 4 / 3);
    (eff / 500).clamp(1, 4) as u32
}

/// Min and max over `values` (non-finite ones skipped), or `None` if there are none.
fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `lo..hi` made usable as an axis: zero (or float-noise) spans become `c ± 10 % |c|`
/// (`-1..1` at zero), others are widened by `margin × span` on each side.
fn axis_range(lo: f64, hi: f64, margin: f64) -> AxisRange {
    let span = hi - lo;
    let mag = lo.abs().max(hi.abs());
    if span.is_nan() || span <= mag * 1e-12 {
        let c = 0.5 * lo + 0.5 * hi;
        let half = if c == 0.0 { 1.0 } else { c.abs() * 0.1 };
        return AxisRange {
            min: c - half,
            max: c + half,
        };
    }
    let m = span * margin;
    if m.is_finite() && (lo - m).is_finite() && (hi + m).is_finite() {
        AxisRange {
            min: lo - m,
            max: hi + m,
        }
    } else {
        AxisRange { min: lo, max: hi }
    }
}

/// Finite `(t, v)` samples of a series.
fn finite_points(s: &Series) -> impl Iterator<Item = (f64, f64)> + '_ {
    s.t.iter()
        .zip(&s.v)
        .map(|(&t, &v)| (t, v))
        .filter(|(t, v)| t.is_finite() && v.is_finite())
}

const UNIT_RANGE: AxisRange = AxisRange { min: 0.0, max: 1.0 };

impl Figure {
    /// An empty figure of `width × height` pixels with x label `"t [s]"`.
    pub fn new(title: impl Into<String>, width: u32, height: u32) -> Self {
        Self {
            title: title.into(),
            panels: Vec::new(),
            width,
            height,
            x_label: "t [s]".to_string(),
        }
    }

    /// Adds a panel below the existing ones (builder style).
    pub fn with_panel(mut self, panel: Panel) -> Self {
        self.panels.push(panel);
        self
    }

    /// Sets the x-axis label (builder style).
    pub fn with_x_label(mut self, x_label: impl Into<String>) -> Self {
        self.x_label = x_label.into();
        self
    }

    fn validate(&self) -> Result<(), PlotError> {
        let (width, height) = (self.width, self.height);
        if width == 0 || height == 0 {
            return Err(PlotError::ZeroSize { width, height });
        }
        if u64::from(width) * u64::from(height) > MAX_PIXELS {
            return Err(PlotError::TooLarge { width, height });
        }
        if self.panels.is_empty() {
            return Err(PlotError::NoPanels);
        }
        for p in &self.panels {
            for s in &p.series {
                if s.t.len() != s.v.len() {
                    return Err(PlotError::LengthMismatch {
                        panel: p.title.clone(),
                        series: s.label.clone(),
                        t: s.t.len(),
                        v: s.v.len(),
                    });
                }
            }
        }
        Ok(())
    }

    /// The shared x range (see the crate docs).
    fn x_range(&self) -> AxisRange {
        let ts = self
            .panels
            .iter()
            .flat_map(|p| &p.series)
            .flat_map(|s| finite_points(s).map(|(t, _)| t));
        extent(ts).map_or(UNIT_RANGE, |(lo, hi)| axis_range(lo, hi, 0.0))
    }

    /// Computes where everything goes: plot rectangles, ranges and ticks.
    ///
    /// This is the public mapping used by [`Figure::render_rgb`]; use
    /// [`PanelLayout::value_to_pixel`] to find where a sample is drawn.
    ///
    /// # Errors
    ///
    /// [`PlotError::ZeroSize`], [`PlotError::TooLarge`], [`PlotError::NoPanels`],
    /// [`PlotError::LengthMismatch`] or [`PlotError::TooSmall`].
    pub fn layout(&self) -> Result<Layout, PlotError> {
        self.validate()?;
        let (width, height) = (self.width, self.height);
        let too_small = PlotError::TooSmall {
            width,
            height,
            panels: self.panels.len(),
        };
        let s = text_scale(width, height);
        let m = Metrics::new(s);
        let n = self.panels.len() as u64;

        // Vertical: title, n × (header + plot) with gaps, bottom axis labels.
        let title_h = u64::from(m.title_h(&self.title));
        let fixed = title_h
            + u64::from(m.bottom_h(&self.x_label))
            + n * u64::from(m.header)
            + (n - 1) * u64::from(m.gap);
        let avail = u64::from(height).saturating_sub(fixed);
        let each = avail / n;
        if each < u64::from(MIN_PLOT_HEIGHT) {
            return Err(too_small);
        }
        let extra = avail % n;
        let mut heights = Vec::with_capacity(self.panels.len());
        for i in 0..n {
            heights.push((each + u64::from(i < extra)) as u32);
        }

        // y ranges and ticks; the widest y label fixes the left margin.
        let x_range = self.x_range();
        let mut y_axes = Vec::with_capacity(self.panels.len());
        let mut label_w = 0;
        for (p, &h) in self.panels.iter().zip(&heights) {
            let ys = p
                .series
                .iter()
                .flat_map(|s| finite_points(s).map(|(_, v)| v));
            let y_range = extent(ys).map_or(UNIT_RANGE, |(lo, hi)| axis_range(lo, hi, 0.05));
            let target = (h / (m.text_h * 3 + 6)).clamp(2, 10) as usize;
            let y_ticks = nice_ticks(y_range.min, y_range.max, target);
            let step = ticks::step_of(&y_ticks, y_range.span());
            for &v in &y_ticks {
                label_w = label_w.max(font::text_width(&format_tick(v, step), s));
            }
            y_axes.push((y_range, y_ticks));
        }
        let left = u64::from(m.pad + label_w + 2 * s + m.tick + 1);
        let right = u64::from(m.pad + 3 * m.char_w);
        let plot_w = u64::from(width).saturating_sub(left + right);
        if plot_w < u64::from(MIN_PLOT_WIDTH) {
            return Err(too_small);
        }
        let (left, plot_w) = (left as u32, plot_w as u32);

        // x ticks: as many as fit without labels colliding.
        let mut target = (plot_w / (m.char_w * 14)).clamp(2, 20) as usize;
        let x_ticks = loop {
            let ticks = nice_ticks(x_range.min, x_range.max, target);
            let step = ticks::step_of(&ticks, x_range.span());
            let widest = ticks
                .iter()
                .map(|&v| font::text_width(&format_tick(v, step), s))
                .max()
                .unwrap_or(0);
            let spacing = step / x_range.span() * f64::from(plot_w);
            if target <= 1 || spacing >= f64::from(widest + 2 * m.char_w) {
                break ticks;
            }
            target -= 1;
        };

        let mut panels = Vec::with_capacity(self.panels.len());
        let mut y = title_h as u32;
        for (h, (y_range, y_ticks)) in heights.into_iter().zip(y_axes) {
            let plot = Rect {
                x: left,
                y: y + m.header,
                width: plot_w,
                height: h,
            };
            y = plot.y + h + m.gap;
            panels.push(PanelLayout {
                plot,
                x_range,
                y_range,
                x_ticks: x_ticks.clone(),
                y_ticks,
            });
        }
        Ok(Layout {
            width,
            height,
            text_scale: s,
            panels,
        })
    }

    /// Renders the figure into an RGB image of `width × height` pixels.
    ///
    /// # Errors
    ///
    /// As [`Figure::layout`].
    pub fn render_rgb(&self) -> Result<Image, PlotError> {
        let layout = self.layout()?;
        let m = Metrics::new(layout.text_scale);
        let mut img = Image::new(self.width, self.height, Rgb::WHITE);
        for (panel, pl) in self.panels.iter().zip(&layout.panels) {
            draw_panel(&mut img, m, panel, pl);
        }
        if let Some(last) = layout.panels.last() {
            draw_x_labels(&mut img, m, last, &self.x_label);
        }
        if !self.title.is_empty() {
            let w = font::text_width(&self.title, m.title_s);
            let x = (i64::from(self.width) - i64::from(w)) / 2;
            img.text(x.max(0), i64::from(m.pad), &self.title, m.title_s, TEXT);
        }
        Ok(img)
    }

    /// Renders the figure and encodes it as an 8-bit RGB PNG.
    ///
    /// # Errors
    ///
    /// As [`Figure::layout`], or [`PlotError::Encode`].
    pub fn to_png(&self) -> Result<Vec<u8>, PlotError> {
        self.render_rgb()?.to_png()
    }

    /// Renders the figure and writes it as a PNG file at `path`.
    ///
    /// # Errors
    ///
    /// As [`Figure::to_png`], or [`PlotError::Io`] if the file cannot be written.
    pub fn save_png(&self, path: &Path) -> Result<(), PlotError> {
        let bytes = self.to_png()?;
        std::fs::write(path, bytes).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// Grid, series, frame, y ticks and labels, header (title + legend) of one panel.
fn draw_panel(img: &mut Image, m: Metrics, panel: &Panel, pl: &PanelLayout) {
    let r = pl.plot;
    let (x0, y0) = (i64::from(r.x), i64::from(r.y));
    let (x1, y1) = (i64::from(r.right()), i64::from(r.bottom()));
    let s = i64::from(m.s);

    // Grid.
    for &t in &pl.x_ticks {
        let x = pl.x_to_pixel(t).round() as i64;
        img.fill(x, y0, x, y1, GRID);
    }
    for &v in &pl.y_ticks {
        let y = pl.y_to_pixel(v).round() as i64;
        let c = if v == 0.0 { ZERO_GRID } else { GRID };
        img.fill(x0, y, x1, y, c);
    }

    // Series.
    for series in &panel.series {
        let mut pen = pen_for(m, series.style);
        for line in pixel_polylines(series, pl) {
            pen.polyline(img, r.clip(), &line);
        }
    }

    // Frame and tick marks (x on every panel, y with labels).
    img.fill(x0 - 1, y0 - 1, x1 + 1, y0 - 1, AXIS);
    img.fill(x0 - 1, y1 + 1, x1 + 1, y1 + 1, AXIS);
    img.fill(x0 - 1, y0 - 1, x0 - 1, y1 + 1, AXIS);
    img.fill(x1 + 1, y0 - 1, x1 + 1, y1 + 1, AXIS);
    let tick = i64::from(m.tick);
    for &t in &pl.x_ticks {
        let x = pl.x_to_pixel(t).round() as i64;
        img.fill(x, y1 + 2, x, y1 + 1 + tick, AXIS);
    }
    let step = ticks::step_of(&pl.y_ticks, pl.y_range.span());
    let cap = i64::from(font::CAP_H) * s;
    for &v in &pl.y_ticks {
        let y = pl.y_to_pixel(v).round() as i64;
        img.fill(x0 - 1 - tick, y, x0 - 2, y, AXIS);
        let label = format_tick(v, step);
        let w = i64::from(font::text_width(&label, m.s));
        img.text(x0 - 1 - tick - 2 * s - w, y - cap / 2, &label, m.s, TEXT);
    }

    // Header: "title [unit]" left, legend right.
    let text_y = y0 - 2 - s - i64::from(m.text_h);
    let heading = match (panel.title.is_empty(), panel.unit.is_empty()) {
        (_, true) => panel.title.clone(),
        (true, false) => format!("[{}]", panel.unit),
        (false, false) => format!("{} [{}]", panel.title, panel.unit),
    };
    img.text(x0, text_y, &heading, m.s, TEXT);
    let heading_end = x0 + i64::from(font::text_width(&heading, m.s));

    let sample = 8 * s + 6;
    let entries: Vec<&Series> = panel
        .series
        .iter()
        .filter(|s| !s.label.is_empty())
        .collect();
    let entry_w = |se: &Series| sample + 2 * s + i64::from(font::text_width(&se.label, m.s));
    let gap = 2 * i64::from(m.char_w);
    let total: i64 =
        entries.iter().map(|e| entry_w(e)).sum::<i64>() + gap * (entries.len() as i64 - 1).max(0);
    let mut x = (x1 + 1 - total).max(heading_end + gap);
    let line_y = text_y + cap / 2;
    let whole = Clip {
        x0: 0,
        y0: 0,
        x1: i64::from(img.width()) - 1,
        y1: i64::from(img.height()) - 1,
    };
    for e in entries {
        let mut pen = pen_for(m, e.style);
        pen.dash = pen.dash.map(|_| (sample as u32 / 3, sample as u32 / 5));
        pen.polyline(img, whole, &[(x, line_y), (x + sample - 1, line_y)]);
        img.text(x + sample + 2 * s, text_y, &e.label, m.s, TEXT);
        x += entry_w(e) + gap;
    }
}

/// x tick labels and the x-axis label under the last panel.
fn draw_x_labels(img: &mut Image, m: Metrics, pl: &PanelLayout, x_label: &str) {
    let s = i64::from(m.s);
    let top = i64::from(pl.plot.bottom()) + 2 + i64::from(m.tick) + 2 * s;
    let step = ticks::step_of(&pl.x_ticks, pl.x_range.span());
    let max_x = i64::from(img.width());
    for &t in &pl.x_ticks {
        let label = format_tick(t, step);
        let w = i64::from(font::text_width(&label, m.s));
        let x = (pl.x_to_pixel(t).round() as i64 - w / 2).clamp(0, (max_x - w).max(0));
        img.text(x, top, &label, m.s, TEXT);
    }
    if !x_label.is_empty() {
        let w = i64::from(font::text_width(x_label, m.s));
        let centre = i64::from(pl.plot.x) + i64::from(pl.plot.width) / 2;
        let y = top + i64::from(m.text_h) + 3 * s;
        img.text((centre - w / 2).max(0), y, x_label, m.s, TEXT);
    }
}

fn pen_for(m: Metrics, style: Style) -> Pen {
    let dash = match style.dash {
        Dash::Solid => None,
        Dash::Dashed => Some((7 * m.s + 2, 4 * m.s + 2)),
    };
    Pen::new(style.colour, m.thickness, dash)
}

/// A pixel-column bucket of consecutive samples.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    col: i64,
    first: i64,
    min: i64,
    max: i64,
    last: i64,
}

impl Bucket {
    fn flush(self, line: &mut Vec<(i64, i64)>) {
        for y in [self.first, self.min, self.max, self.last] {
            let p = (self.col, y);
            if line.last() != Some(&p) {
                line.push(p);
            }
        }
    }
}

/// Pixel coordinates are clamped to this magnitude so that a line never loops for long.
const PIXEL_LIMIT: f64 = (1u32 << 20) as f64;

/// The series as pixel polylines: one per run of finite samples, consecutive samples in
/// the same pixel column merged into (first, min, max, last) — at most 4 points per column.
fn pixel_polylines(series: &Series, pl: &PanelLayout) -> Vec<Vec<(i64, i64)>> {
    let mut lines = Vec::new();
    let mut line = Vec::new();
    let mut bucket: Option<Bucket> = None;
    for (&t, &v) in series.t.iter().zip(&series.v) {
        if !(t.is_finite() && v.is_finite()) {
            if let Some(b) = bucket.take() {
                b.flush(&mut line);
            }
            if !line.is_empty() {
                lines.push(std::mem::take(&mut line));
            }
            continue;
        }
        let (fx, fy) = pl.value_to_pixel(t, v);
        let px = fx.round().clamp(-PIXEL_LIMIT, PIXEL_LIMIT) as i64;
        let py = fy.round().clamp(-PIXEL_LIMIT, PIXEL_LIMIT) as i64;
        match &mut bucket {
            Some(b) if b.col == px => {
                b.min = b.min.min(py);
                b.max = b.max.max(py);
                b.last = py;
            }
            _ => {
                if let Some(b) = bucket.take() {
                    b.flush(&mut line);
                }
                bucket = Some(Bucket {
                    col: px,
                    first: py,
                    min: py,
                    max: py,
                    last: py,
                });
            }
        }
    }
    if let Some(b) = bucket {
        b.flush(&mut line);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout_for(series: Series) -> PanelLayout {
        Figure::new("", 400, 200)
            .with_panel(Panel::new("p", "").with_series(series))
            .layout()
            .unwrap()
            .panels
            .remove(0)
    }

    #[test]
    fn decimation_keeps_spikes_and_bounds_points() {
        let n = 200_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 5e-4).collect();
        let mut v: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        v[123_457] = 10.0; // single-sample spike
        let s = Series::new("s", t, v, Style::default());
        let pl = layout_for(s.clone());
        let lines = pixel_polylines(&s, &pl);
        assert_eq!(lines.len(), 1);
        assert!(
            lines[0].len() <= 4 * pl.plot.width as usize,
            "{}",
            lines[0].len()
        );
        let top = lines[0].iter().map(|p| p.1).min().unwrap();
        assert_eq!(top, pl.y_to_pixel(10.0).round() as i64);
    }

    #[test]
    fn non_finite_samples_break_lines() {
        let t = vec![0.0, 1.0, 2.0, f64::NAN, 4.0, 5.0, 6.0, 7.0];
        let v = vec![0.0, 1.0, f64::INFINITY, 3.0, 4.0, f64::NAN, 6.0, 7.0];
        let s = Series::new("s", t, v, Style::default());
        let pl = layout_for(s.clone());
        let lines = pixel_polylines(&s, &pl);
        let lens: Vec<usize> = lines.iter().map(Vec::len).collect();
        assert_eq!(lens, vec![2, 1, 2]);
    }

    #[test]
    fn ranges() {
        assert_eq!(
            axis_range(0.0, 0.0, 0.05),
            AxisRange {
                min: -1.0,
                max: 1.0
            }
        );
        let r = axis_range(5.0, 5.0, 0.05);
        assert!((r.min - 4.5).abs() < 1e-12 && (r.max - 5.5).abs() < 1e-12);
        let r = axis_range(0.0, 10.0, 0.05);
        assert!((r.min + 0.5).abs() < 1e-12 && (r.max - 10.5).abs() < 1e-12);
        let r = axis_range(-1e308, 1e308, 0.05);
        assert!(r.min.is_finite() && r.max.is_finite());
        assert_eq!(extent([f64::NAN, 2.0, -1.0].into_iter()), Some((-1.0, 2.0)));
        assert_eq!(extent([f64::NAN].into_iter()), None);
    }

    #[test]
    fn text_scale_grows_with_size() {
        assert_eq!(text_scale(800, 600), 1);
        assert_eq!(text_scale(1200, 900), 2);
        assert_eq!(text_scale(1200, 300), 1);
        assert_eq!(text_scale(100_000, 100_000), 4);
    }
}
