//! What the coarse network's guidance is worth on a dense model, measured without training:
//! the fine network on evenly spaced samples (its guidance removed), guided by an untrained
//! coarse network, and guided by the coarse network one-shot pruned to 95% per layer (the
//! paper's Table A1 at step 0, where it loses 10.3 dB). Measured at every point of a pilot
//! curve, so the curve shows when guidance starts to matter as the model sharpens.

use anyhow::{Context, Result};
use nerf::{Model, RenderConfig, Scene};
use serde::{Deserialize, Serialize};

use crate::bridge::pruning::prune_field;
use crate::engine::infer::{Engine, EVAL_SPARSE_BELOW};
use crate::replay::controls::controls;

/// The paper's highest sparsity, the coarse control's.
pub const HIGH_SPARSITY: f64 = 0.95;

/// The three PSNRs (dB, mean over the views measured), beside the model's own on the same views.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Guidance {
    pub model_db: f64,
    /// Fine network on evenly spaced samples.
    pub even_db: f64,
    /// Fine network guided by an untrained coarse network.
    pub untrained_db: f64,
    /// Fine network guided by the coarse network one-shot pruned to [`HIGH_SPARSITY`].
    pub coarse95_db: f64,
}

impl Guidance {
    /// What removing the guidance costs (model minus evenly spaced samples).
    pub fn even_cost(&self) -> f64 {
        self.model_db - self.even_db
    }
    /// What an untrained coarse network costs.
    pub fn untrained_cost(&self) -> f64 {
        self.model_db - self.untrained_db
    }
    /// Coarse one-shot 95%'s drop before retraining.
    pub fn coarse95_drop(&self) -> f64 {
        self.model_db - self.coarse95_db
    }
}

/// Measures `model`'s guidance on every view of `scene`.
///
/// # Errors
/// The untrained field cannot be made, or the coarse network cannot be pruned.
pub fn measure(model: &Model, rc: &RenderConfig, scene: &Scene) -> Result<Guidance> {
    let views = scene.len();
    let c = controls(model, rc, scene, views)?;
    let mut pruned = model.coarse.clone();
    prune_field(&mut pruned, HIGH_SPARSITY, &mut prune::MaskSet::new())
        .context("pruning the coarse network for the guidance controls")?;
    let coarse95 = Engine::from_field(&pruned, EVAL_SPARSE_BELOW);
    let fine = Engine::compacted(&model.fine, EVAL_SPARSE_BELOW);
    let (r, _) = nerf::eval::evaluate_with(&coarse95, &fine, rc, scene, Some(views), false);
    Ok(Guidance {
        model_db: c.model_db,
        even_db: c.even_db,
        untrained_db: c.untrained_coarse_db,
        coarse95_db: f64::from(r.mean_psnr),
    })
}
