//! One capacity cell run: a dense size trained (resuming from its partial checkpoint), or a
//! large model pruned with the replay's own cell; then scored, counted, timed and written
//! atomically (the later passes over finished cells are `passes.rs`).

use crate::capacity::{Kind, Outcome};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use nerf::{write_atomic, NerfConfig, NoHook, Scene, Trainer};

use super::sweep::CellFile;
use crate::capacity::sweep::RETRAIN_FRACTION;
use crate::capacity::{CapacityRow, Job, Partial, Sweep, SweepScene};
use crate::replay::cell::run_cell;
use crate::replay::preset::{ReplayConfig, PAPER_PRETRAIN_STEPS};
use crate::replay::record::Network;

/// [`CapacityRow::train_macs`] of `steps` steps of `rays` rays: the forward pass's
/// multiply-adds per ray, times 3 for the backward pass.
fn train_macs(steps: usize, rays: usize, cost: &crate::bridge::pruning::Cost) -> u64 {
    3 * (steps * rays) as u64 * cost.dense_macs_per_ray
}

/// Sets a dense row's `train_macs` from its model's checkpoint, which knows the steps trained.
pub(super) fn set_train_macs(row: &mut CapacityRow, ck: &nerf::Checkpoint) {
    let c = crate::bridge::pruning::cost(&ck.model, ck.config.render.n_coarse, ck.config.render.n_fine);
    row.train_macs = train_macs(ck.step, ck.config.train.rays_per_step, &c);
}

/// What a finished pretraining (a [`Job::Pretrain`]) kept beside its model.
#[derive(serde::Serialize, serde::Deserialize)]
struct Pretrained {
    config_hash: String,
    scene_fingerprint: String,
    steps: usize,
    train_s: f64,
    /// `ok`, or why training stopped (a collapse is a result about the size at this budget:
    /// its pruned cells are recorded with it, not run).
    #[serde(default)]
    status: Outcome,
}

impl Sweep {
    fn pretrained_file(&self, id: &str) -> PathBuf {
        self.root.join("models").join(format!("{id}.json"))
    }

    /// A finished pretraining of `size` on `scene` (under this config): its checkpoint and
    /// training seconds.
    ///
    /// # Errors
    /// Its record names this config, but its model cannot be read.
    pub fn pretrained(
        &self,
        scene: &SweepScene,
        size: &crate::capacity::Size,
    ) -> Result<Option<(nerf::Checkpoint, f64, Outcome)>> {
        let job = Job::Pretrain(*size);
        let id = Self::cell_id(&scene.name, &job);
        let Some(rec) = std::fs::read_to_string(self.pretrained_file(&id))
            .ok()
            .and_then(|t| serde_json::from_str::<Pretrained>(&t).ok())
        else {
            return Ok(None);
        };
        if rec.config_hash != self.hash(&job, &scene.name)? || rec.scene_fingerprint != scene.fingerprint {
            return Ok(None);
        }
        let Some(ck) = crate::runtime::damaged::checkpoint(&self.model_file(&id))? else {
            return Ok(None);
        };
        Ok((ck.step == rec.steps).then_some((ck, rec.train_s, rec.status)))
    }

    /// Where an unfinished dense cell keeps its progress: a checkpoint, and its [`Partial`].
    pub fn partial_files(&self, id: &str) -> (PathBuf, PathBuf) {
        let dir = self.root.join("models");
        (
            dir.join(format!("{id}.partial.safetensors")),
            dir.join(format!("{id}.partial.json")),
        )
    }

    pub(super) fn remove_partial(&self, id: &str) {
        let (ck, secs) = self.partial_files(id);
        // Best effort: a leftover partial file is ignored once the cell has finished.
        let _ = std::fs::remove_file(ck);
        let _ = std::fs::remove_file(secs);
    }

    /// Trains a dense size, resuming from its partial checkpoint when one of the same config
    /// exists, and writing one every `checkpoint_every` steps (so an interrupted long cell
    /// loses at most that many steps; the random stream of a step depends only on the seed
    /// and the step, so the result equals an uninterrupted run's). Returns the trainer, the
    /// outcome (ok, or why training stopped) and the training seconds spent before resuming.
    fn train_dense<'s>(
        &self,
        id: &str,
        cfg: NerfConfig,
        scene: &'s Scene,
        bars: &indicatif::MultiProgress,
    ) -> Result<(Trainer<'s>, Outcome, f64)> {
        let (ck_path, secs_path) = self.partial_files(id);
        let loaded = nerf::Checkpoint::load(&ck_path);
        if let (Err(e), true) = (&loaded, ck_path.is_file()) {
            // Said apart from "another config": a garbled partial is a fault, not a change.
            bars.suspend(|| {
                eprintln!("cell {id}: its partial checkpoint is unreadable ({e}); training from the start")
            });
        }
        // A partial of another config or thread count (unreadable ones were said above).
        let readable = loaded.is_ok();
        let resumed = match loaded {
            Ok(ck) if ck.config == cfg => {
                let secs = std::fs::read_to_string(&secs_path)
                    .ok()
                    .and_then(|t| serde_json::from_str::<Partial>(&t).ok())
                    .filter(|p| p.step == ck.step && p.threads == rayon::current_num_threads());
                secs.map(|p| (Trainer::resume(ck, scene), p.train_s))
            }
            _ => None,
        };
        let (mut trainer, before_s) = match resumed {
            Some(r) => {
                bars.suspend(|| eprintln!("cell {id}: resuming at step {}", r.0.step));
                r
            }
            None => {
                if readable {
                    bars.suspend(|| {
                        eprintln!(
                            "cell {id}: its partial checkpoint is of another config or thread count ({} now); training from the start",
                            rayon::current_num_threads()
                        )
                    });
                }
                bars.suspend(|| eprintln!("cell {id}: training"));
                (Trainer::new(cfg, scene)?, 0.0)
            }
        };
        let t0 = Instant::now();
        let mut record_seconds = |t: &Trainer| -> nerf::Result<()> {
            let p = Partial {
                step: t.step,
                train_s: before_s + t0.elapsed().as_secs_f64(),
                threads: rayon::current_num_threads(),
            };
            write_atomic(
                &secs_path,
                serde_json::to_string(&p).expect("a Partial serialises").as_bytes(),
            )
        };
        let stop = self.stop.clone();
        trainer.stop = Some(Box::new(move || stop.requested()));
        let run = nerf::Run {
            hook: &mut NoHook,
            checkpoint: Some(&ck_path),
            on_save: Some(&mut record_seconds),
            bar: nerf::progress::bar_in(bars, cfg.train.steps as u64, id),
        };
        // Divergence and collapse are results about the size, saved; anything else is an
        // error, which saves no cell (a rerun retries it from the partial checkpoint).
        let status = match trainer.run(cfg.train.steps, run) {
            Ok(()) => Outcome::Ok,
            Err(e @ (nerf::NerfError::Diverged { .. } | nerf::NerfError::Collapsed { .. })) => {
                Outcome::Stopped(e.to_string())
            }
            Err(nerf::NerfError::Stopped { step }) => {
                bars.suspend(|| eprintln!("cell {id}: stopped at step {step}, partial checkpoint saved"));
                return Err(crate::runtime::stop::Stopped.into());
            }
            Err(e) => return Err(e.into()),
        };
        Ok((trainer, status, before_s))
    }

    /// Runs one job on one scene and writes its cell file (and, for a dense size, its model,
    /// which the pruned jobs start from); a pretraining writes its model and no row (`None`).
    ///
    /// # Errors
    /// A pruned job whose dense model has not been trained, or a file that cannot be written.
    pub fn run_job(
        &self,
        scene: &SweepScene,
        job: &Job,
        bars: &indicatif::MultiProgress,
    ) -> Result<Option<CapacityRow>> {
        let id = Self::cell_id(&scene.name, job);
        // One writer per cell: a second process (a hand-run duplicate, a task given the same
        // cell twice) is refused while this one lives; finished meanwhile, it is not redone.
        let _lock = crate::runtime::lock::acquire(&self.lock_file(&id), &format!("capacity cell {id}"))?;
        if self.is_done(scene, job)? {
            return Ok(None);
        }
        if let Job::Pretrain(size) = job {
            let cfg = self.pretrain_config(size)?;
            let t0 = Instant::now();
            let (trainer, status, before_s) = self.train_dense(&id, cfg, &scene.scenes.train, bars)?;
            trainer.checkpoint().save(&self.model_file(&id))?;
            let rec = Pretrained {
                config_hash: self.hash(job, &scene.name)?,
                scene_fingerprint: scene.fingerprint.clone(),
                steps: trainer.step,
                train_s: before_s + t0.elapsed().as_secs_f64(),
                status,
            };
            write_atomic(
                &self.pretrained_file(&id),
                serde_json::to_string_pretty(&rec)?.as_bytes(),
            )?;
            self.remove_partial(&id);
            return Ok(None);
        }
        let t0 = Instant::now();
        // Training seconds spent before an interruption this run resumed from.
        let mut spent_before = 0.0;
        let mut trained_steps = 0;
        // Under a work budget, why the pretraining a pruned cell starts from did not finish.
        let mut failed_pretraining: Option<String> = None;
        let (model, cfg, status, kind, from, target) = match job {
            Job::Dense(size) => {
                let cfg = self.config(size)?;
                let (trainer, status, before_s) = self.train_dense(&id, cfg, &scene.scenes.train, bars)?;
                trainer.checkpoint().save(&self.model_file(&id))?;
                self.remove_partial(&id);
                spent_before = before_s;
                trained_steps = trainer.step;
                (trainer.model, cfg, status, Kind::Dense, String::new(), 0.0)
            }
            Job::Pretrain(_) => unreachable!("handled above"),
            Job::Pruned(p) => {
                let (from, pre) = if self.work_macs.is_some() {
                    let from = Self::cell_id(&scene.name, &Job::Pretrain(p.from));
                    let Some((pre, pre_s, pre_status)) = self.pretrained(scene, &p.from)? else {
                        bail!("pruned cell {id} needs the pretraining {from} (run the dense phase first)");
                    };
                    if !pre_status.is_ok() {
                        failed_pretraining = Some(pre_status.to_string());
                    }
                    spent_before = pre_s;
                    trained_steps = pre.step;
                    (from, pre)
                } else {
                    let from = Self::cell_id(&scene.name, &Job::Dense(p.from));
                    let path = self.model_file(&from);
                    if !path.is_file() {
                        bail!(
                            "pruned cell {id} needs the dense model {} (run the dense sizes first)",
                            path.display()
                        );
                    }
                    (from, nerf::Checkpoint::load(&path)?)
                };
                let mut rc = ReplayConfig::for_preset(self.preset);
                rc.nerf = pre.config;
                rc.time_scale = pre.config.train.steps as f64 / PAPER_PRETRAIN_STEPS as f64;
                if self.work_macs.is_some() {
                    // Both methods retrain for the same steps (their paper lengths are 20k
                    // and 30k), so pretraining and retraining spend the budget.
                    let retrain = (pre.step as f64 * RETRAIN_FRACTION).round().max(1.0);
                    let paper = crate::replay::cell::paper_checkpoints(p.method)
                        .last()
                        .copied()
                        .unwrap_or(1);
                    rc.retrain_scale = Some(retrain / paper as f64);
                    trained_steps += retrain as usize;
                }
                rc.eval_views = self.eval_views;
                // Only the retrained model is scored (below, on the sweep's test views);
                // no trajectory is kept, and no views are rendered twice.
                rc.no_eval = true;
                let spec = crate::replay::study::cell(
                    crate::replay::record::Table::Capacity,
                    Network::Both,
                    p.method,
                    p.sparsity,
                    p.sparsity,
                    pre.config.train.seed,
                );
                if let Some(why) = failed_pretraining {
                    // Nothing to prune: the row says why, the budget bought no model; only
                    // the pretraining's work was spent.
                    trained_steps = pre.step;
                    let status = Outcome::Stopped(format!("pretraining: {why}"));
                    (pre.model, pre.config, status, Kind::pruned(p.method), from, p.sparsity)
                } else {
                    let out = run_cell(&spec, &rc, &pre, &scene.scenes, bars, None)?;
                    let status = if out.result.message.is_empty() {
                        Outcome::Ok
                    } else {
                        Outcome::Stopped(out.result.message.clone())
                    };
                    // Kept so that `--retime` can render it again.
                    out.checkpoint.save(&self.model_file(&id))?;
                    let model = out.checkpoint.model;
                    (model, pre.config, status, Kind::pruned(p.method), from, p.sparsity)
                }
            }
        };
        let train_s = spent_before + t0.elapsed().as_secs_f64();
        let (psnr_test, ssim_test, render_ms) = if status.is_ok() {
            self.score(&model, &cfg.render, &scene.scenes.test)
        } else {
            (f64::NAN, f64::NAN, f64::NAN)
        };
        let c = crate::bridge::pruning::cost(&model, cfg.render.n_coarse, cfg.render.n_fine);
        let pixels = scene.scenes.test.pixels() as u64;
        let params = model.coarse.params.len() + model.fine.params.len();
        let row = CapacityRow {
            scene: scene.name.clone(),
            cell: id.clone(),
            width: cfg.field.width,
            depth: cfg.field.depth,
            n_coarse: cfg.render.n_coarse,
            n_fine: cfg.render.n_fine,
            seed: cfg.train.seed,
            steps: cfg.train.steps,
            rays_per_step: cfg.train.rays_per_step,
            kind,
            from,
            target_sparsity: target,
            params,
            nonzero_params: c.nonzero_params,
            macs_per_image: c.dense_macs_per_ray * pixels,
            nonzero_macs_per_image: c.nonzero_macs_per_ray * pixels,
            psnr_test,
            ssim_test,
            train_s,
            train_macs: train_macs(trained_steps, cfg.train.rays_per_step, &c),
            render_ms,
            threads: rayon::current_num_threads(),
            render_threads: rayon::current_num_threads(),
            status,
            work_budget: self.work_macs,
        };
        self.write_cell(scene, job, &row)?;
        Ok(Some(row))
    }

    /// Writes `row` as the cell file of `job` on `scene`, atomically.
    pub(super) fn write_cell(&self, scene: &SweepScene, job: &Job, row: &CapacityRow) -> Result<()> {
        let file = CellFile {
            config_hash: self.hash(job, &scene.name)?,
            scene_fingerprint: Some(scene.fingerprint.clone()),
            row: row.clone(),
        };
        write_atomic(
            &self.cell_file(&row.cell),
            serde_json::to_string_pretty(&file)?.as_bytes(),
        )?;
        Ok(())
    }
}
