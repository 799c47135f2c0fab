//! Scenes in the Blender / nerf_synthetic layout. The only module that reads scene files.
//!
//! `transforms_{split}.json` holds `camera_angle_x` and `frames[*]` with `file_path`
//! (relative, without `.png`) and a 4x4 `transform_matrix` (camera-to-world, OpenGL camera).
//! Images are RGBA PNGs, composited onto white: `rgb * a + (1 - a)`.

use std::path::{Path, PathBuf};

use crate::data::ray::{Camera, Pose};
use crate::error::{io_err, NerfError, Result};

/// One split of a scene, images composited onto white.
#[derive(Clone, Debug)]
/// Built only by [`Scene::new`] or [`Scene::load`] (`non_exhaustive`: no literal outside
/// this crate), so a scene always has at least one view, an image per pose of the camera's
/// size, and finite bounds.
#[non_exhaustive]
pub struct Scene {
    pub camera: Camera,
    pub poses: Vec<Pose>,
    /// One image per pose, each (H, W, 3) row-major in [0, 1].
    pub images: Vec<Vec<f32>>,
    /// Ray bounds (nerf_synthetic: 2 and 6).
    pub near: f32,
    pub far: f32,
}

#[derive(serde::Deserialize, serde::Serialize)]
struct Transforms {
    camera_angle_x: f32,
    frames: Vec<Frame>,
}

#[derive(serde::Deserialize, serde::Serialize)]
struct Frame {
    file_path: String,
    /// Rows of the camera-to-world matrix; read as nested lists so that a matrix of another
    /// shape is refused by [`check_cameras`] with its frame and shape named.
    transform_matrix: Vec<Vec<f32>>,
}

/// Writes split `split` of a scene in the Blender layout: `transforms_{split}.json` and one
/// RGBA PNG per view under `{split}/r_{i}.png`, each file atomically.
///
/// images: one (H, W, 4) image in [0, 1] per pose, row-major.
///
/// # Errors
/// An image of the wrong length, or a file that cannot be written.
pub fn write_split(
    dir: &Path,
    split: &str,
    camera_angle_x: f32,
    poses: &[Pose],
    images: &[Vec<f32>],
    (w, h): (usize, usize),
) -> Result<()> {
    let mut frames = Vec::with_capacity(poses.len());
    for (i, (pose, img)) in poses.iter().zip(images).enumerate() {
        let rel = format!("./{split}/r_{i}");
        let path = dir.join(format!("{split}/r_{i}.png"));
        crate::data::image::write_png(&path, img, w, h, 4)?;
        frames.push(Frame {
            file_path: rel,
            transform_matrix: pose.iter().map(|row| row.to_vec()).collect(),
        });
    }
    let json = serde_json::to_string_pretty(&Transforms { camera_angle_x, frames }).expect("serialises");
    crate::atomic::write_atomic(&dir.join(format!("transforms_{split}.json")), json.as_bytes())
}

impl Scene {
    /// A scene from its parts, checked.
    ///
    /// # Errors
    /// [`NerfError::Config`] naming the problem: no views, a pose count unlike the image
    /// count, an image not `width x height x 3` values or with a non-finite value, an empty
    /// or non-finite camera, or bounds that are not finite with 0 <= near < far.
    pub fn new(camera: Camera, poses: Vec<Pose>, images: Vec<Vec<f32>>, near: f32, far: f32) -> Result<Self> {
        let bad = |m: String| Err(NerfError::Config(format!("scene: {m}")));
        if images.is_empty() {
            return bad("no views".into());
        }
        if poses.len() != images.len() {
            return bad(format!("{} poses for {} images", poses.len(), images.len()));
        }
        if camera.width == 0 || camera.height == 0 || !(camera.focal.is_finite() && camera.focal > 0.0) {
            return bad(format!(
                "camera {}x{} with focal {} (want a positive size and focal)",
                camera.width, camera.height, camera.focal
            ));
        }
        let want = camera.width * camera.height * 3;
        if let Some((i, img)) = images.iter().enumerate().find(|(_, im)| im.len() != want) {
            return bad(format!(
                "image {i} has {} values, the {}x{} camera needs {want}",
                img.len(),
                camera.width,
                camera.height
            ));
        }
        if let Some(i) = images.iter().position(|im| im.iter().any(|v| !v.is_finite())) {
            return bad(format!("image {i} has a non-finite value"));
        }
        if poses.iter().flatten().flatten().any(|v| !v.is_finite()) {
            return bad("a pose has a non-finite value".into());
        }
        if !(near.is_finite() && far.is_finite() && 0.0 <= near && near < far) {
            return bad(format!("bounds near {near}, far {far} (want finite, 0 <= near < far)"));
        }
        Ok(Self {
            camera,
            poses,
            images,
            near,
            far,
        })
    }

    /// Loads split `split` of the scene in `dir`, shrinking images by an integer `downscale`
    /// (box filter; 1 keeps them).
    ///
    /// # Errors
    /// A missing folder, split or image, malformed JSON, an impossible camera (see
    /// [`NerfError::Camera`]), an undecodable image, or an image whose size differs from the
    /// split's first: each a [`NerfError`] naming the file.
    pub fn load(dir: &Path, split: &str, downscale: usize) -> Result<Self> {
        if !dir.is_dir() {
            return Err(NerfError::MissingFolder(dir.to_path_buf()));
        }
        let json_path = dir.join(format!("transforms_{split}.json"));
        if !json_path.is_file() {
            return Err(NerfError::MissingSplit {
                split: split.into(),
                path: json_path,
            });
        }
        let text = std::fs::read_to_string(&json_path).map_err(io_err(&json_path))?;
        let tf: Transforms = serde_json::from_str(&text).map_err(|e| NerfError::Json {
            path: json_path.clone(),
            msg: e.to_string(),
        })?;
        if tf.frames.is_empty() {
            return Err(NerfError::EmptySplit(json_path));
        }
        let poses = check_cameras(&tf).map_err(|msg| NerfError::Camera {
            path: json_path.clone(),
            msg,
        })?;
        let mut images = Vec::with_capacity(tf.frames.len());
        let mut size: Option<(u32, u32)> = None;
        for f in &tf.frames {
            let path = image_path(dir, &f.file_path);
            let (w, h, rgb) = load_rgba_on_white(&path)?;
            if downscale.max(1) > w.min(h) as usize {
                return Err(NerfError::Config(format!(
                    "downscale {downscale} is larger than the {w}x{h} image {}",
                    path.display()
                )));
            }
            match size {
                None => size = Some((w, h)),
                Some((sw, sh)) if (sw, sh) != (w, h) => {
                    return Err(NerfError::ImageSize {
                        path,
                        got_w: w,
                        got_h: h,
                        want_w: sw,
                        want_h: sh,
                    })
                }
                _ => {}
            }
            images.push(box_downscale(&rgb, w as usize, h as usize, downscale.max(1)));
        }
        let (w, h) = size.expect("at least one frame");
        let ds = downscale.max(1);
        let (w, h) = (w as usize / ds, h as usize / ds);
        let focal = 0.5 * w as f32 / (0.5 * tf.camera_angle_x).tan();
        Self::new(
            Camera {
                width: w,
                height: h,
                focal,
            },
            poses,
            images,
            2.0,
            6.0,
        )
    }

    /// Number of views.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when the split has no views.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.camera.width * self.camera.height
    }
}

/// The frames' poses, once the cameras are possible: `camera_angle_x` a finite angle in
/// (0, pi) radians (a pinhole's horizontal field of view; its focal length is
/// `0.5 w / tan(angle / 2)`), and each `transform_matrix` 4 x 4 with finite entries.
/// serde_json reads a number beyond f32's range (such as 1e39) as an infinity, so the
/// finiteness checks are not redundant with JSON having no NaN.
fn check_cameras(tf: &Transforms) -> std::result::Result<Vec<Pose>, String> {
    let angle = tf.camera_angle_x;
    if !(angle.is_finite() && angle > 0.0 && angle < std::f32::consts::PI) {
        return Err(format!(
            "camera_angle_x is {angle}, expected a field of view in (0, pi) radians"
        ));
    }
    tf.frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let m = &f.transform_matrix;
            let frame = format!("frame {i} ('{}')", f.file_path);
            if m.len() != 4 || m.iter().any(|row| row.len() != 4) {
                let rows: Vec<usize> = m.iter().map(Vec::len).collect();
                return Err(format!(
                    "{frame}: transform_matrix has rows of lengths {rows:?}, expected 4 x 4"
                ));
            }
            let mut pose = [[0.0f32; 4]; 4];
            for (r, row) in m.iter().enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    if !v.is_finite() {
                        return Err(format!(
                            "{frame}: transform_matrix[{r}][{c}] is {v}, expected a finite number"
                        ));
                    }
                    pose[r][c] = v;
                }
            }
            Ok(pose)
        })
        .collect()
}

fn image_path(dir: &Path, file_path: &str) -> PathBuf {
    let rel = file_path.trim_start_matches("./");
    let p = dir.join(rel);
    if p.extension().is_some_and(|e| e == "png") {
        p
    } else {
        dir.join(format!("{rel}.png"))
    }
}

fn load_rgba_on_white(path: &Path) -> Result<(u32, u32, Vec<f32>)> {
    if !path.is_file() {
        return Err(NerfError::MissingImage(path.to_path_buf()));
    }
    let img = image::open(path).map_err(|e| NerfError::Image {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    let rgba = img.to_rgba8();
    let (w, h) = rgba.dimensions();
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for px in rgba.pixels() {
        let a = px[3] as f32 / 255.0;
        for c in 0..3 {
            out.push(px[c] as f32 / 255.0 * a + (1.0 - a));
        }
    }
    Ok((w, h, out))
}

/// Box-filters an (h, w, 3) image by an integer factor. Returns (h/f, w/f, 3).
pub fn box_downscale(img: &[f32], w: usize, h: usize, f: usize) -> Vec<f32> {
    if f == 1 {
        return img.to_vec();
    }
    let (ow, oh) = (w / f, h / f);
    let mut out = vec![0.0; ow * oh * 3];
    let norm = 1.0 / (f * f) as f32;
    for y in 0..oh {
        for x in 0..ow {
            for c in 0..3 {
                let mut s = 0.0;
                for dy in 0..f {
                    for dx in 0..f {
                        s += img[((y * f + dy) * w + x * f + dx) * 3 + c];
                    }
                }
                out[(y * ow + x) * 3 + c] = s * norm;
            }
        }
    }
    out
}
