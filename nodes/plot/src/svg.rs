//! The same figure as SVG: identical layout, ticks and decimated polylines as the PNG, with
//! vector lines and real text (monospace), for papers and web pages.

use std::fmt::Write as _;
use std::path::Path;

use crate::{
    font, pixel_polylines, ticks, Dash, Figure, Metrics, PlotError, Rgb, AXIS, GRID, TEXT,
    ZERO_GRID,
};

fn colour(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c.r, c.g, c.b)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl Figure {
    /// Renders the figure as an SVG document (UTF-8 text) of `width × height` user units.
    ///
    /// # Errors
    ///
    /// As [`Figure::layout`].
    pub fn to_svg(&self) -> Result<String, PlotError> {
        let layout = self.layout()?;
        let m = Metrics::new(layout.text_scale);
        let font_px = (font::GLYPH_H * m.s) as f64;
        let mut o = String::new();
        let _ = writeln!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="monospace" font-size="{font_px}">"#,
            w = self.width,
            h = self.height
        );
        let _ = writeln!(o, r#"<rect width="100%" height="100%" fill="white"/>"#);
        for (panel, pl) in self.panels.iter().zip(&layout.panels) {
            let r = pl.plot;
            let (x0, y0, x1, y1) = (r.x as f64, r.y as f64, r.right() as f64, r.bottom() as f64);
            let _ = writeln!(o, "<g>");
            for &t in &pl.x_ticks {
                let x = pl.x_to_pixel(t);
                let _ = writeln!(
                    o,
                    r#"<line x1="{x:.1}" y1="{y0}" x2="{x:.1}" y2="{y1}" stroke="{}"/>"#,
                    colour(GRID)
                );
            }
            let ystep = ticks::step_of(&pl.y_ticks, pl.y_range.span());
            for &v in &pl.y_ticks {
                let y = pl.y_to_pixel(v);
                let c = if v == 0.0 { ZERO_GRID } else { GRID };
                let _ = writeln!(
                    o,
                    r#"<line x1="{x0}" y1="{y:.1}" x2="{x1}" y2="{y:.1}" stroke="{}"/>"#,
                    colour(c)
                );
                let _ = writeln!(
                    o,
                    r#"<text x="{:.1}" y="{y:.1}" text-anchor="end" dominant-baseline="middle" fill="{}">{}</text>"#,
                    x0 - m.tick as f64 - 3.0,
                    colour(TEXT),
                    escape(&crate::format_tick(v, ystep))
                );
            }
            let _ = writeln!(
                o,
                r#"<clipPath id="c{id}"><rect x="{x0}" y="{y0}" width="{w}" height="{h}"/></clipPath>"#,
                id = r.y,
                w = r.width,
                h = r.height
            );
            for s in &panel.series {
                let dash = match s.style.dash {
                    Dash::Solid => String::new(),
                    Dash::Dashed => {
                        format!(r#" stroke-dasharray="{} {}""#, 7 * m.s + 2, 4 * m.s + 2)
                    }
                };
                for line in pixel_polylines(s, pl) {
                    let pts: Vec<String> = line.iter().map(|(x, y)| format!("{x},{y}")).collect();
                    let _ = writeln!(
                        o,
                        r#"<polyline clip-path="url(#c{id})" fill="none" stroke="{}" stroke-width="{}"{dash} points="{}"/>"#,
                        colour(s.style.colour),
                        m.thickness,
                        pts.join(" "),
                        id = r.y
                    );
                }
            }
            let _ = writeln!(
                o,
                r#"<rect x="{:.1}" y="{:.1}" width="{}" height="{}" fill="none" stroke="{}"/>"#,
                x0 - 0.5,
                y0 - 0.5,
                r.width + 1,
                r.height + 1,
                colour(AXIS)
            );
            let heading = match (panel.title.is_empty(), panel.unit.is_empty()) {
                (_, true) => panel.title.clone(),
                (true, false) => format!("[{}]", panel.unit),
                (false, false) => format!("{} [{}]", panel.title, panel.unit),
            };
            let ty = y0 - 4.0;
            let _ = writeln!(
                o,
                r#"<text x="{x0}" y="{ty}" fill="{}">{}</text>"#,
                colour(TEXT),
                escape(&heading)
            );
            // Legend, right-aligned: entries laid out from the right edge.
            let mut x = x1;
            for s in panel.series.iter().rev().filter(|s| !s.label.is_empty()) {
                let text_w = s.label.chars().count() as f64 * font_px * 0.6;
                let _ = writeln!(
                    o,
                    r#"<text x="{x:.1}" y="{ty}" text-anchor="end" fill="{}">{}</text>"#,
                    colour(TEXT),
                    escape(&s.label)
                );
                let lx = x - text_w - 4.0;
                let dash = match s.style.dash {
                    Dash::Solid => "",
                    Dash::Dashed => r#" stroke-dasharray="4 3""#,
                };
                let _ = writeln!(
                    o,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{lx:.1}" y2="{:.1}" stroke="{}" stroke-width="{}"{dash}/>"#,
                    lx - 8.0 * m.s as f64,
                    ty - font_px * 0.35,
                    ty - font_px * 0.35,
                    colour(s.style.colour),
                    m.thickness
                );
                x = lx - 8.0 * m.s as f64 - 2.0 * font_px;
            }
            let _ = writeln!(o, "</g>");
        }
        if let Some(pl) = layout.panels.last() {
            let step = ticks::step_of(&pl.x_ticks, pl.x_range.span());
            let y = pl.plot.bottom() as f64 + m.tick as f64 + font_px + 2.0;
            for &t in &pl.x_ticks {
                let _ = writeln!(
                    o,
                    r#"<text x="{:.1}" y="{y:.1}" text-anchor="middle" fill="{}">{}</text>"#,
                    pl.x_to_pixel(t),
                    colour(TEXT),
                    escape(&crate::format_tick(t, step))
                );
            }
            if !self.x_label.is_empty() {
                let _ = writeln!(
                    o,
                    r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" fill="{}">{}</text>"#,
                    pl.plot.x as f64 + pl.plot.width as f64 / 2.0,
                    y + font_px + 4.0,
                    colour(TEXT),
                    escape(&self.x_label)
                );
            }
        }
        if !self.title.is_empty() {
            let _ = writeln!(
                o,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="{:.0}" fill="{}">{}</text>"#,
                self.width as f64 / 2.0,
                (m.pad + font::GLYPH_H * m.title_s) as f64,
                (font::GLYPH_H * m.title_s) as f64,
                colour(TEXT),
                escape(&self.title)
            );
        }
        o.push_str("</svg>\n");
        Ok(o)
    }

    /// Renders the figure and writes it as an SVG file at `path`.
    ///
    /// # Errors
    ///
    /// As [`Figure::to_svg`], or [`PlotError::Io`] if the file cannot be written.
    pub fn save_svg(&self, path: &Path) -> Result<(), PlotError> {
        let text = self.to_svg()?;
        std::fs::write(path, text).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::{Figure, Panel};

    #[test]
    fn svg_has_one_polyline_per_series_and_escaped_text() {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
        let v: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        let fig = Figure::new("a < b & c", 800, 600)
            .with_panel(Panel::new("theta1", "deg").with_line("run", t.clone(), v.clone()))
            .with_panel(Panel::new("y", "m").with_line("plan", t, v));
        let svg = fig.to_svg().unwrap();
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(svg.contains("a &lt; b &amp; c"));
        assert!(svg.contains(">theta1 [deg]<"));
        // Decimated: at most 4 points per pixel column of the ~700 px wide plot area.
        let pts = svg
            .lines()
            .find(|l| l.starts_with("<polyline"))
            .unwrap()
            .matches(',')
            .count();
        assert!(pts <= 4 * 800 && pts > 100, "{pts}");
        assert!(Figure::new("", 0, 0).to_svg().is_err());
    }
}
