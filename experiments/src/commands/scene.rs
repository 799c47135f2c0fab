//! `experiments scene`: writes an analytic scene (see `nerf::data::analytic`) in the Blender layout,
//! with nerf_synthetic's camera distance and field of view.

use std::path::Path;

use anyhow::{bail, Result};
use nerf::data::analytic::{AnalyticScene, SCENE_NAMES};
use nerf::data::orbit::{circle, hemisphere, CAMERA_ANGLE_X};
use nerf::Camera;

/// Views per split: train and val over the upper hemisphere, test on a circle at 30 degrees.
pub const VIEWS: [(&str, usize); 3] = [("train", 100), ("val", 10), ("test", 20)];

/// Rays per pixel along each axis: the images are anti-aliased as nerf_synthetic's are.
/// With one ray per pixel a silhouette is a hard staircase that a NeRF (one ray per pixel,
/// but a smooth field) fits only slowly: 89-96% of a trained sphere's squared error lay
/// within 2 pixels of its edge (docs/results-capacity-2026-12-15b/).
pub const SUPERSAMPLE: usize = 4;

/// The sizes `scene all` writes.
pub const SIZES: [usize; 2] = [64, 100];

/// Writes scene `name` at `size` x `size` pixels into `out`.
///
/// # Errors
/// An unknown name, a size outside 8..=800, or a file that cannot be written.
pub fn generate(name: &str, size: usize, out: &Path) -> Result<()> {
    if !(8..=800).contains(&size) {
        bail!("--size must be between 8 and 800 pixels (got {size})");
    }
    let scene = AnalyticScene::named(name)?;
    let cam = Camera {
        width: size,
        height: size,
        focal: 0.5 * size as f32 / (0.5 * CAMERA_ANGLE_X).tan(),
    };
    for (split, n) in VIEWS {
        let poses = match split {
            "train" => hemisphere(n, 0.0),
            "val" => hemisphere(n, 1.0),
            _ => circle(n),
        };
        let images: Vec<Vec<f32>> = poses.iter().map(|p| scene.render_image(&cam, p, SUPERSAMPLE)).collect();
        nerf::data::scene::write_split(out, split, CAMERA_ANGLE_X, &poses, &images, (size, size))?;
    }
    Ok(())
}

/// `scene NAME --size S --out DIR`, or `scene all --out DIR`: every scene at every size of
/// [`SIZES`], each in `DIR/{name}_{size}`.
pub fn scene_cmd(name: &str, size: usize, out: &Path) -> Result<()> {
    if name == "all" {
        for n in SCENE_NAMES {
            for s in SIZES {
                let dir = out.join(format!("{n}_{s}"));
                generate(n, s, &dir)?;
                println!("wrote {}", dir.display());
            }
        }
        return Ok(());
    }
    generate(name, size, out)?;
    println!("wrote {}", out.display());
    Ok(())
}
