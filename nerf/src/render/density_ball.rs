//! A constant-density ball: a radiance field whose volume rendering has a closed form, the
//! renderer's ground truth.

use crate::data::analytic::{dot, sphere_span, sub, Rgb};
use crate::field::FieldConfig;
use crate::render::renderer::FieldEval;

/// A ball of constant density and colour: a radiance field whose rendering onto white has
/// the closed form `alpha c + (1 - alpha)`, `alpha = 1 - exp(-sigma L)`, with L the chord
/// length inside [near, far].
#[derive(Clone, Debug)]
pub struct DensityBall {
    pub config: FieldConfig,
    pub center: [f32; 3],
    pub radius: f32,
    pub sigma: f32,
    pub color: Rgb,
}

impl DensityBall {
    /// The exact colour of the ray o + t d, t in [near, far] (d unnormalised).
    pub fn closed_form(&self, o: [f32; 3], d: [f32; 3], near: f32, far: f32) -> Rgb {
        let chord = sphere_span(o, d, self.center, self.radius)
            .map_or(0.0, |(t0, t1)| (t1.min(far) - t0.max(near)).max(0.0) * dot(d, d).sqrt());
        let alpha = 1.0 - (-self.sigma * chord).exp();
        self.color.map(|c| alpha * c + 1.0 - alpha)
    }
}

impl FieldEval for DensityBall {
    fn config(&self) -> &FieldConfig {
        &self.config
    }

    /// Reads the raw position from the encoding's first three columns.
    fn eval(&self, x: Vec<f32>, _d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        let dx = crate::field::encoding::encoded_dim(self.config.pos_freqs);
        let r2 = self.radius * self.radius;
        let mut sigma = Vec::with_capacity(x.len() / dx);
        let mut rgb = Vec::with_capacity(3 * x.len() / dx);
        for p in x.chunks_exact(dx) {
            let q = sub([p[0], p[1], p[2]], self.center);
            sigma.push(if dot(q, q) <= r2 { self.sigma } else { 0.0 });
            rgb.extend_from_slice(&self.color);
        }
        (sigma, rgb)
    }
}
