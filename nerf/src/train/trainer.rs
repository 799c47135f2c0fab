//! The training loop: batches of rays, Adam with NeRF's exponential decay, checkpoints
//! that resume exactly, and detection of a diverged or collapsed run.

use std::collections::VecDeque;
use std::path::Path;

use dfdx::prelude::Cpu;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::NerfConfig;
use crate::data::scene::Scene;
use crate::error::{NerfError, Result};
use crate::model::Model;
use crate::render::renderer::{train_grads, Rays};
use crate::train::adam::{adam_update, AdamConfig, AdamState};
use crate::train::checkpoint::Checkpoint;
use crate::train::fused_step::{train_grads_fused, FusedOptions, StepSplit, TrainEngine};
use std::time::Instant;

/// Called around every optimizer step; `experiments` uses it to hold pruning masks.
pub trait StepHook {
    /// Before the batch of step `step` (0-based) is drawn; may change the model (e.g. prune).
    fn before_step(&mut self, _step: usize, _model: &mut Model) {}
    /// The gradients of step `step`, after they are computed and before Adam applies them:
    /// one per parameter of each network, in its `ParamStore` order (what a criterion that
    /// reads training, such as movement pruning's `-w * g`, accumulates).
    fn after_backward(&mut self, _step: usize, _model: &Model, _coarse: &[Vec<f32>], _fine: &[Vec<f32>]) {}
    /// Right after Adam updated the model at step `step` (e.g. re-apply masks).
    fn after_update(&mut self, _step: usize, _model: &mut Model) {}
}

/// A hook that does nothing.
pub struct NoHook;
impl StepHook for NoHook {}

/// What [`Run::on_save`] calls after a checkpoint write.
pub type OnSave<'r> = dyn FnMut(&Trainer) -> Result<()> + 'r;

/// What [`Trainer::run`] does besides stepping.
pub struct Run<'r> {
    pub hook: &'r mut dyn StepHook,
    /// Where to checkpoint: every `checkpoint_every` steps, on a stop, and at the end.
    pub checkpoint: Option<&'r Path>,
    /// Called right after each checkpoint is written, with the trainer as saved (the
    /// capacity sweep records its training seconds beside the checkpoint).
    pub on_save: Option<&'r mut OnSave<'r>>,
    pub bar: indicatif::ProgressBar,
}

/// What one step measured.
#[derive(Clone, Copy, Debug)]
pub struct StepStats {
    pub step: usize,
    pub loss: f32,
    pub psnr_fine: f32,
    pub lr: f32,
}

/// Where the time of one step went, when [`Trainer::profile`] is on.
#[derive(Clone, Copy, Debug)]
pub struct StepProfile {
    /// Wall seconds of the gradients (both fields, forward and backward).
    pub grads: f64,
    /// Wall seconds of the Adam updates.
    pub optimizer: f64,
    /// The fused engine's split of its workers' time (`None` under dfdx).
    pub split: Option<StepSplit>,
}

/// A training run in progress.
pub struct Trainer<'a> {
    pub config: NerfConfig,
    pub model: Model,
    pub adam: [AdamState; 2],
    /// Steps completed.
    pub step: usize,
    /// When non-zero, `train_until` prints one line to stderr every this many steps: the
    /// mean train PSNR (fine network) and loss over those steps, and the learning rate.
    pub log_every: usize,
    /// Asked after every step of `train_until` (but the last): when it answers true, the
    /// state is checkpointed, when a path was given, and `train_until` returns
    /// [`NerfError::Stopped`]. `experiments` answers it from Ctrl-C.
    pub stop: Option<Box<dyn Fn() -> bool + Send + Sync>>,
    /// Time every step's stages (for benchmarks); the last step's are in `last_profile`.
    pub profile: bool,
    pub last_profile: Option<StepProfile>,
    /// Fine samples per block of the fused step (see [`FusedOptions::block_samples`]); the
    /// sums' order, so the result to rounding, depends on it. Benchmarks vary it.
    pub block_samples: usize,
    scene: &'a Scene,
    dev: Cpu,
    adam_cfg: AdamConfig,
    white_psnr: f32,
    recent: VecDeque<f32>,
}

impl<'a> Trainer<'a> {
    /// A fresh run from the config's seed.
    pub fn new(config: NerfConfig, scene: &'a Scene) -> Result<Self> {
        let mut model = Model::new(config.field, config.train.seed)?;
        if let Some(b) = config.train.sigma_bias_init {
            for field in [&mut model.coarse, &mut model.fine] {
                let bias = field
                    .params
                    .get_mut("sigma.bias")
                    .expect("every field has a density head");
                bias.data.iter_mut().for_each(|v| *v = b);
            }
        }
        let adam = [AdamState::new(&model.coarse.params), AdamState::new(&model.fine.params)];
        Ok(Self::assemble(config, model, adam, 0, scene))
    }

    /// Continues a checkpointed run exactly where it stopped.
    pub fn resume(ck: Checkpoint, scene: &'a Scene) -> Self {
        Self::assemble(ck.config, ck.model, ck.adam, ck.step, scene)
    }

    fn assemble(config: NerfConfig, model: Model, adam: [AdamState; 2], step: usize, scene: &'a Scene) -> Self {
        let white_psnr = scene.white_psnr();
        Self {
            config,
            model,
            adam,
            step,
            scene,
            dev: crate::field::device(),
            adam_cfg: AdamConfig::default(),
            white_psnr,
            recent: VecDeque::new(),
            log_every: 0,
            stop: None,
            profile: false,
            last_profile: None,
            block_samples: FusedOptions::default().block_samples,
        }
    }

    /// The state as a checkpoint.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            config: self.config,
            model: self.model.clone(),
            adam: self.adam.clone(),
            step: self.step,
        }
    }

    /// Learning rate at `step`: lr * 0.1^(step / lr_decay_steps).
    pub fn lr(&self, step: usize) -> f32 {
        let t = &self.config.train;
        t.lr * 0.1f32.powf(step as f32 / t.lr_decay_steps.max(1) as f32)
    }

    /// The random generator of step `step`: a function of (seed, step) only, so a resumed
    /// run draws what the uninterrupted one drew.
    pub fn rng_for(&self, step: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.train.seed);
        rng.set_stream(step as u64 + 1);
        rng
    }

    /// Draws the rays and target colours of a step: random pixels of random training views,
    /// from the central `precrop_frac` of each image during the first `precrop_steps`.
    pub fn batch<R: Rng>(&self, step: usize, rng: &mut R) -> (Rays, Vec<f32>) {
        let cam = self.scene.camera;
        let t = &self.config.train;
        let (x0, x1, y0, y1) = if step < t.precrop_steps {
            let (hw, hh) = (
                (cam.width as f32 * t.precrop_frac * 0.5) as usize,
                (cam.height as f32 * t.precrop_frac * 0.5) as usize,
            );
            let (cx, cy) = (cam.width / 2, cam.height / 2);
            (cx - hw, (cx + hw).max(cx - hw + 1), cy - hh, (cy + hh).max(cy - hh + 1))
        } else {
            (0, cam.width, 0, cam.height)
        };
        let n = t.rays_per_step;
        let mut rays = Rays {
            origins: Vec::with_capacity(3 * n),
            dirs: Vec::with_capacity(3 * n),
        };
        let mut target = Vec::with_capacity(3 * n);
        for _ in 0..n {
            let v = rng.gen_range(0..self.scene.len());
            let (i, j) = (rng.gen_range(x0..x1), rng.gen_range(y0..y1));
            let (o, d) = cam.ray(&self.scene.poses[v], i, j);
            rays.origins.extend_from_slice(&o);
            rays.dirs.extend_from_slice(&d);
            let p = (j * cam.width + i) * 3;
            target.extend_from_slice(&self.scene.images[v][p..p + 3]);
        }
        (rays, target)
    }

    /// One optimizer step.
    ///
    /// # Errors
    /// [`NerfError::Diverged`] on a non-finite loss; [`NerfError::Collapsed`] when, past
    /// `collapse_check_step`, the mean train PSNR of the last 50 steps is within
    /// `collapse_margin_db` of the all-white image's.
    pub fn step(&mut self, hook: &mut dyn StepHook) -> Result<StepStats> {
        let step = self.step;
        hook.before_step(step, &mut self.model);
        let mut rng = self.rng_for(step);
        let (rays, target) = self.batch(step, &mut rng);
        let (near, far) = (self.scene.near, self.scene.far);
        let t0 = self.profile.then(Instant::now);
        let (tc, rc) = (&self.config.train, &self.config.render);
        tc.check_engine()?;
        let (g, split) = match (tc.engine, tc.precision) {
            // fp32: check_engine refuses dfdx in any other precision.
            (TrainEngine::Dfdx, _) => (
                train_grads(&self.dev, &self.model, rc, &rays, &target, near, far, &mut rng),
                None,
            ),
            (TrainEngine::Fused, precision) => {
                let opts = FusedOptions {
                    kernel: precision.kernel(),
                    precision,
                    profile: self.profile,
                    block_samples: self.block_samples,
                };
                let (g, s) = train_grads_fused(&self.model, rc, &rays, &target, near, far, &mut rng, &opts);
                (g, Some(s))
            }
        };
        let t1 = self.profile.then(Instant::now);
        if !g.loss.is_finite() {
            return Err(NerfError::Diverged { step, loss: g.loss });
        }
        hook.after_backward(step, &self.model, &g.coarse, &g.fine);
        let lr = self.lr(step);
        adam_update(
            &self.adam_cfg,
            lr,
            &mut self.adam[0],
            &mut self.model.coarse.params,
            &g.coarse,
        );
        adam_update(
            &self.adam_cfg,
            lr,
            &mut self.adam[1],
            &mut self.model.fine.params,
            &g.fine,
        );
        if let (Some(t0), Some(t1)) = (t0, t1) {
            self.last_profile = Some(StepProfile {
                grads: (t1 - t0).as_secs_f64(),
                optimizer: t1.elapsed().as_secs_f64(),
                split,
            });
        }
        hook.after_update(step, &mut self.model);
        self.step += 1;
        self.recent.push_back(g.psnr_fine);
        if self.recent.len() > 50 {
            self.recent.pop_front();
        }
        let t = &self.config.train;
        if t.collapse_check_step > 0 && self.step == t.collapse_check_step {
            let mean = self.recent.iter().sum::<f32>() / self.recent.len() as f32;
            if mean < self.white_psnr + t.collapse_margin_db {
                return Err(NerfError::Collapsed {
                    step: self.step,
                    psnr: mean,
                    white: self.white_psnr,
                    margin: t.collapse_margin_db,
                });
            }
        }
        Ok(StepStats {
            step: self.step,
            loss: g.loss,
            psnr_fine: g.psnr_fine,
            lr,
        })
    }

    /// Trains until `until` steps are complete, checkpointing to `ckpt` every
    /// `checkpoint_every` steps and at the end; shows a progress bar when `progress`.
    pub fn train_until(
        &mut self,
        until: usize,
        hook: &mut dyn StepHook,
        ckpt: Option<&Path>,
        progress: bool,
    ) -> Result<()> {
        self.run(
            until,
            Run {
                hook,
                checkpoint: ckpt,
                on_save: None,
                bar: crate::progress::bar(until as u64, progress, "train"),
            },
        )
    }

    /// The one training loop: steps until `until` are complete, with what `run` adds (a
    /// hook, checkpoints and what to do after each, a progress bar). Between steps it asks
    /// [`Trainer::stop`]; when that answers true it checkpoints (when a path was given) and
    /// returns [`NerfError::Stopped`]. A diverged or collapsed step returns its error with
    /// the trainer as it stood.
    pub fn run(&mut self, until: usize, run: Run<'_>) -> Result<()> {
        let Run {
            hook,
            checkpoint,
            mut on_save,
            bar,
        } = run;
        let mut save = |t: &Trainer| -> Result<()> {
            if let Some(p) = checkpoint {
                t.checkpoint().save(p)?;
                if let Some(f) = on_save.as_mut() {
                    f(t)?;
                }
            }
            Ok(())
        };
        bar.set_position(self.step as u64);
        // A resumed run's rate and ETA count from here, not from a jump to its step.
        bar.reset_eta();
        let every = self.config.train.checkpoint_every;
        let mut window = (0.0f64, 0.0f64, 0usize);
        while self.step < until {
            let s = match self.step(hook) {
                Ok(s) => s,
                Err(e) => {
                    bar.finish_and_clear();
                    return Err(e);
                }
            };
            bar.set_position(s.step as u64);
            if self.log_every > 0 {
                window = (
                    window.0 + f64::from(s.psnr_fine),
                    window.1 + f64::from(s.loss),
                    window.2 + 1,
                );
                if s.step % self.log_every == 0 || s.step == until {
                    let n = window.2 as f64;
                    bar.suspend(|| {
                        eprintln!(
                            "step {}: train PSNR {:.2} dB, loss {:.5} (mean of {} steps), lr {:.2e}",
                            s.step,
                            window.0 / n,
                            window.1 / n,
                            window.2,
                            s.lr
                        )
                    });
                    window = (0.0, 0.0, 0);
                }
            }
            if s.step % 10 == 0 {
                bar.set_message(format!("loss {:.4} psnr {:.2} lr {:.1e}", s.loss, s.psnr_fine, s.lr));
            }
            if every > 0 && s.step % every == 0 && s.step < until {
                save(self)?;
            }
            if s.step < until && self.stop.as_ref().is_some_and(|f| f()) {
                save(self)?;
                bar.finish_and_clear();
                return Err(NerfError::Stopped { step: s.step });
            }
        }
        save(self)?;
        bar.finish_and_clear();
        Ok(())
    }
}
