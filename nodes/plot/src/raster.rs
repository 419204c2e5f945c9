//! RGB8 raster, clipped Bresenham lines with thickness and dashes, bitmap text.

use crate::font;
use crate::{PlotError, Rgb};

/// A rendered RGB8 image: `width × height` pixels, row-major, 3 bytes per pixel, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl Image {
    /// A `width × height` image filled with `fill`.
    pub fn new(width: u32, height: u32, fill: Rgb) -> Self {
        let n = width as usize * height as usize;
        let mut data = Vec::with_capacity(n * 3);
        for _ in 0..n {
            data.extend_from_slice(&[fill.r, fill.g, fill.b]);
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The colour at column `x`, row `y` (0, 0 = top left), or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some(Rgb::new(self.data[i], self.data[i + 1], self.data[i + 2]))
    }

    /// The raw RGB8 bytes (row-major, `3 × width × height` long).
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }

    /// Consumes the image, returning the raw RGB8 bytes.
    pub fn into_raw(self) -> Vec<u8> {
        self.data
    }

    /// Encodes the image as an 8-bit RGB PNG.
    pub fn to_png(&self) -> Result<Vec<u8>, PlotError> {
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&self.data)?;
        writer.finish()?;
        Ok(out)
    }

    /// Sets one pixel; coordinates outside the image are ignored.
    pub(crate) fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&[c.r, c.g, c.b]);
    }

    /// Sets one pixel if it lies inside `clip`.
    pub(crate) fn put_clipped(&mut self, x: i64, y: i64, c: Rgb, clip: Clip) {
        if clip.contains(x, y) {
            self.put(x, y, c);
        }
    }

    /// Fills the inclusive rectangle `x0..=x1 × y0..=y1` (clipped to the image).
    pub(crate) fn fill(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        let xa = x0.max(0);
        let xb = x1.min(i64::from(self.width) - 1);
        let ya = y0.max(0);
        let yb = y1.min(i64::from(self.height) - 1);
        for y in ya..=yb {
            for x in xa..=xb {
                self.put(x, y, c);
            }
        }
    }

    /// Draws `text` with its top-left corner at (`x`, `y`), each font pixel `scale × scale`.
    pub(crate) fn text(&mut self, x: i64, y: i64, text: &str, scale: u32, c: Rgb) {
        let s = i64::from(scale.max(1));
        let mut cx = x;
        for ch in text.chars() {
            let g = font::glyph(ch);
            for row in 0..font::GLYPH_H {
                for col in 0..font::GLYPH_W {
                    if font::ink(g, col, row) {
                        let px = cx + i64::from(col) * s;
                        let py = y + i64::from(row) * s;
                        self.fill(px, py, px + s - 1, py + s - 1, c);
                    }
                }
            }
            cx += i64::from(font::ADVANCE) * s;
        }
    }
}

/// An inclusive pixel rectangle that drawing is restricted to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Clip {
    pub x0: i64,
    pub y0: i64,
    pub x1: i64,
    pub y1: i64,
}

impl Clip {
    fn contains(self, x: i64, y: i64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
}

/// A line pen: colour, thickness in pixels and an optional `(on, off)` dash pattern.
///
/// The dash phase is carried across the segments of one polyline.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pen {
    pub colour: Rgb,
    pub thickness: u32,
    pub dash: Option<(u32, u32)>,
    phase: u64,
}

impl Pen {
    pub(crate) fn new(colour: Rgb, thickness: u32, dash: Option<(u32, u32)>) -> Self {
        Self {
            colour,
            thickness: thickness.max(1),
            dash,
            phase: 0,
        }
    }

    /// Draws a connected polyline through `points` (a single point draws a dot).
    pub(crate) fn polyline(&mut self, img: &mut Image, clip: Clip, points: &[(i64, i64)]) {
        self.phase = 0;
        match points {
            [] => {}
            [p] => self.segment(img, clip, *p, *p, false),
            _ => {
                for (i, w) in points.windows(2).enumerate() {
                    self.segment(img, clip, w[0], w[1], i > 0);
                }
            }
        }
    }

    /// Bresenham from `a` to `b`, thickened across the minor axis; `skip_first` omits `a`
    /// (already drawn as the end of the previous segment).
    pub(crate) fn segment(
        &mut self,
        img: &mut Image,
        clip: Clip,
        a: (i64, i64),
        b: (i64, i64),
        skip_first: bool,
    ) {
        let (mut x, mut y) = a;
        let (x1, y1) = b;
        let dx = (x1 - x).abs();
        let dy = -(y1 - y).abs();
        let sx = if x < x1 { 1 } else { -1 };
        let sy = if y < y1 { 1 } else { -1 };
        let steep = -dy > dx;
        let mut err = dx + dy;
        let mut first = true;
        loop {
            if !(first && skip_first) {
                self.dot(img, clip, x, y, steep);
            }
            first = false;
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    fn dot(&mut self, img: &mut Image, clip: Clip, x: i64, y: i64, steep: bool) {
        let on = match self.dash {
            None => true,
            Some((on, off)) => self.phase % u64::from((on + off).max(1)) < u64::from(on),
        };
        self.phase += 1;
        if !on {
            return;
        }
        let t = i64::from(self.thickness);
        let lo = -((t - 1) / 2);
        for k in lo..lo + t {
            if steep {
                img.put_clipped(x + k, y, self.colour, clip);
            } else {
                img.put_clipped(x, y + k, self.colour, clip);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: Clip = Clip {
        x0: 0,
        y0: 0,
        x1: 99,
        y1: 99,
    };
    const RED: Rgb = Rgb::new(255, 0, 0);

    #[test]
    fn horizontal_line_is_two_pixels_thick_below() {
        let mut img = Image::new(20, 20, Rgb::WHITE);
        Pen::new(RED, 2, None).polyline(&mut img, ALL, &[(2, 5), (15, 5)]);
        for x in 2..=15 {
            assert_eq!(img.pixel(x, 5), Some(RED));
            assert_eq!(img.pixel(x, 6), Some(RED));
            assert_eq!(img.pixel(x, 4), Some(Rgb::WHITE));
        }
        assert_eq!(img.pixel(16, 5), Some(Rgb::WHITE));
    }

    #[test]
    fn clipping_and_out_of_image_writes_are_ignored() {
        let mut img = Image::new(10, 10, Rgb::WHITE);
        let clip = Clip {
            x0: 2,
            y0: 2,
            x1: 7,
            y1: 7,
        };
        Pen::new(RED, 3, None).polyline(&mut img, clip, &[(-50, -50), (60, 60)]);
        assert_eq!(img.pixel(1, 1), Some(Rgb::WHITE));
        assert_eq!(img.pixel(4, 4), Some(RED));
        img.text(-3, 8, "Hello", 2, RED);
        img.fill(-5, -5, 100, 0, RED);
        assert_eq!(img.pixel(9, 0), Some(RED));
    }

    #[test]
    fn dashes_leave_gaps() {
        let mut img = Image::new(40, 4, Rgb::WHITE);
        Pen::new(RED, 1, Some((4, 3))).polyline(&mut img, ALL, &[(0, 1), (39, 1)]);
        let inked: Vec<bool> = (0..40).map(|x| img.pixel(x, 1) == Some(RED)).collect();
        assert!(inked[0..4].iter().all(|&b| b));
        assert!(inked[4..7].iter().all(|&b| !b));
        assert!(inked[7]);
    }

    #[test]
    fn png_round_trip() {
        let mut img = Image::new(3, 2, Rgb::WHITE);
        img.put(1, 1, RED);
        let bytes = img.to_png().unwrap();
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (3, 2));
        assert_eq!(&buf[..info.buffer_size()], img.as_raw());
    }
}
