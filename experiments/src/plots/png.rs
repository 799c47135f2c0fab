//! A chart rasterised to PNG with the `image` crate: the layout of the SVG, text in the
//! built-in 5x7 font (the y label runs horizontally above the plot area).

use std::io::Cursor;

use image::{ImageOutputFormat, Rgb as Px, RgbImage};

use super::font::{glyph, text_width, GLYPH_H, GLYPH_W};
use super::{Chart, Frame, Marker, PlotError, Rgb};

const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [0, 0, 0];
const GRID: Rgb = [221, 221, 221];

/// The chart as PNG bytes, `width` x `height` px, white background.
///
/// # Errors
/// [`PlotError::TooSmall`] if the canvas leaves no plot area (under about 200 x 100 px);
/// [`PlotError::Encode`] if the encoder fails.
pub fn to_png(chart: &Chart, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let f = Frame::new(chart, width, height).ok_or_else(|| PlotError::TooSmall {
        width,
        height,
        title: chart.title.clone(),
    })?;
    let mut c = Canvas(RgbImage::from_pixel(width, height, Px(WHITE)));
    let title_scale = if height >= 300 { 2 } else { 1 };
    let tw = text_width(&chart.title, title_scale) as f64;
    c.text((f.width - tw) / 2.0, 8.0, &chart.title, title_scale, BLACK);
    c.text(f.left, f.top - 14.0, &chart.y_label, 1, BLACK);
    let xl = text_width(&chart.x_label, 1) as f64;
    c.text((f.left + f.right - xl) / 2.0, f.height - 14.0, &chart.x_label, 1, BLACK);
    for &t in &f.x.ticks {
        let Some((x, _)) = f.to_px(t, f.y.lo) else {
            continue;
        };
        c.line((x, f.top), (x, f.bottom), 1.0, false, GRID);
        c.line((x, f.bottom), (x, f.bottom + 4.0), 1.0, false, BLACK);
        let label = f.x.label(t);
        c.text(x - text_width(&label, 1) as f64 / 2.0, f.bottom + 8.0, &label, 1, BLACK);
    }
    for &t in &f.y.ticks {
        let Some((_, y)) = f.to_px(f.x.lo, t) else {
            continue;
        };
        c.line((f.left, y), (f.right, y), 1.0, false, GRID);
        c.line((f.left - 4.0, y), (f.left, y), 1.0, false, BLACK);
        let label = f.y.label(t);
        c.text(f.left - 8.0 - text_width(&label, 1) as f64, y - 3.0, &label, 1, BLACK);
    }
    for (a, b) in [
        ((f.left, f.top), (f.right, f.top)),
        ((f.right, f.top), (f.right, f.bottom)),
        ((f.right, f.bottom), (f.left, f.bottom)),
        ((f.left, f.bottom), (f.left, f.top)),
    ] {
        c.line(a, b, 1.0, false, BLACK);
    }
    for (i, s) in chart.series.iter().enumerate() {
        let col = chart.color(i);
        let px: Vec<(f64, f64)> = s.points.iter().filter_map(|&(x, y)| f.to_px(x, y)).collect();
        if s.style.line {
            for w in px.windows(2) {
                c.line(w[0], w[1], 2.0, s.style.dashed, col);
            }
        }
        for &p in &px {
            c.marker(s.style.marker, p, col);
        }
        let (lx, ly) = (f.legend_x(), f.legend_y(i) - 4.0);
        if s.style.line {
            c.line((lx, ly), (lx + 24.0, ly), 2.0, s.style.dashed, col);
        }
        c.marker(s.style.marker, (lx + 12.0, ly), col);
        c.text(lx + 32.0, ly - 3.0, &s.name, 1, BLACK);
    }
    for &(x, y) in &chart.marked {
        if let Some(p) = f.to_px(x, y) {
            c.ring(p, 7.0, BLACK);
        }
    }
    if !chart.marked.is_empty() {
        let (lx, ly) = (f.legend_x(), f.legend_y(chart.series.len()) - 4.0);
        c.ring((lx + 12.0, ly), 7.0, BLACK);
        c.text(lx + 32.0, ly - 3.0, &chart.marked_name, 1, BLACK);
    }
    let mut bytes = Vec::new();
    c.0.write_to(&mut Cursor::new(&mut bytes), ImageOutputFormat::Png)
        .map_err(|source| PlotError::Encode {
            title: chart.title.clone(),
            source,
        })?;
    Ok(bytes)
}

/// An image with clipped drawing primitives.
struct Canvas(RgbImage);

impl Canvas {
    fn put(&mut self, x: i64, y: i64, col: Rgb) {
        if x >= 0 && y >= 0 && (x as u32) < self.0.width() && (y as u32) < self.0.height() {
            self.0.put_pixel(x as u32, y as u32, Px(col));
        }
    }

    /// Fills the disc of radius `r` around `p`.
    fn disc(&mut self, p: (f64, f64), r: f64, col: Rgb) {
        let ri = r.ceil() as i64;
        let (cx, cy) = (p.0.round() as i64, p.1.round() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 <= r * r {
                    self.put(cx + dx, cy + dy, col);
                }
            }
        }
    }

    /// A one-pixel circle of radius `r` around `p`.
    fn ring(&mut self, p: (f64, f64), r: f64, col: Rgb) {
        let n = (r * 8.0).ceil() as usize;
        for k in 0..n {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            self.put(
                (p.0 + r * a.cos()).round() as i64,
                (p.1 + r * a.sin()).round() as i64,
                col,
            );
        }
    }

    /// A segment `width` px thick; dashed: 6 px on, 4 px off.
    fn line(&mut self, a: (f64, f64), b: (f64, f64), width: f64, dashed: bool, col: Rgb) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let n = (len.ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            if dashed && (t * len) % 10.0 >= 6.0 {
                continue;
            }
            let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            if width <= 1.0 {
                self.put(p.0.round() as i64, p.1.round() as i64, col);
            } else {
                self.disc(p, width / 2.0, col);
            }
        }
    }

    fn marker(&mut self, m: Marker, p: (f64, f64), col: Rgb) {
        let (cx, cy) = (p.0.round() as i64, p.1.round() as i64);
        match m {
            Marker::None => {}
            Marker::Circle => self.disc(p, 3.5, col),
            Marker::Square | Marker::Diamond => {
                for dy in -4i64..=4 {
                    for dx in -4i64..=4 {
                        let inside = if m == Marker::Square {
                            dx.abs() <= 3 && dy.abs() <= 3
                        } else {
                            dx.abs() + dy.abs() <= 4
                        };
                        if inside {
                            self.put(cx + dx, cy + dy, col);
                        }
                    }
                }
            }
        }
    }

    /// `text` with its top-left corner at (x, y).
    fn text(&mut self, x: f64, y: f64, text: &str, scale: u32, col: Rgb) {
        let (x0, y0, s) = (x.round() as i64, y.round() as i64, scale as i64);
        for (i, ch) in text.chars().enumerate() {
            let rows = glyph(ch);
            let gx = x0 + i as i64 * super::font::ADVANCE as i64 * s;
            for (r, bits) in rows.iter().enumerate().take(GLYPH_H as usize) {
                for c in 0..GLYPH_W as i64 {
                    if bits >> (GLYPH_W as i64 - 1 - c) & 1 == 1 {
                        for sy in 0..s {
                            for sx in 0..s {
                                self.put(gx + c * s + sx, y0 + r as i64 * s + sy, col);
                            }
                        }
                    }
                }
            }
        }
    }
}
