//! A preset's config with a user's changes: the one place flags become a [`NerfConfig`].

use crate::config::{NerfConfig, Precision, Preset, TrainEngine};
use crate::error::{NerfError, Result};
use crate::field::FieldConfig;

/// Changes to a preset's config; `None` keeps the preset's value.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// Training steps; the learning-rate decay, precrop, collapse check and checkpoint
    /// interval scale with them, so the schedule keeps its shape.
    pub steps: Option<usize>,
    /// Width of both fields.
    pub width: Option<usize>,
    /// Depth of both fields.
    pub depth: Option<usize>,
    /// Coarse samples per ray.
    pub nc: Option<usize>,
    /// Fine samples per ray.
    pub nf: Option<usize>,
    /// Rays per training step.
    pub rays: Option<usize>,
    pub seed: Option<u64>,
    /// Initial bias of the density output (finite).
    pub sigma_bias_init: Option<f32>,
    /// How far above the all-white image's PSNR a run must be at its collapse check (dB, >= 0).
    pub collapse_margin_db: Option<f32>,
    /// What computes the training steps' gradients.
    pub engine: TrainEngine,
    /// Operands of the fused step's products.
    pub precision: Precision,
}

impl Preset {
    /// This preset's config with `o` applied, checked.
    ///
    /// # Errors
    /// [`NerfError::Config`] for a non-finite density bias, a negative or non-finite collapse
    /// margin, bf16 on the dfdx engine, a field shape that cannot be built, or fewer than 3
    /// coarse samples, 1 ray per step or 1 step.
    pub fn with(self, o: &Overrides) -> Result<NerfConfig> {
        let mut cfg = self.config();
        if o.width.is_some() || o.depth.is_some() {
            let f = cfg.field;
            cfg.field = FieldConfig {
                pos_freqs: f.pos_freqs,
                dir_freqs: f.dir_freqs,
                ..FieldConfig::sized(o.depth.unwrap_or(f.depth), o.width.unwrap_or(f.width))
            };
        }
        if let Some(s) = o.steps {
            let t = &mut cfg.train;
            let scale = |v: usize| (v as f64 * s as f64 / t.steps as f64).round() as usize;
            t.lr_decay_steps = scale(t.lr_decay_steps).max(1);
            t.precrop_steps = scale(t.precrop_steps);
            t.collapse_check_step = scale(t.collapse_check_step);
            t.checkpoint_every = scale(t.checkpoint_every);
            t.steps = s;
        }
        cfg.render.n_coarse = o.nc.unwrap_or(cfg.render.n_coarse);
        cfg.render.n_fine = o.nf.unwrap_or(cfg.render.n_fine);
        cfg.train.rays_per_step = o.rays.unwrap_or(cfg.train.rays_per_step);
        cfg.train.seed = o.seed.unwrap_or(cfg.train.seed);
        if let Some(b) = o.sigma_bias_init {
            if !b.is_finite() {
                return Err(NerfError::Config(format!(
                    "the density bias (--sigma-bias-init) must be a finite number, not {b}"
                )));
            }
            cfg.train.sigma_bias_init = Some(b);
        }
        if let Some(m) = o.collapse_margin_db {
            if !(m.is_finite() && m >= 0.0) {
                return Err(NerfError::Config(format!(
                    "the collapse margin (--collapse-margin-db) must be a finite number of dB at least 0, not {m}"
                )));
            }
            cfg.train.collapse_margin_db = m;
        }
        cfg.train.engine = o.engine;
        cfg.train.precision = o.precision;
        cfg.train.check_engine()?;
        cfg.field.validate()?;
        if cfg.render.n_coarse < 3 || cfg.train.rays_per_step == 0 || cfg.train.steps == 0 {
            return Err(NerfError::Config(
                "need at least 3 coarse samples, 1 ray per step and 1 step".into(),
            ));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No overrides: the preset itself. Steps: the schedule scales with them.
    #[test]
    fn no_overrides_is_the_preset_and_steps_scale_the_schedule() {
        for p in [Preset::Smoke, Preset::Reduced, Preset::Testable, Preset::Regime] {
            assert_eq!(p.with(&Overrides::default()).unwrap(), p.config());
        }
        let base = Preset::Reduced.config();
        let half = Preset::Reduced
            .with(&Overrides {
                steps: Some(base.train.steps / 2),
                ..Overrides::default()
            })
            .unwrap();
        assert_eq!(half.train.steps, base.train.steps / 2);
        let want = (base.train.lr_decay_steps as f64 / 2.0).round() as usize;
        assert_eq!(half.train.lr_decay_steps, want);
        let bad = Overrides {
            collapse_margin_db: Some(-1.0),
            ..Overrides::default()
        };
        assert!(Preset::Smoke
            .with(&bad)
            .unwrap_err()
            .to_string()
            .contains("collapse margin"));
    }
}
