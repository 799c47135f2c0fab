//! Camera poses on a sphere around the origin, looking at it, as nerf_synthetic's: train and
//! val views spread over the upper hemisphere, test views on a circle at 30 degrees.

use crate::data::ray::Pose;

/// nerf_synthetic's camera distance from the origin.
pub const RADIUS: f32 = 4.031_129;
/// nerf_synthetic's horizontal field of view (radians).
pub const CAMERA_ANGLE_X: f32 = 0.691_150_4;

/// Camera-to-world matrix of an OpenGL camera at `eye` looking at the origin, z up.
pub fn look_at_origin(eye: [f32; 3]) -> Pose {
    let n = |v: [f32; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let f = n([-eye[0], -eye[1], -eye[2]]);
    let r = n(cross(f, [0.0, 0.0, 1.0]));
    let u = cross(r, f);
    [
        [r[0], u[0], -f[0], eye[0]],
        [r[1], u[1], -f[1], eye[1]],
        [r[2], u[2], -f[2], eye[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

fn at(elevation: f32, azimuth: f32) -> Pose {
    let (se, ce) = elevation.sin_cos();
    let (sa, ca) = azimuth.sin_cos();
    look_at_origin([RADIUS * ce * ca, RADIUS * ce * sa, RADIUS * se])
}

/// `n` views spread evenly over the upper hemisphere (a Fibonacci spiral, its azimuths
/// turned by `turn` radians): elevations from near the horizon to near the pole.
pub fn hemisphere(n: usize, turn: f32) -> Vec<Pose> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = (i as f32 + 0.5) / n as f32;
            at(z.asin(), turn + golden * i as f32)
        })
        .collect()
}

/// `n` views on a circle at 30 degrees of elevation, evenly spaced in azimuth.
pub fn circle(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|i| at(30f32.to_radians(), std::f32::consts::TAU * i as f32 / n as f32))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::ray::Camera;

    #[test]
    fn the_centre_ray_of_every_view_passes_through_the_origin() {
        let cam = Camera {
            width: 64,
            height: 64,
            focal: 32.0 / (0.5 * CAMERA_ANGLE_X).tan(),
        };
        for p in hemisphere(20, 0.3).iter().chain(&circle(8)) {
            let (o, d) = cam.ray(p, 32, 32);
            // The closest approach of o + t d to the origin is |o x d| / |d|.
            let c = [
                o[1] * d[2] - o[2] * d[1],
                o[2] * d[0] - o[0] * d[2],
                o[0] * d[1] - o[1] * d[0],
            ];
            let dist = (c.iter().map(|v| v * v).sum::<f32>() / d.iter().map(|v| v * v).sum::<f32>()).sqrt();
            assert!(dist < 1e-4, "{dist}");
            let r = (o.iter().map(|v| v * v).sum::<f32>()).sqrt();
            assert!((r - RADIUS).abs() < 1e-4 && o[2] > 0.0);
            // Rotation block is orthonormal.
            for a in 0..3 {
                for b in 0..3 {
                    let dotp: f32 = (0..3).map(|k| p[k][a] * p[k][b]).sum();
                    assert!((dotp - f32::from(a == b)).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn image_up_is_world_up() {
        // Row 0 (the top of the image) looks higher than the bottom row.
        let cam = Camera {
            width: 64,
            height: 64,
            focal: 50.0,
        };
        let p = circle(4)[1];
        assert!(cam.ray(&p, 32, 0).1[2] > cam.ray(&p, 32, 63).1[2]);
    }
}
