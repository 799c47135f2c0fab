//! Does the coarse network matter? Two controls on a trained model, no training: the fine
//! network rendered with its importance samples replaced by (nearly) evenly spaced ones, and
//! with the coarse network replaced by an untrained one. If neither costs PSNR, the coarse
//! network's guidance is not used at this scale and "the coarse network tolerates pruning"
//! is vacuous. Also the PSNR of the all-white image on the same views: the floor below which a
//! model has collapsed.

use nerf::render::renderer::FieldEval;
use nerf::{FieldConfig, Model, RenderConfig, Scene};

use serde::{Deserialize, Serialize};

use crate::engine::infer::Engine;

/// Density of [`Haze`]: small enough that the composited weights of evenly spaced samples are
/// equal to within 1e-3 of each other, so importance sampling draws evenly spaced depths.
const HAZE_SIGMA: f32 = 1e-4;

/// A field with the same tiny density everywhere: as the coarse network, it makes the fine
/// samples evenly spaced (inverse-CDF sampling of a flat weight profile).
struct Haze(FieldConfig);

impl FieldEval for Haze {
    fn config(&self) -> &FieldConfig {
        &self.0
    }
    fn eval(&self, x: Vec<f32>, _d: Vec<f32>) -> (Vec<f32>, Vec<f32>) {
        let n = x.len() / nerf::field::encoding::encoded_dim(self.0.pos_freqs);
        (vec![HAZE_SIGMA; n], vec![1.0; 3 * n])
    }
    fn eval_points(&self, pts: &[f32], _view: &[f32], _per_ray: usize) -> (Vec<f32>, Vec<f32>) {
        let n = pts.len() / 3;
        (vec![HAZE_SIGMA; n], vec![1.0; 3 * n])
    }
}

/// The controls' PSNRs (dB, mean over the first `views` test views), beside the model's own.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controls {
    pub views: usize,
    /// The model as trained.
    pub model_db: f64,
    /// Fine network on evenly spaced samples (the coarse network's guidance removed).
    pub even_db: f64,
    /// Fine network guided by an untrained coarse network (same shape, another seed).
    pub untrained_coarse_db: f64,
    /// The all-white image on the same views.
    pub white_db: f64,
}

impl Controls {
    /// The larger of the two controls' costs (the pilot's first, looser criterion).
    pub fn cost_db(&self) -> f64 {
        self.guidance_removed_db().max(self.untrained_coarse_cost_db())
    }

    /// What removing the coarse network's guidance costs: the model against the fine network
    /// on evenly spaced samples. The gate of the coarse-network claims.
    pub fn guidance_removed_db(&self) -> f64 {
        self.model_db - self.even_db
    }

    /// What a wrong guide costs: the model against the fine network guided by an untrained
    /// coarse network (it places the fine samples badly, so it can cost more than none).
    pub fn untrained_coarse_cost_db(&self) -> f64 {
        self.model_db - self.untrained_coarse_db
    }
}

/// Seed of the untrained coarse network of [`controls`] (any seed other than the model's).
const UNTRAINED_SEED: u64 = 0x00c0_a45e;

/// The mean PSNR of the all-white image on the first `views` views of `scene`.
pub fn white_psnr(scene: &Scene, views: usize) -> f64 {
    let n = views.min(scene.len()).max(1);
    let sum: f64 = scene.images[..n.min(scene.images.len())]
        .iter()
        .map(|gt| nerf::metrics::psnr(&vec![1.0; gt.len()], gt) as f64)
        .sum();
    sum / n as f64
}

/// Runs the controls of `model` on the first `views` test views.
///
/// # Errors
/// The untrained field cannot be made (a config `Field::new` refuses).
pub fn controls(model: &Model, rc: &RenderConfig, test: &Scene, views: usize) -> anyhow::Result<Controls> {
    let fine = Engine::compacted(&model.fine, crate::engine::infer::EVAL_SPARSE_BELOW);
    let coarse = Engine::compacted(&model.coarse, crate::engine::infer::EVAL_SPARSE_BELOW);
    let untrained = Engine::from_field(&nerf::Field::new(model.coarse.config, UNTRAINED_SEED)?, 0.0);
    Ok(controls_with(&coarse, &fine, &untrained, rc, test, views))
}

/// The controls with any evaluators: `coarse` and `fine` the model's, `untrained` the coarse
/// network it is compared with (for a model, an untrained field of the coarse one's shape).
pub fn controls_with(
    coarse: &dyn FieldEval,
    fine: &dyn FieldEval,
    untrained: &dyn FieldEval,
    rc: &RenderConfig,
    test: &Scene,
    views: usize,
) -> Controls {
    let haze = Haze(*coarse.config());
    let run = |c: &dyn FieldEval| {
        nerf::eval::evaluate_with(c, fine, rc, test, Some(views), false)
            .0
            .mean_psnr as f64
    };
    Controls {
        views: views.min(test.len()),
        model_db: run(coarse),
        even_db: run(&haze),
        untrained_coarse_db: run(untrained),
        white_db: white_psnr(test, views),
    }
}
