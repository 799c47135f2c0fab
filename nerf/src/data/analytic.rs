//! Scenes whose images are known in closed form: an analytic ray tracer of spheres and boxes
//! with diffuse shading (the renderer's closed-form field is `render::density_ball`).
//!
//! These give the project scenes of known difficulty (a plain sphere, coloured boxes, a
//! checkered sphere) in the Blender layout, and give the renderer a ground truth. Pure
//! functions; writing the files is `dataset::write_split`'s job.

use crate::data::ray::{Camera, Pose};
use crate::error::{NerfError, Result};

/// An RGB colour in [0, 1].
pub type Rgb = [f32; 3];

/// How a surface is coloured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Texture {
    /// One colour.
    Plain(Rgb),
    /// A checker in longitude/latitude around the shape's centre: `u` squares around, `v`
    /// from pole to pole, alternating two colours.
    Checker { a: Rgb, b: Rgb, u: u32, v: u32 },
}

/// A solid shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Sphere {
        center: [f32; 3],
        radius: f32,
    },
    /// Axis-aligned box between two corners.
    Cuboid {
        min: [f32; 3],
        max: [f32; 3],
    },
}

/// A shape with its texture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Object {
    pub shape: Shape,
    pub texture: Texture,
}

/// Objects lit by one directional light plus ambient light (Lambertian, view-independent),
/// in front of a transparent background.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalyticScene {
    pub objects: Vec<Object>,
    /// Unit vector towards the light.
    pub light: [f32; 3],
    /// Fraction of the albedo lit by ambient light.
    pub ambient: f32,
}

/// The scenes `experiments scene NAME` writes.
pub const SCENE_NAMES: [&str; 3] = ["sphere", "boxes", "checker"];

pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

/// Depths t (along the unnormalised `d`) where the ray o + t d enters and leaves a sphere.
pub fn sphere_span(o: [f32; 3], d: [f32; 3], center: [f32; 3], radius: f32) -> Option<(f32, f32)> {
    let oc = sub(o, center);
    let (a, b, c) = (dot(d, d), dot(oc, d), dot(oc, oc) - radius * radius);
    let disc = b * b - a * c;
    (disc >= 0.0).then(|| {
        let s = disc.sqrt();
        ((-b - s) / a, (-b + s) / a)
    })
}

/// Depths t where the ray enters and leaves an axis-aligned box (slab method), with the
/// axis of the entry face.
fn box_span(o: [f32; 3], d: [f32; 3], min: [f32; 3], max: [f32; 3]) -> Option<(f32, f32, usize)> {
    let (mut t0, mut t1, mut axis) = (f32::NEG_INFINITY, f32::INFINITY, 0);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < min[k] || o[k] > max[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((min[k] - o[k]) / d[k], (max[k] - o[k]) / d[k]);
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        if near > t0 {
            (t0, axis) = (near, k);
        }
        t1 = t1.min(far);
    }
    (t0 <= t1).then_some((t0, t1, axis))
}

impl Object {
    /// The first hit in front of the origin: (t, outward unit normal).
    fn hit(&self, o: [f32; 3], d: [f32; 3]) -> Option<(f32, [f32; 3])> {
        match self.shape {
            Shape::Sphere { center, radius } => {
                let (t0, _) = sphere_span(o, d, center, radius)?;
                (t0 > 0.0).then(|| {
                    let p = [o[0] + t0 * d[0], o[1] + t0 * d[1], o[2] + t0 * d[2]];
                    (t0, normalize(sub(p, center)))
                })
            }
            Shape::Cuboid { min, max } => {
                let (t0, _, axis) = box_span(o, d, min, max)?;
                (t0 > 0.0).then(|| {
                    let mut n = [0.0; 3];
                    n[axis] = -d[axis].signum();
                    (t0, n)
                })
            }
        }
    }

    fn center(&self) -> [f32; 3] {
        match self.shape {
            Shape::Sphere { center, .. } => center,
            Shape::Cuboid { min, max } => [
                0.5 * (min[0] + max[0]),
                0.5 * (min[1] + max[1]),
                0.5 * (min[2] + max[2]),
            ],
        }
    }

    fn albedo(&self, p: [f32; 3]) -> Rgb {
        match self.texture {
            Texture::Plain(c) => c,
            Texture::Checker { a, b, u, v } => {
                let q = normalize(sub(p, self.center()));
                let lon = (q[1].atan2(q[0]) / std::f32::consts::PI + 1.0) * 0.5; // [0, 1]
                let lat = q[2].clamp(-1.0, 1.0).acos() / std::f32::consts::PI; // [0, 1]
                let (i, j) = ((lon * u as f32) as u32, (lat * v as f32) as u32);
                if (i + j) % 2 == 0 {
                    a
                } else {
                    b
                }
            }
        }
    }
}

impl AnalyticScene {
    /// A scene by name: `sphere` (one diffuse sphere), `boxes` (four coloured boxes),
    /// `checker` (a sphere with a 24 x 12 checker).
    ///
    /// # Errors
    /// An unknown name, listing the known ones.
    pub fn named(name: &str) -> Result<Self> {
        let objects = match name {
            "sphere" => vec![Object {
                shape: Shape::Sphere {
                    center: [0.0; 3],
                    radius: 1.0,
                },
                texture: Texture::Plain([0.85, 0.35, 0.2]),
            }],
            "boxes" => [
                ([-0.9, -0.9, -0.6], [-0.1, -0.1, 0.2], [0.85, 0.15, 0.15]),
                ([0.15, -0.8, -0.6], [0.85, -0.1, 0.7], [0.15, 0.7, 0.2]),
                ([-0.8, 0.2, -0.6], [-0.2, 0.8, 0.0], [0.2, 0.3, 0.9]),
                ([0.1, 0.1, -0.6], [0.9, 0.9, -0.1], [0.95, 0.8, 0.1]),
            ]
            .into_iter()
            .map(|(min, max, c)| Object {
                shape: Shape::Cuboid { min, max },
                texture: Texture::Plain(c),
            })
            .collect(),
            "checker" => vec![Object {
                shape: Shape::Sphere {
                    center: [0.0; 3],
                    radius: 1.0,
                },
                texture: Texture::Checker {
                    a: [0.9, 0.9, 0.85],
                    b: [0.1, 0.15, 0.5],
                    u: 24,
                    v: 12,
                },
            }],
            other => {
                return Err(NerfError::UnknownScene {
                    name: other.into(),
                    known: SCENE_NAMES.join(", "),
                })
            }
        };
        Ok(Self {
            objects,
            light: normalize([0.4, 0.3, 0.85]),
            ambient: 0.35,
        })
    }

    /// The colour and coverage of the ray o + t d: `Some(rgb)` of the nearest surface, lit,
    /// or `None` for the background.
    pub fn trace(&self, o: [f32; 3], d: [f32; 3]) -> Option<Rgb> {
        let (obj, t, n) = self
            .objects
            .iter()
            .filter_map(|ob| ob.hit(o, d).map(|(t, n)| (ob, t, n)))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
        let lit = self.ambient + (1.0 - self.ambient) * dot(n, self.light).max(0.0);
        let c = obj.albedo(p);
        Some([c[0] * lit, c[1] * lit, c[2] * lit])
    }

    /// An anti-aliased RGBA image seen by `cam` from `pose` (H*W*4, row-major), as Blender
    /// renders nerf_synthetic: each pixel averages `ss` x `ss` rays spread evenly over its
    /// footprint, the square of one pixel centred on the pixel's own ray (so a NeRF's one ray
    /// per pixel sees the footprint's mean). Alpha is the fraction of rays that hit an object
    /// and the colour is the mean of theirs (straight alpha: composited onto white it gives
    /// the mean of the rays' colours, white for the misses). `ss = 1` is [`Self::render_rgba`].
    pub fn render_image(&self, cam: &Camera, pose: &Pose, ss: usize) -> Vec<f32> {
        assert!(ss > 0, "at least one ray per pixel");
        let offsets: Vec<f32> = (0..ss).map(|a| (a as f32 + 0.5) / ss as f32 - 0.5).collect();
        let mut out = Vec::with_capacity(cam.width * cam.height * 4);
        for j in 0..cam.height {
            for i in 0..cam.width {
                let (mut sum, mut hits) = ([0.0f32; 3], 0usize);
                for &dy in &offsets {
                    for &dx in &offsets {
                        let (o, d) = cam.ray_at(pose, i as f32 + dx, j as f32 + dy);
                        if let Some(c) = self.trace(o, d) {
                            (0..3).for_each(|k| sum[k] += c[k]);
                            hits += 1;
                        }
                    }
                }
                if hits == 0 {
                    out.extend_from_slice(&[1.0, 1.0, 1.0, 0.0]);
                } else {
                    let h = hits as f32;
                    out.extend_from_slice(&[sum[0] / h, sum[1] / h, sum[2] / h, h / (ss * ss) as f32]);
                }
            }
        }
        out
    }

    /// An RGBA image of the rays (H*W rays in row-major order; origins and directions
    /// (H*W, 3) each): (H*W, 4), alpha 1 on objects and 0 on the background (white there).
    pub fn render_rgba(&self, origins: &[f32], dirs: &[f32]) -> Vec<f32> {
        origins
            .chunks_exact(3)
            .zip(dirs.chunks_exact(3))
            .flat_map(|(o, d)| match self.trace([o[0], o[1], o[2]], [d[0], d[1], d[2]]) {
                Some(c) => [c[0], c[1], c[2], 1.0],
                None => [1.0, 1.0, 1.0, 0.0],
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_through_the_centre_hits_the_sphere_at_distance_minus_radius() {
        // From (0, 0, 4) looking down -z at the unit sphere: entry at t = 3, exit at t = 5.
        let (t0, t1) = sphere_span([0.0, 0.0, 4.0], [0.0, 0.0, -1.0], [0.0; 3], 1.0).unwrap();
        assert!((t0 - 3.0).abs() < 1e-6 && (t1 - 5.0).abs() < 1e-6);
        // A ray passing at distance 1.01 from the centre misses.
        assert!(sphere_span([1.01, 0.0, 4.0], [0.0, 0.0, -1.0], [0.0; 3], 1.0).is_none());
    }

    #[test]
    fn box_face_normal_faces_the_ray() {
        let ob = Object {
            shape: Shape::Cuboid {
                min: [-1.0; 3],
                max: [1.0; 3],
            },
            texture: Texture::Plain([1.0; 3]),
        };
        let (t, n) = ob.hit([0.2, 0.3, 5.0], [0.0, 0.0, -2.0]).unwrap();
        // Enters the z = 1 face after 4 units, t = 4 / |d| = 2.
        assert!((t - 2.0).abs() < 1e-6, "t {t}");
        assert_eq!(n, [0.0, 0.0, 1.0]);
        assert!(ob.hit([3.0, 0.0, 5.0], [0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn lit_colour_is_albedo_times_lambert_plus_ambient() {
        let s = AnalyticScene::named("sphere").unwrap();
        // Looking straight at the point whose normal is the light direction gives the full
        // albedo; the point facing away gets the ambient fraction only.
        let l = s.light;
        let o = [4.0 * l[0], 4.0 * l[1], 4.0 * l[2]];
        let c = s.trace(o, [-l[0], -l[1], -l[2]]).unwrap();
        assert!((c[0] - 0.85).abs() < 1e-4, "{c:?}");
        let c = s.trace([-o[0], -o[1], -o[2]], l).unwrap();
        assert!((c[0] - 0.85 * 0.35).abs() < 1e-4, "{c:?}");
        assert!(s.trace([0.0, 0.0, 4.0], [0.0, 1.0, 0.0]).is_none());
    }

    #[test]
    fn one_ray_per_pixel_is_the_plain_render_and_more_smooth_the_edge() {
        let scene = AnalyticScene::named("sphere").unwrap();
        let cam = Camera {
            width: 24,
            height: 24,
            focal: 30.0,
        };
        let pose = crate::data::orbit::circle(4)[1];
        let (o, d) = cam.rays(&pose);
        assert_eq!(scene.render_image(&cam, &pose, 1), scene.render_rgba(&o, &d));
        let aa = scene.render_image(&cam, &pose, 4);
        let alphas: Vec<f32> = aa.chunks_exact(4).map(|p| p[3]).collect();
        let partial = alphas.iter().filter(|&&a| a > 0.0 && a < 1.0).count();
        assert!(partial > 10, "{partial} edge pixels are partly covered");
        // Straight alpha: a partly covered pixel keeps the object's (lit) colour, not white.
        for p in aa.chunks_exact(4).filter(|p| p[3] > 0.0) {
            assert!(p[0] < 0.999 || p[1] < 0.999 || p[2] < 0.999, "{p:?}");
        }
    }

    #[test]
    fn checker_alternates_around_the_equator() {
        let s = AnalyticScene::named("checker").unwrap();
        // 24 squares around: longitudes 15 degrees apart fall in squares of opposite parity.
        let at = |deg: f32| {
            let a = deg.to_radians();
            s.objects[0].albedo([a.cos(), a.sin(), 0.01])
        };
        assert_eq!(at(7.5), at(37.5));
    }

    #[test]
    fn unknown_scene_names_the_known_ones() {
        let e = AnalyticScene::named("teapot").unwrap_err().to_string();
        assert!(e.contains("teapot") && e.contains("sphere, boxes, checker"), "{e}");
    }
}
