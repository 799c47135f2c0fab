//! A pilot candidate: a scene and the levers of one dense training run.

use anyhow::{bail, Context, Result};
use nerf::{FieldConfig, NerfConfig, Preset};
use serde::{Deserialize, Serialize};

/// Validation points on a candidate's curve (one every `steps / SEGMENTS` steps); a multiple
/// of 4, so the plateau criterion's point at three quarters of training is on the curve.
pub const SEGMENTS: usize = 16;

/// One configuration the pilot trains.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Candidate {
    /// A folder under the pilot's data root (`lego_100`, `lego_200`).
    pub scene: String,
    pub depth: usize,
    pub width: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub rays: usize,
    pub steps: usize,
}

impl Candidate {
    /// The spec it parses from: `lego_100:4x64:16+32:512:8000`.
    pub fn spec(&self) -> String {
        format!(
            "{}:{}x{}:{}+{}:{}:{}",
            self.scene, self.depth, self.width, self.n_coarse, self.n_fine, self.rays, self.steps
        )
    }

    /// The name of its folder and its rows: `lego_100-4x64-16+32-r512-8000`.
    pub fn id(&self) -> String {
        format!(
            "{}-{}x{}-{}+{}-r{}-{}",
            self.scene, self.depth, self.width, self.n_coarse, self.n_fine, self.rays, self.steps
        )
    }

    /// Parses `SCENE:DEPTHxWIDTH:NC+NF:RAYS:STEPS`, e.g. `lego_100:4x64:16+32:512:8000`.
    ///
    /// # Errors
    /// A malformed spec, or one whose config the trainer would refuse.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = || {
            format!(
                "candidate '{spec}': expected SCENE:DEPTHxWIDTH:NC+NF:RAYS:STEPS, e.g. lego_100:4x64:16+32:512:8000"
            )
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let [scene, shape, samples, rays, steps] = parts[..] else {
            bail!(bad());
        };
        let (d, w) = shape.split_once('x').with_context(bad)?;
        let (nc, nf) = samples.split_once('+').with_context(bad)?;
        let num = |s: &str| s.trim().parse::<usize>().with_context(bad);
        let c = Self {
            scene: scene.to_string(),
            depth: num(d)?,
            width: num(w)?,
            n_coarse: num(nc)?,
            n_fine: num(nf)?,
            rays: num(rays)?,
            steps: num(steps)?,
        };
        if c.scene.is_empty() || c.scene.contains(['/', '\\']) || c.scene.starts_with('.') {
            bail!("candidate '{spec}': the scene must be a folder name under the data root");
        }
        if c.steps < SEGMENTS || !c.steps.is_multiple_of(SEGMENTS) {
            bail!("candidate '{spec}': steps must be a positive multiple of {SEGMENTS}");
        }
        if c.n_coarse == 0 || c.rays == 0 {
            bail!("candidate '{spec}': coarse samples and rays must be positive");
        }
        c.config(0)
            .field
            .validate()
            .map_err(|e| anyhow::anyhow!("candidate '{spec}': {e}"))?;
        Ok(c)
    }

    /// The training config of seed `seed`: the `reduced` preset with the candidate's levers,
    /// its learning rate decaying over 1.25x its own length (the paper's ratio).
    pub fn config(&self, seed: u64) -> NerfConfig {
        let mut cfg = Preset::Reduced.config();
        cfg.field = FieldConfig::sized(self.depth, self.width);
        cfg.render.n_coarse = self.n_coarse;
        cfg.render.n_fine = self.n_fine;
        cfg.train.rays_per_step = self.rays;
        cfg.train.steps = self.steps;
        cfg.train.lr_decay_steps = self.steps * 5 / 4;
        cfg.train.checkpoint_every = self.steps / SEGMENTS;
        cfg.train.seed = seed;
        // A depth-8 field starts dead on half the seeds without it (see `TrainConfig`).
        if self.depth > 4 {
            cfg.train.sigma_bias_init = Some(0.1);
        }
        cfg
    }

    /// Network floating-point operations of the whole run (forward and backward).
    pub fn train_flop(&self) -> f64 {
        crate::engine::train_cost::train_flop_per_step(&self.config(0)) * self.steps as f64
    }
}

/// The default pilot: today's `reduced`, the same training work spent on more steps with
/// fewer rays and samples, then the levers one at a time from there (steps, width, scene
/// resolution, coarse samples).
pub fn default_grid() -> Vec<Candidate> {
    [
        "lego_100:4x64:32+64:1024:2000",
        "lego_100:4x64:16+32:512:8000",
        "lego_100:4x64:16+32:512:24000",
        "lego_100:4x128:16+32:256:8000",
        "lego_200:4x64:16+32:512:8000",
        "lego_100:4x64:8+24:512:8000",
    ]
    .iter()
    .map(|s| Candidate::parse(s).expect("the default grid parses"))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_round_trips_through_its_id_and_bad_specs_say_why() {
        let c = Candidate::parse("lego_100:4x64:16+32:512:8000").unwrap();
        assert_eq!(c.id(), "lego_100-4x64-16+32-r512-8000");
        assert_eq!(Candidate::parse(&c.spec()).unwrap(), c);
        let cfg = c.config(3);
        assert_eq!(
            (cfg.train.seed, cfg.train.lr_decay_steps, cfg.train.checkpoint_every),
            (3, 10_000, 500)
        );
        for bad in [
            "lego_100:4x64:16+32:512",
            "lego:4y64:16+32:512:8000",
            "../x:4x64:16+32:512:8000",
            "l:4x64:16+32:512:1000",
        ] {
            let e = Candidate::parse(bad).unwrap_err().to_string();
            assert!(e.contains("candidate"), "{e}");
        }
        assert!(Candidate::parse("l:4x63:16+32:512:8000").is_err(), "odd width refused");
        assert_eq!(default_grid().len(), 6);
    }

    #[test]
    fn the_testable_preset_is_the_pilot_candidate_it_was_chosen_from() {
        // Its pilot run's curve is the preset's seed-0 pretraining.
        let c = Candidate::parse("lego_100:4x128:16+32:256:8000").unwrap();
        assert_eq!(c.config(0), Preset::Testable.config());
        let c = Candidate::parse("lego_200:4x128:8+16:256:24000").unwrap();
        assert_eq!(c.config(0), Preset::Regime.config());
        assert_eq!(format!("data/{}", Preset::Regime.scene()), "data/lego_200");
    }
}
