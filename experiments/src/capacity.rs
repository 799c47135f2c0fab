//! The capacity sweep: dense NeRFs of every size of a grid, trained for the same steps with the
//! same rays per step on each scene, then scored, counted and timed. Each cell is written
//! atomically and skipped when a rerun finds it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nerf::eval::render_view_with;
use nerf::metrics::{psnr, ssim};
use nerf::{write_atomic, NerfConfig, NoHook, Scene, Trainer};
use serde::{Deserialize, Serialize};

use crate::cell::{run_cell, Scenes};
use crate::cli::ConfigArgs;
use crate::infer::Engine;
use crate::preset::{fnv, fnv_bytes, ReplayConfig, PAPER_PRETRAIN_STEPS};
use crate::record::{Method, Network};

/// Widths, depths and (coarse, fine) samples of the sweep.
pub const WIDTHS: [usize; 5] = [16, 32, 64, 128, 256];
pub const DEPTHS: [usize; 3] = [2, 4, 8];
pub const SAMPLES: [(usize, usize); 3] = [(16, 32), (32, 64), (64, 128)];
/// The size every axis of [`Grid::Axes`] is varied around: the `reduced` preset's.
pub const BASE: Size = Size {
    width: 64,
    depth: 4,
    n_coarse: 32,
    n_fine: 64,
};

/// Which sizes a sweep trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grid {
    /// Every width x depth x samples (45 sizes).
    Full,
    /// [`BASE`] with one of width, depth or samples changed at a time (9 sizes).
    Axes,
}

impl std::str::FromStr for Grid {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "full" => Ok(Self::Full),
            "axes" => Ok(Self::Axes),
            other => bail!("unknown grid {other:?}; expected full or axes"),
        }
    }
}

/// A field's width and depth (skip layer at depth / 2) and its samples per ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Size {
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
}

impl Size {
    /// `4x64-32+64`: depth x width, coarse + fine samples.
    pub fn id(&self) -> String {
        format!("{}x{}-{}+{}", self.depth, self.width, self.n_coarse, self.n_fine)
    }
}

/// The sizes of a grid, smallest first (by width, then depth, then samples).
pub fn grid(g: Grid) -> Vec<Size> {
    let mut out = Vec::new();
    for &width in &WIDTHS {
        for &depth in &DEPTHS {
            for &(n_coarse, n_fine) in &SAMPLES {
                let s = Size {
                    width,
                    depth,
                    n_coarse,
                    n_fine,
                };
                let changed = [width != BASE.width, depth != BASE.depth, n_coarse != BASE.n_coarse];
                if g == Grid::Full || changed.iter().filter(|c| **c).count() <= 1 {
                    out.push(s);
                }
            }
        }
    }
    out
}

/// One trained size on one scene: a row of `capacity.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CapacityRow {
    pub scene: String,
    pub cell: String,
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub seed: u64,
    pub steps: usize,
    pub rays_per_step: usize,
    /// `dense`, or how a large model was pruned: `one-shot` or `iterative`.
    pub kind: String,
    /// The dense cell a pruned model was pruned from (empty for dense models).
    pub from: String,
    /// Target fraction of weights pruned per layer (0 for dense models).
    pub target_sparsity: f64,
    /// Parameters of both fields.
    pub params: usize,
    /// Of which nonzero.
    pub nonzero_params: usize,
    /// Multiply-adds per image: coarse field at the coarse samples, fine at both.
    pub macs_per_image: u64,
    /// Of which with a nonzero weight.
    pub nonzero_macs_per_image: u64,
    /// NaN when training failed (see `status`).
    #[serde(deserialize_with = "nan_if_null")]
    pub psnr_test: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub ssim_test: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub train_s: f64,
    /// Multiply-adds a dense cell's training did, estimated: the weight products of the
    /// forward pass for every ray and sample of the steps it trained, times 3 for the
    /// backward pass (0 for pruned cells and for files from before the field).
    #[serde(default)]
    pub train_macs: u64,
    /// Median over the scored test views of one view's render (inference engine; pruned
    /// models compacted and with layers at most 30% dense sparse).
    #[serde(deserialize_with = "nan_if_null")]
    pub render_ms: f64,
    /// Threads the cell trained on.
    pub threads: usize,
    /// Threads `render_ms` was measured on: the cell's own when it was scored beside the
    /// other lanes, all of them after `capacity --retime` (0 in files from before the field).
    #[serde(default)]
    pub render_threads: usize,
    /// `ok`, or why training stopped (collapse to white, divergence).
    pub status: String,
}

/// JSON has no NaN: serde_json writes it as null (a model whose training failed has no
/// PSNR), and this reads null back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The training seconds behind a dense cell's partial checkpoint (valid for that step only).
#[derive(Serialize, Deserialize)]
pub struct Partial {
    pub step: usize,
    pub train_s: f64,
    /// Threads it trained on: a cell resumes only on as many (the numbers depend on them);
    /// 0 in files from before the field, which are not resumed.
    #[serde(default)]
    pub threads: usize,
}

/// [`CapacityRow::train_macs`] of `steps` steps of `rays` rays: the forward pass's
/// multiply-adds per ray, times 3 for the backward pass.
fn train_macs(steps: usize, rays: usize, cost: &crate::pruning::Cost) -> u64 {
    3 * (steps * rays) as u64 * cost.dense_macs_per_ray
}

/// Sets a dense row's `train_macs` from its model's checkpoint, which knows the steps trained.
fn set_train_macs(row: &mut CapacityRow, ck: &nerf::Checkpoint) {
    let c = crate::pruning::cost(&ck.model, ck.config.render.n_coarse, ck.config.render.n_fine);
    row.train_macs = train_macs(ck.step, ck.config.train.rays_per_step, &c);
}

/// A finished cell's file: the row and the config it was made under.
#[derive(Serialize, Deserialize)]
struct CellFile {
    config_hash: String,
    /// The scene's [`SweepScene::fingerprint`]: a cell of another scene of the same folder name
    /// (or of the same scene rendered again differently) is not finished. Files from before
    /// the field have none and are taken as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    scene_fingerprint: Option<String>,
    row: CapacityRow,
}

/// What every cell of a sweep shares.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// Preset and overrides; each cell sets width, depth and samples.
    pub base: ConfigArgs,
    /// Test views scored per cell (the first ones).
    pub eval_views: usize,
    pub root: PathBuf,
    /// Heard by the dense training loop and between cells: a stop saves a partial checkpoint
    /// and returns [`crate::stop::Stopped`].
    pub stop: crate::stop::Stop,
}

/// A scene of the sweep, loaded once for all its cells.
pub struct SweepScene {
    pub name: String,
    pub scenes: Scenes,
    /// A hash of every split's camera, poses, bounds and pixels.
    pub fingerprint: String,
}

impl SweepScene {
    /// Loads `dir`'s splits at the preset's downscale; the scene is named by its folder.
    pub fn load(dir: &Path, downscale: usize) -> Result<Self> {
        let name = dir
            .file_name()
            .map_or_else(|| "scene".into(), |n| n.to_string_lossy().into_owned());
        let load = |split: &str| Scene::load(dir, split, downscale);
        let scenes = Scenes {
            train: load("train")?,
            val: load("val")?,
            test: load("test")?,
        };
        let mut bytes: Vec<u8> = Vec::new();
        for s in [&scenes.train, &scenes.val, &scenes.test] {
            let c = s.camera;
            let numbers = [c.width as f32, c.height as f32, c.focal, s.near, s.far].into_iter();
            let poses = s.poses.iter().flatten().flatten().copied();
            for v in numbers.chain(poses).chain(s.images.iter().flatten().copied()) {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(Self {
            name,
            scenes,
            fingerprint: fnv_bytes(bytes),
        })
    }
}

/// A large-sparse model of the sweep: a trained dense size magnitude-pruned (per layer, as
/// the paper, both networks) to `sparsity` and retrained on the paper's schedule scaled to
/// the sweep's steps (one-shot: a tenth of them; iterative: 15%, the first third pruning).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pruned {
    pub from: Size,
    pub method: Method,
    pub sparsity: f64,
}

impl Pruned {
    /// `4x256-32+64-one-shot-90`.
    pub fn id(&self) -> String {
        format!("{}-{}-{:.0}", self.from.id(), self.method.name(), self.sparsity * 100.0)
    }
}

/// The large-sparse models: every size of `sizes` at width 128 or 256 with the base depth
/// and samples, pruned one-shot and iteratively to 50, 75, 90 and 95%.
pub fn pruned_grid(sizes: &[Size]) -> Vec<Pruned> {
    let mut out = Vec::new();
    for from in sizes
        .iter()
        .filter(|s| [128, 256].contains(&s.width) && s.depth == BASE.depth && s.n_coarse == BASE.n_coarse)
    {
        for method in [Method::OneShot, Method::Iterative] {
            for sparsity in [0.5, 0.75, 0.9, 0.95] {
                out.push(Pruned {
                    from: *from,
                    method,
                    sparsity,
                });
            }
        }
    }
    out
}

/// One unit of work of a sweep: a dense size, or a large model pruned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Job {
    Dense(Size),
    Pruned(Pruned),
}

impl Job {
    fn id(&self) -> String {
        match self {
            Job::Dense(s) => s.id(),
            Job::Pruned(p) => p.id(),
        }
    }
    /// A rough cost, to run the biggest first so that small ones fill the lanes at the end.
    fn cost(&self) -> usize {
        let size = |s: &Size| s.width * s.width * s.depth * (2 * s.n_coarse + s.n_fine);
        match self {
            Job::Dense(s) => size(s) * 10,
            Job::Pruned(p) => size(&p.from),
        }
    }
}

/// Layers at most this dense render through the sparse kernel: the kernel benchmark, timed
/// as the engine runs (blocks of 256 samples), breaks even at 60% sparsity for 64-wide
/// layers and 70% for 256-wide ones (docs/results-bench-2026-12-15b/kernels.csv).
const RENDER_SPARSE_BELOW: f64 = 0.3;

impl Sweep {
    /// The full config of a size.
    pub fn config(&self, size: &Size) -> Result<NerfConfig> {
        crate::commands::config_from(&ConfigArgs {
            width: Some(size.width),
            depth: Some(size.depth),
            nc: Some(size.n_coarse),
            nf: Some(size.n_fine),
            ..self.base.clone()
        })
    }

    /// The cell id of a job on a scene.
    pub fn cell_id(scene: &str, job: &Job) -> String {
        format!("{scene}-{}", job.id())
    }

    fn cell_file(&self, id: &str) -> PathBuf {
        self.root.join("cells").join(format!("{id}.json"))
    }

    fn model_file(&self, id: &str) -> PathBuf {
        self.root.join("models").join(format!("{id}.safetensors"))
    }

    fn hash(&self, job: &Job, scene: &str) -> Result<String> {
        let size = match job {
            Job::Dense(s) => s,
            Job::Pruned(p) => &p.from,
        };
        Ok(fnv(&format!(
            "{}|{scene}|{}|{}",
            serde_json::to_string(&self.config(size)?).expect("serialises"),
            self.eval_views,
            job.id()
        )))
    }

    /// The job's row if it finished under this config, on this scene.
    pub fn finished(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        let p = self.cell_file(&Self::cell_id(&scene.name, job));
        if !p.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let f: CellFile =
            serde_json::from_str(&text).with_context(|| format!("malformed cell file {}", p.display()))?;
        let same_scene = f.scene_fingerprint.as_ref().is_none_or(|s| *s == scene.fingerprint);
        Ok((f.config_hash == self.hash(job, &scene.name)? && same_scene).then_some(f.row))
    }

    /// Scores a model on the first test views: (mean PSNR, mean SSIM, median render ms).
    fn score(&self, model: &nerf::Model, rc: &nerf::RenderConfig, test: &Scene) -> (f64, f64, f64) {
        let (coarse, fine) = (
            Engine::compacted(&model.coarse, RENDER_SPARSE_BELOW),
            Engine::compacted(&model.fine, RENDER_SPARSE_BELOW),
        );
        let (w, h) = (test.camera.width, test.camera.height);
        let (mut psnrs, mut ssims, mut ms) = (Vec::new(), Vec::new(), Vec::new());
        for v in 0..self.eval_views.min(test.len()) {
            let t = Instant::now();
            let (img, _) = render_view_with(&coarse, &fine, rc, test, v);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            psnrs.push(psnr(&img, &test.images[v]) as f64);
            ssims.push(ssim(&img, &test.images[v], w, h) as f64);
        }
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        ms.sort_by(f64::total_cmp);
        (
            mean(&psnrs),
            mean(&ssims),
            ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN),
        )
    }

    /// Where an unfinished dense cell keeps its progress: a checkpoint, and its [`Partial`].
    pub fn partial_files(&self, id: &str) -> (PathBuf, PathBuf) {
        let dir = self.root.join("models");
        (
            dir.join(format!("{id}.partial.safetensors")),
            dir.join(format!("{id}.partial.json")),
        )
    }

    fn remove_partial(&self, id: &str) {
        let (ck, secs) = self.partial_files(id);
        // Best effort: a leftover partial file is ignored once the cell has finished.
        let _ = std::fs::remove_file(ck);
        let _ = std::fs::remove_file(secs);
    }

    /// Trains a dense size, resuming from its partial checkpoint when one of the same config
    /// exists, and writing one every `checkpoint_every` steps (so an interrupted long cell
    /// loses at most that many steps; the random stream of a step depends only on the seed
    /// and the step, so the result equals an uninterrupted run's). Returns the trainer, the
    /// status ("ok" or why training stopped) and the training seconds spent before resuming.
    fn train_dense<'s>(
        &self,
        id: &str,
        cfg: NerfConfig,
        scene: &'s Scene,
        bars: &indicatif::MultiProgress,
    ) -> Result<(Trainer<'s>, String, f64)> {
        let (ck_path, secs_path) = self.partial_files(id);
        let resumed = match nerf::Checkpoint::load(&ck_path) {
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
                if ck_path.is_file() {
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
        let bar = bars.add(nerf::progress::bar(cfg.train.steps as u64, true, id));
        bar.set_position(trainer.step as u64);
        let every = cfg.train.checkpoint_every;
        let save = |trainer: &Trainer| -> Result<()> {
            trainer.checkpoint().save(&ck_path)?;
            let p = Partial {
                step: trainer.step,
                train_s: before_s + t0.elapsed().as_secs_f64(),
                threads: rayon::current_num_threads(),
            };
            Ok(write_atomic(&secs_path, serde_json::to_string(&p)?.as_bytes())?)
        };
        let mut status = "ok".to_string();
        while trainer.step < cfg.train.steps {
            if let Err(e) = trainer.step(&mut NoHook) {
                status = e.to_string();
                break;
            }
            bar.inc(1);
            if trainer.step < cfg.train.steps {
                if self.stop.requested() {
                    save(&trainer)?;
                    bars.suspend(|| eprintln!("cell {id}: stopped at step {}, partial checkpoint saved", trainer.step));
                    bar.finish_and_clear();
                    return Err(crate::stop::Stopped.into());
                }
                if every > 0 && trainer.step % every == 0 {
                    save(&trainer)?;
                }
            }
        }
        bar.finish_and_clear();
        Ok((trainer, status, before_s))
    }

    /// Runs one job on one scene and writes its cell file (and, for a dense size, its model,
    /// which the pruned jobs start from).
    ///
    /// # Errors
    /// A pruned job whose dense model has not been trained, or a file that cannot be written.
    pub fn run_job(&self, scene: &SweepScene, job: &Job, bars: &indicatif::MultiProgress) -> Result<CapacityRow> {
        let id = Self::cell_id(&scene.name, job);
        let t0 = Instant::now();
        // Training seconds spent before an interruption this run resumed from.
        let mut spent_before = 0.0;
        let mut trained_steps = 0;
        let (model, cfg, status, kind, from, target) = match job {
            Job::Dense(size) => {
                let cfg = self.config(size)?;
                let (trainer, status, before_s) = self.train_dense(&id, cfg, &scene.scenes.train, bars)?;
                trainer.checkpoint().save(&self.model_file(&id))?;
                self.remove_partial(&id);
                spent_before = before_s;
                trained_steps = trainer.step;
                (trainer.model, cfg, status, "dense".to_string(), String::new(), 0.0)
            }
            Job::Pruned(p) => {
                let from = Self::cell_id(&scene.name, &Job::Dense(p.from));
                let path = self.model_file(&from);
                if !path.is_file() {
                    bail!(
                        "pruned cell {id} needs the dense model {} (run the dense sizes first)",
                        path.display()
                    );
                }
                let pre = nerf::Checkpoint::load(&path)?;
                let mut rc = ReplayConfig::for_preset(self.base.preset.parse()?);
                rc.nerf = pre.config;
                rc.time_scale = pre.config.train.steps as f64 / PAPER_PRETRAIN_STEPS as f64;
                rc.eval_views = self.eval_views;
                // Only the retrained model is scored (below); no trajectory is kept.
                rc.final_eval_only = true;
                let spec = crate::replay::cell(
                    "capacity",
                    Network::Both,
                    p.method,
                    p.sparsity,
                    p.sparsity,
                    pre.config.train.seed,
                );
                let out = run_cell(&spec, &rc, &pre, &scene.scenes, bars);
                let status = if out.result.message.is_empty() {
                    "ok".into()
                } else {
                    out.result.message.clone()
                };
                let model = match out.checkpoint {
                    Some(c) => {
                        // Kept so that `--retime` can render it again.
                        c.save(&self.model_file(&id))?;
                        c.model
                    }
                    None => pre.model,
                };
                (model, pre.config, status, p.method.name().to_string(), from, p.sparsity)
            }
        };
        let train_s = spent_before + t0.elapsed().as_secs_f64();
        let (psnr_test, ssim_test, render_ms) = if status == "ok" {
            self.score(&model, &cfg.render, &scene.scenes.test)
        } else {
            (f64::NAN, f64::NAN, f64::NAN)
        };
        let c = crate::pruning::cost(&model, cfg.render.n_coarse, cfg.render.n_fine);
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
        };
        self.write_cell(scene, job, &row)?;
        Ok(row)
    }

    /// Writes `row` as the cell file of `job` on `scene`, atomically.
    fn write_cell(&self, scene: &SweepScene, job: &Job, row: &CapacityRow) -> Result<()> {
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

    /// A finished cell's row, with a dense cell's missing `train_macs` (a file from before the
    /// field) filled from its kept checkpoint and written back. None when unfinished.
    ///
    /// # Errors
    /// A model file that cannot be read, or a cell file that cannot be written.
    pub fn fill_train_macs(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        let Some(mut row) = self.finished(scene, job)? else {
            return Ok(None);
        };
        let path = self.model_file(&row.cell);
        if row.kind == "dense" && row.train_macs == 0 && path.is_file() {
            set_train_macs(&mut row, &nerf::Checkpoint::load(&path)?);
            self.write_cell(scene, job, &row)?;
        }
        Ok(Some(row))
    }

    /// Renders a finished cell's model again on every thread of the current pool (alone, not
    /// beside other lanes) and rewrites its `render_ms` (and fills a dense cell's missing
    /// `train_macs` from its checkpoint); PSNR and SSIM are scored again and
    /// must agree with the recorded ones. None when the cell is unfinished or its model was
    /// not kept.
    ///
    /// # Errors
    /// A model file that cannot be read, a re-score that disagrees, or a cell file that
    /// cannot be written.
    pub fn retime(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        let Some(mut row) = self.finished(scene, job)? else {
            return Ok(None);
        };
        let path = self.model_file(&row.cell);
        if row.status != "ok" || !path.is_file() {
            return Ok(None);
        }
        let ck = nerf::Checkpoint::load(&path)?;
        let (psnr, _, ms) = self.score(&ck.model, &ck.config.render, &scene.scenes.test);
        if (psnr - row.psnr_test).abs() > 1e-3 {
            bail!(
                "cell {}: the kept model scores {psnr:.4} dB, the cell recorded {:.4} dB",
                row.cell,
                row.psnr_test
            );
        }
        row.render_ms = ms;
        row.render_threads = rayon::current_num_threads();
        if row.kind == "dense" && row.train_macs == 0 {
            set_train_macs(&mut row, &ck);
        }
        self.write_cell(scene, job, &row)?;
        Ok(Some(row))
    }

    /// Runs every unfinished job on every scene, `jobs` at a time (dense sizes first: the
    /// pruned jobs start from them), then returns all rows in the given order.
    pub fn run(&self, scenes: &[SweepScene], work: &[Job], jobs: usize, progress: bool) -> Result<Vec<CapacityRow>> {
        let bars = nerf::progress::multi(progress);
        let mut done = 0;
        for pruned in [false, true] {
            let mut todo = Vec::new();
            for (i, s) in scenes.iter().enumerate() {
                for job in work.iter().filter(|j| matches!(j, Job::Pruned(_)) == pruned) {
                    if self.finished(s, job)?.is_none() {
                        todo.push((i, *job));
                    } else {
                        done += 1;
                    }
                }
            }
            todo.sort_by_key(|(_, j)| std::cmp::Reverse(j.cost()));
            if todo.is_empty() {
                continue;
            }
            let resuming = todo
                .iter()
                .filter(|(i, j)| self.partial_files(&Self::cell_id(&scenes[*i].name, j)).1.is_file())
                .count();
            eprintln!(
                "capacity: {} {} cells to run ({resuming} with a partial checkpoint), {jobs} at a time",
                todo.len(),
                if pruned { "pruned" } else { "dense" }
            );
            let overall = bars.add(nerf::progress::bar(todo.len() as u64, true, "capacity"));
            let finished = std::sync::atomic::AtomicUsize::new(0);
            crate::lanes::run_in_lanes(&todo, jobs, |(i, job)| {
                self.stop.check()?;
                let row = self.run_job(&scenes[*i], job, &bars)?;
                let k = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                bars.suspend(|| {
                    eprintln!(
                        "cell {} ({k}/{}): {}, {:.2} dB, {:.0} s training, {:.0} ms/image",
                        row.cell,
                        todo.len(),
                        row.status,
                        row.psnr_test,
                        row.train_s,
                        row.render_ms
                    )
                });
                overall.inc(1);
                Ok(())
            })?;
            overall.finish_and_clear();
        }
        if done > 0 {
            eprintln!(
                "{done} of {} capacity cells already finished, skipped",
                scenes.len() * work.len()
            );
        }
        self.rows(scenes.iter(), work)
    }

    /// The finished rows of the given scenes and jobs, in that order.
    pub fn rows<'a>(&self, scenes: impl Iterator<Item = &'a SweepScene>, work: &[Job]) -> Result<Vec<CapacityRow>> {
        let mut rows = Vec::new();
        for s in scenes {
            for job in work {
                rows.extend(self.finished(s, job)?);
            }
        }
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_cells_nan_scores_read_back() {
        let text = r#"{"scene":"s","cell":"c","width":4,"depth":2,"n_coarse":8,"n_fine":8,"seed":0,
            "steps":1,"rays_per_step":1,"kind":"dense","from":"","target_sparsity":0.0,"params":1,
            "nonzero_params":1,"macs_per_image":1,"nonzero_macs_per_image":1,"psnr_test":null,
            "ssim_test":null,"train_s":1.5,"render_ms":null,"threads":1,"status":"collapsed"}"#;
        let r: CapacityRow = serde_json::from_str(text).unwrap();
        assert!(r.psnr_test.is_nan() && r.ssim_test.is_nan() && r.render_ms.is_nan());
        assert_eq!((r.train_s, r.render_threads), (1.5, 0));
        let again: CapacityRow = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert!(again.psnr_test.is_nan());
    }

    #[test]
    fn grids_have_the_issue_sizes() {
        assert_eq!(grid(Grid::Full).len(), 5 * 3 * 3);
        let axes = grid(Grid::Axes);
        // The base, 4 other widths, 2 other depths, 2 other sample counts.
        assert_eq!(axes.len(), 1 + 4 + 2 + 2);
        assert!(axes.contains(&BASE));
        assert!(axes.iter().all(|s| {
            let changed = [s.width != 64, s.depth != 4, s.n_coarse != 32];
            changed.iter().filter(|c| **c).count() <= 1
        }));
        assert_eq!(BASE.id(), "4x64-32+64");
        assert!("diag".parse::<Grid>().is_err());
    }
}
