//! A `NerfConfig` from the command line: the preset named in `ConfigArgs` with its overrides.

use anyhow::{bail, Result};
use nerf::{FieldConfig, NerfConfig};

use crate::cli::ConfigArgs;

/// The preset named in `args` with the overrides applied.
///
/// Overriding the step count scales the learning-rate decay (and the precrop and collapse
/// checks) by the same factor, so the schedule keeps its shape.
pub fn config_from(args: &ConfigArgs) -> Result<NerfConfig> {
    let preset = args.preset;
    let mut cfg = preset.config();
    if args.width.is_some() || args.depth.is_some() {
        let f = cfg.field;
        cfg.field = FieldConfig {
            pos_freqs: f.pos_freqs,
            dir_freqs: f.dir_freqs,
            ..FieldConfig::sized(args.depth.unwrap_or(f.depth), args.width.unwrap_or(f.width))
        };
    }
    if let Some(s) = args.steps {
        let t = &mut cfg.train;
        let scale = |v: usize| (v as f64 * s as f64 / t.steps as f64).round() as usize;
        t.lr_decay_steps = scale(t.lr_decay_steps).max(1);
        t.precrop_steps = scale(t.precrop_steps);
        t.collapse_check_step = scale(t.collapse_check_step);
        t.checkpoint_every = scale(t.checkpoint_every);
        t.steps = s;
    }
    cfg.render.n_coarse = args.nc.unwrap_or(cfg.render.n_coarse);
    cfg.render.n_fine = args.nf.unwrap_or(cfg.render.n_fine);
    cfg.train.rays_per_step = args.rays.unwrap_or(cfg.train.rays_per_step);
    cfg.train.seed = args.seed.unwrap_or(cfg.train.seed);
    if let Some(b) = args.sigma_bias_init {
        if !b.is_finite() {
            bail!("--sigma-bias-init must be a finite number, not {b}");
        }
        cfg.train.sigma_bias_init = Some(b);
    }
    if let Some(m) = args.collapse_margin_db {
        if !(m.is_finite() && m >= 0.0) {
            bail!("--collapse-margin-db must be a finite number of dB at least 0, not {m}");
        }
        cfg.train.collapse_margin_db = m;
    }
    cfg.train.engine = args.engine;
    cfg.train.precision = args.precision;
    cfg.train.check_engine()?;
    cfg.field.validate()?;
    if cfg.render.n_coarse < 3 || cfg.train.rays_per_step == 0 || cfg.train.steps == 0 {
        bail!("need at least 3 coarse samples, 1 ray per step and 1 step");
    }
    Ok(cfg)
}
