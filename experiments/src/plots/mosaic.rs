//! A labelled grid of images, the layout of the paper's Figs. 7-9: one row per cell, one
//! column per checkpoint, a caption under each image (its PSNR), and the ground-truth view
//! in a column of its own.

use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::font;
use super::PlotError;

/// One image of the grid with the line under it.
#[derive(Clone, Debug)]
pub struct Tile {
    pub image: RgbImage,
    pub caption: String,
}

/// A figure of images: `rows[r].1[c]` sits under `columns[c]`; `None` leaves a gap.
#[derive(Clone, Debug, Default)]
pub struct Mosaic {
    pub title: String,
    pub columns: Vec<String>,
    pub rows: Vec<(String, Vec<Option<Tile>>)>,
    /// The ground truth, drawn once in a last column headed "ground truth".
    pub reference: Option<Tile>,
}

const TITLE_H: u32 = 40;
const HEAD_H: u32 = 24;
const CAPTION_H: u32 = 22;
const GAP: u32 = 8;
/// Images are enlarged by a whole factor (nearest neighbour, pixels stay visible) to at least this.
const MIN_TILE: u32 = 192;

impl Mosaic {
    /// Whether any row has an image (the reference alone makes no figure).
    pub fn has_cells(&self) -> bool {
        self.rows.iter().any(|(_, r)| r.iter().any(Option::is_some))
    }

    fn tiles(&self) -> impl Iterator<Item = &Tile> {
        self.rows
            .iter()
            .flat_map(|(_, r)| r.iter().flatten())
            .chain(self.reference.iter())
    }
}

/// The mosaic as PNG bytes: white background, every image scaled to one tile size.
///
/// # Errors
/// [`PlotError::Draw`] if text cannot be drawn, [`PlotError::Encode`] if encoding fails.
pub fn to_png(m: &Mosaic) -> Result<Vec<u8>, PlotError> {
    let (iw, ih) = m
        .tiles()
        .map(|t| t.image.dimensions())
        .fold((1, 1), |(a, b), (w, h)| (a.max(w), b.max(h)));
    let k = MIN_TILE.div_ceil(iw.max(ih)).max(1);
    let (tw, th) = (iw * k, ih * k);
    let label_w = 10 + 8 * m.rows.iter().map(|(l, _)| l.chars().count() as u32).max().unwrap_or(0);
    let ncols = m.columns.len() as u32 + u32::from(m.reference.is_some());
    let nrows = (m.rows.len() as u32).max(1);
    let width = label_w + ncols.max(1) * (tw + GAP) + GAP;
    let height = TITLE_H + HEAD_H + nrows * (th + CAPTION_H + GAP) + GAP;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let col_x = |c: u32| label_w + GAP + c * (tw + GAP);
    let row_y = |r: u32| TITLE_H + HEAD_H + r * (th + CAPTION_H + GAP);
    let mut frames: Vec<[(i32, i32); 2]> = Vec::new();
    let mut put = |t: &Tile, c: u32, r: u32| {
        let big = imageops::resize(&t.image, tw, th, FilterType::Nearest);
        let (x, y) = (col_x(c), row_y(r));
        imageops::replace(&mut img, &big, x as i64, y as i64);
        // A frame one pixel outside the tile, so an all-white render still shows as a tile.
        frames.push([(x as i32 - 1, y as i32 - 1), ((x + tw) as i32, (y + th) as i32)]);
    };
    for (r, (_, tiles)) in m.rows.iter().enumerate() {
        for (c, t) in tiles.iter().enumerate() {
            if let Some(t) = t {
                put(t, c as u32, r as u32);
            }
        }
    }
    if let Some(t) = &m.reference {
        put(t, m.columns.len() as u32, 0);
    }
    font::register();
    let fail = |e: String| PlotError::Draw {
        title: m.title.clone(),
        message: e,
    };
    {
        let root = BitMapBackend::with_buffer(&mut img, (width, height)).into_drawing_area();
        let center = Pos::new(HPos::Center, VPos::Center);
        let mut texts: Vec<(String, (i32, i32), TextStyle)> = Vec::new();
        texts.push((
            m.title.clone(),
            ((width / 2) as i32, (TITLE_H / 2) as i32),
            font::text(19.0, center),
        ));
        let mut heads: Vec<&str> = m.columns.iter().map(String::as_str).collect();
        if m.reference.is_some() {
            heads.push("ground truth");
        }
        for (c, h) in heads.iter().enumerate() {
            let x = col_x(c as u32) + tw / 2;
            texts.push((
                h.to_string(),
                (x as i32, (TITLE_H + HEAD_H / 2) as i32),
                font::text(16.0, center),
            ));
        }
        let left = Pos::new(HPos::Left, VPos::Center);
        for (r, (label, tiles)) in m.rows.iter().enumerate() {
            let y = row_y(r as u32);
            texts.push((label.clone(), (6, (y + th / 2) as i32), font::text(16.0, left)));
            for (c, t) in tiles.iter().enumerate() {
                if let Some(t) = t {
                    let pos = ((col_x(c as u32) + tw / 2) as i32, (y + th + CAPTION_H / 2) as i32);
                    texts.push((t.caption.clone(), pos, font::text(15.0, center)));
                }
            }
        }
        if let Some(t) = &m.reference {
            let pos = (
                (col_x(m.columns.len() as u32) + tw / 2) as i32,
                (row_y(0) + th + CAPTION_H / 2) as i32,
            );
            texts.push((t.caption.clone(), pos, font::text(15.0, center)));
        }
        for f in frames {
            root.draw(&Rectangle::new(f, RGBColor(190, 190, 190).stroke_width(1)))
                .map_err(|e| fail(e.to_string()))?;
        }
        for (text, pos, style) in texts {
            root.draw(&Text::new(text, pos, style))
                .map_err(|e| fail(e.to_string()))?;
        }
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    super::encode_png(&img).map_err(|source| PlotError::Encode {
        title: m.title.clone(),
        source,
    })
}
