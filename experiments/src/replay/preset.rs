//! The replay's configuration: the NeRF preset plus how the paper's schedule is scaled.

use serde::{Deserialize, Serialize};

use nerf::{NerfConfig, Preset};

use crate::runtime::hash::fnv;

/// Everything a replay run depends on; its hash keys the cached cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayConfig {
    pub preset: Preset,
    /// Pretraining (its `train.steps`) and rendering of the dense model.
    pub nerf: NerfConfig,
    /// Preset steps per paper step: the paper pretrains 200k steps, retrains 20k (one-shot)
    /// or 30k (iterative) and evaluates every 5k; all are multiplied by this.
    pub time_scale: f64,
    /// Preset steps per paper step of retraining (its 20k/30k steps and 5k checkpoints), when
    /// set apart from pretraining's `time_scale` (`replay --retrain-steps`). Left out of the
    /// config's JSON when unset, so replays from before the field keep their hashes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retrain_scale: Option<f64>,
    /// Views of `test` and of `val` rendered at each checkpoint (all when larger than the split).
    pub eval_views: usize,
    /// The paper's sparsity levels.
    pub sparsities: Vec<f64>,
    /// CFP's (coarse, fine) sparsities.
    pub cfp: (f64, f64),
    /// Score nothing along the way: the caller scores the retrained model itself (the
    /// capacity sweep, which needs no trajectory and renders its own test views). Not part
    /// of the hash: it changes what is measured, not the model.
    #[serde(skip, default)]
    pub no_eval: bool,
    /// Retraining past the paper's length until converged. Left out of the config's JSON when
    /// unset, so replays from before the field keep their hashes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until_converged: Option<UntilConverged>,
}

/// How far a cell retrains past the paper's length: a checkpoint interval (the paper's 5k
/// steps, scaled) at a time, while [`crate::replay::convergence::Rule`] at `noise_sd_db` says
/// its test or val score is still rising, and at most to `cap` times the paper's length.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UntilConverged {
    pub cap: f64,
    pub noise_sd_db: f64,
}

/// A setting of [`UntilConverged`] that cannot be run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConvergeError {
    #[error("--until-converged must be a multiple of the paper's retraining from 1 to 20, not {0}")]
    Cap(f64),
    #[error("--noise-db must be a finite number of dB from 0 to 5, not {0}")]
    Noise(f64),
    #[error("--retrain-steps must be at least 20 (4 checkpoints of 5 steps), not {0}")]
    RetrainSteps(usize),
}

impl UntilConverged {
    /// The default checkpoint noise: above the 0.05-0.07 dB measured on the 3-view scores of
    /// the reduced and testable replays, so the rule errs towards retraining longer.
    pub const DEFAULT_NOISE_DB: f64 = 0.1;

    /// A checked setting.
    ///
    /// # Errors
    /// A cap outside [1, 20] or a noise outside [0, 5] dB (NaN included).
    pub fn new(cap: f64, noise_sd_db: f64) -> Result<Self, ConvergeError> {
        if !(1.0..=20.0).contains(&cap) {
            return Err(ConvergeError::Cap(cap));
        }
        if !(0.0..=5.0).contains(&noise_sd_db) {
            return Err(ConvergeError::Noise(noise_sd_db));
        }
        Ok(Self { cap, noise_sd_db })
    }

    /// The rule a cell stops on.
    pub fn rule(&self) -> crate::replay::convergence::Rule {
        crate::replay::convergence::Rule::at(self.noise_sd_db)
    }
}

/// The paper's pretraining length, the unit the time scale is measured against.
pub const PAPER_PRETRAIN_STEPS: usize = 200_000;

impl ReplayConfig {
    /// The replay of a preset: the time scale follows from its pretraining length.
    pub fn for_preset(preset: Preset) -> Self {
        let nerf = preset.config();
        let eval_views = match preset {
            Preset::Smoke => 2,
            // 3 of the 10 test and 3 of the 10 val views at every checkpoint: rendering one
            // 100x100 view of the reduced model takes ~0.6 s on 2 cores, and the replay has
            // ~150 checkpoints; all 10 + 10 would take longer than the retraining itself.
            Preset::Reduced | Preset::Testable => 3,
            // Scores above the checkpoint noise: every view.
            Preset::Regime => usize::MAX,
            Preset::Paper => usize::MAX,
        };
        Self {
            preset,
            time_scale: nerf.train.steps as f64 / PAPER_PRETRAIN_STEPS as f64,
            retrain_scale: None,
            nerf,
            eval_views,
            sparsities: vec![0.5, 0.6, 0.7, 0.8, 0.9, 0.95],
            cfp: (0.9, 0.5),
            no_eval: false,
            until_converged: None,
        }
    }

    /// The replay with `n` steps for the paper's one-shot retraining (its 20k): every length
    /// of the paper's retraining schedule (30k iterative, 5k between checkpoints, rounds of
    /// 1k) follows by the same ratio, which is what the config keeps (`retrain_scale`).
    ///
    /// # Errors
    /// Fewer than 20 steps (the paper's four checkpoint intervals need 5 steps each).
    pub fn with_retrain_steps(mut self, n: usize) -> Result<Self, ConvergeError> {
        if n < 20 {
            return Err(ConvergeError::RetrainSteps(n));
        }
        self.retrain_scale = Some(n as f64 / crate::replay::paper::PAPER_ONE_SHOT_STEPS as f64);
        Ok(self)
    }

    /// Preset steps per paper step of retraining: `retrain_scale`, else `time_scale`.
    pub fn retrain_scale(&self) -> f64 {
        self.retrain_scale.unwrap_or(self.time_scale)
    }

    /// A paper retraining step count in preset steps (at least 1 for a positive count).
    pub fn scaled(&self, paper_steps: usize) -> usize {
        if paper_steps == 0 {
            return 0;
        }
        ((paper_steps as f64 * self.retrain_scale()).round() as usize).max(1)
    }

    /// A stable hash of what a cell's numbers depend on (FNV-1a over the config's JSON),
    /// naming caches. The stop setting ([`Self::until_converged`]) is left out: it decides
    /// how far a cell retrains, not what any of its checkpoints is, so a cell run under one
    /// setting is read (cut short, [`crate::replay::extend::view`]) or continued
    /// ([`crate::replay::extend::continuation`]) under another.
    pub fn hash(&self) -> String {
        self.hash_with(None)
    }

    /// The hash of this config with the stop setting `until` in its place.
    fn hash_with(&self, until: Option<UntilConverged>) -> String {
        let mut c = self.clone();
        c.until_converged = until;
        fnv(&serde_json::to_string(&c).expect("config serialises"))
    }

    /// Whether `hash` names this config's cells: its [`Self::hash`], or the hash a cell made
    /// before the stop setting left the identity carries (the config with the stop setting
    /// in: the current one, or any cap `--until-converged` takes in half steps at the default
    /// noise, the only noise those cells were run at).
    pub fn names(&self, hash: &str) -> bool {
        if hash == self.hash() {
            return true;
        }
        let with = |u: UntilConverged| self.hash_with(Some(u)) == hash;
        self.until_converged.is_some_and(with)
            || (2..=40).any(|half| {
                with(UntilConverged {
                    cap: f64::from(half) / 2.0,
                    noise_sd_db: UntilConverged::DEFAULT_NOISE_DB,
                })
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--retrain-steps` names the one-shot retraining in steps; the rest of the paper's
    /// schedule follows by the same ratio, and too short a schedule is refused.
    #[test]
    fn retraining_in_steps_scales_the_whole_schedule() {
        let cfg = ReplayConfig::for_preset(Preset::Testable)
            .with_retrain_steps(1600)
            .unwrap();
        assert_eq!(cfg.scaled(20_000), 1600);
        assert_eq!(cfg.scaled(30_000), 2400);
        assert_eq!(cfg.scaled(5_000), 400);
        assert_eq!(cfg.scaled(1_000), 80);
        let e = ReplayConfig::for_preset(Preset::Smoke)
            .with_retrain_steps(19)
            .unwrap_err();
        assert_eq!(e, ConvergeError::RetrainSteps(19));
    }

    #[test]
    fn retraining_until_converged_is_checked_and_keeps_old_hashes() {
        assert!(UntilConverged::new(3.0, 0.1).is_ok());
        assert_eq!(UntilConverged::new(0.5, 0.1), Err(ConvergeError::Cap(0.5)));
        assert_eq!(UntilConverged::new(25.0, 0.1), Err(ConvergeError::Cap(25.0)));
        assert!(UntilConverged::new(f64::NAN, 0.1).is_err());
        assert!(UntilConverged::new(2.0, -0.1).is_err());
        assert!(UntilConverged::new(2.0, f64::NAN).is_err());
        // Unset, the config's JSON (and so its hash and every cached cell) is as before.
        let mut cfg = ReplayConfig::for_preset(Preset::Smoke);
        assert!(!serde_json::to_string(&cfg).unwrap().contains("until_converged"));
        let before = cfg.hash();
        // Set, it is still not part of the cells' identity.
        cfg.until_converged = Some(UntilConverged::new(2.0, 0.1).unwrap());
        assert_eq!(cfg.hash(), before);
        assert!(cfg.names(&before));
    }

    /// A cell file written while the stop setting was in the hash is still this config's,
    /// under any setting now; another config's is not.
    #[test]
    fn cells_hashed_with_their_stop_setting_are_still_named() {
        let mut old = ReplayConfig::for_preset(Preset::Smoke);
        old.until_converged = Some(UntilConverged::new(2.0, 0.1).unwrap());
        let legacy = fnv(&serde_json::to_string(&old).unwrap());
        assert_ne!(legacy, old.hash());
        let mut now = ReplayConfig::for_preset(Preset::Smoke);
        assert!(now.names(&legacy), "unset now");
        now.until_converged = Some(UntilConverged::new(6.0, 0.05).unwrap());
        assert!(now.names(&legacy), "another setting now");
        old.until_converged = Some(UntilConverged::new(2.0, 0.05).unwrap());
        let own = fnv(&serde_json::to_string(&old).unwrap());
        assert!(
            !ReplayConfig::for_preset(Preset::Smoke).names(&own),
            "a noise it was never run at by default"
        );
        assert!(old.names(&own), "the current setting");
        let other = ReplayConfig::for_preset(Preset::Reduced);
        assert!(!other.names(&legacy));
        assert!(!other.names(&now.hash()));
    }
}
