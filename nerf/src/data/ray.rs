//! Camera rays from camera-to-world matrices.
//!
//! Pixel convention (nerf-pytorch's `get_rays`): pixel (i, j) with column i in [0, W) and row
//! j in [0, H) shoots a ray through the pixel's **corner** at (i, j), not its centre, with
//! camera-space direction `((i - W/2) / f, -(j - H/2) / f, -1)` (OpenGL camera: x right,
//! y up, looking down -z). The direction is rotated into world space by the matrix's 3x3
//! block and is **not** normalised (so a depth t along it is a camera-space z distance);
//! the origin is the matrix's translation column.

/// A camera-to-world matrix, row-major 4x4 (as in `transforms_*.json`).
pub type Pose = [[f32; 4]; 4];

/// A pinhole camera of an image of `width` x `height` pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    /// Focal length in pixels: 0.5 * W / tan(0.5 * camera_angle_x).
    pub focal: f32,
}

impl Camera {
    /// Origin and (unnormalised) direction of the ray through pixel (i = column, j = row).
    pub fn ray(&self, pose: &Pose, i: usize, j: usize) -> ([f32; 3], [f32; 3]) {
        self.ray_at(pose, i as f32, j as f32)
    }

    /// The ray through image point (x, y) in pixel units: pixel (i, j)'s ray is `(i, j)`, and
    /// points within half a pixel of it lie in that pixel's footprint (supersampling).
    pub fn ray_at(&self, pose: &Pose, x: f32, y: f32) -> ([f32; 3], [f32; 3]) {
        let d = [
            (x - self.width as f32 * 0.5) / self.focal,
            -(y - self.height as f32 * 0.5) / self.focal,
            -1.0,
        ];
        let mut dir = [0.0; 3];
        for (r, out) in dir.iter_mut().enumerate() {
            *out = pose[r][0] * d[0] + pose[r][1] * d[1] + pose[r][2] * d[2];
        }
        ([pose[0][3], pose[1][3], pose[2][3]], dir)
    }

    /// All rays of an image in row-major pixel order.
    ///
    /// Returns (origins, directions), each (H*W, 3).
    pub fn rays(&self, pose: &Pose) -> (Vec<f32>, Vec<f32>) {
        let n = self.width * self.height;
        let (mut o, mut d) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
        for j in 0..self.height {
            for i in 0..self.width {
                let (ro, rd) = self.ray(pose, i, j);
                o.extend_from_slice(&ro);
                d.extend_from_slice(&rd);
            }
        }
        (o, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: Pose = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 4.0],
        [0.0, 0.0, 0.0, 1.0],
    ];

    #[test]
    fn centre_pixel_looks_down_minus_z() {
        let cam = Camera {
            width: 4,
            height: 4,
            focal: 2.0,
        };
        let (o, d) = cam.ray(&IDENTITY, 2, 2);
        assert_eq!(o, [0.0, 0.0, 4.0]);
        assert_eq!(d, [0.0, 0.0, -1.0]);
    }

    #[test]
    fn corner_pixel_direction_and_rotation() {
        let cam = Camera {
            width: 4,
            height: 4,
            focal: 2.0,
        };
        // pixel (0, 0): ((0 - 2)/2, -(0 - 2)/2, -1) = (-1, 1, -1): up-left.
        assert_eq!(cam.ray(&IDENTITY, 0, 0).1, [-1.0, 1.0, -1.0]);
        // A pose rotated 90 degrees about y maps camera -z to world -x.
        let rot: Pose = [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert_eq!(cam.ray(&rot, 2, 2).1, [-1.0, 0.0, 0.0]);
        let (o, d) = cam.rays(&rot);
        assert_eq!((o.len(), d.len()), (48, 48));
    }
}
