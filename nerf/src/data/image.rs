//! Images written as 8-bit PNGs, atomically: renders and scene splits.

use std::path::Path;

use crate::error::{NerfError, Result};

/// Writes an (H, W, 3) image in [0, 1] as an 8-bit PNG, atomically.
pub fn save_png(path: &Path, img: &[f32], w: usize, h: usize) -> Result<()> {
    write_png(path, img, w, h, 3)
}

/// Writes an (H, W, channels) image in [0, 1], 3 (RGB) or 4 (RGBA) channels, as an 8-bit PNG,
/// atomically.
pub(crate) fn write_png(path: &Path, img: &[f32], w: usize, h: usize, channels: usize) -> Result<()> {
    let bytes: Vec<u8> = img.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    let bad = || NerfError::Image {
        path: path.to_path_buf(),
        msg: format!("buffer of {} values is not {w}x{h}x{channels}", img.len()),
    };
    let mut png = Vec::new();
    let mut out = std::io::Cursor::new(&mut png);
    let encoded = match channels {
        3 => image::RgbImage::from_raw(w as u32, h as u32, bytes)
            .ok_or_else(bad)?
            .write_to(&mut out, image::ImageOutputFormat::Png),
        4 => image::RgbaImage::from_raw(w as u32, h as u32, bytes)
            .ok_or_else(bad)?
            .write_to(&mut out, image::ImageOutputFormat::Png),
        _ => return Err(bad()),
    };
    encoded.map_err(|e| NerfError::Image {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    crate::atomic::write_atomic(path, &png)
}
