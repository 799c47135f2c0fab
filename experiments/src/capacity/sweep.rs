//! The capacity sweep: dense NeRFs of every size of a grid, trained for the same steps with the
//! same rays per step on each scene, then scored, counted and timed. Each cell is written
//! atomically and skipped when a rerun finds it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use nerf::eval::render_view_with;
use nerf::metrics::{psnr, ssim};
use nerf::{NerfConfig, Overrides, Preset, Scene};
use serde::{Deserialize, Serialize};

use crate::capacity::{CapacityRow, Job, Size};
use crate::engine::infer::Engine;
use crate::replay::cell::Scenes;
use crate::runtime::hash::{fnv, fnv_bytes};

/// A finished cell's file: the row and the config it was made under.
#[derive(Serialize, Deserialize)]
pub(super) struct CellFile {
    pub(super) config_hash: String,
    /// The scene's [`SweepScene::fingerprint`]: a cell of another scene of the same folder name
    /// (or of the same scene rendered again differently) is not finished. Files from before
    /// the field have none and are taken as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) scene_fingerprint: Option<String>,
    pub(super) row: CapacityRow,
}

/// What every cell of a sweep shares.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The preset every cell starts from.
    pub preset: Preset,
    /// The user's overrides of it; each cell sets width, depth and samples.
    pub base: Overrides,
    /// Test views scored per cell (the first ones).
    pub eval_views: usize,
    pub root: PathBuf,
    /// Heard by the dense training loop and between cells: a stop saves a partial checkpoint
    /// and returns [`crate::runtime::stop::Stopped`].
    pub stop: crate::runtime::stop::Stop,
    /// Training multiply-adds per cell (`--work`): every size gets the same training work, its
    /// steps set inversely to its cost per step (the learning-rate decay follows each cell's
    /// own length); a large-sparse cell spends it on pretraining and retraining together.
    /// `None`: every size trains for the preset's steps.
    pub work_macs: Option<f64>,
}

/// Under a work budget, a pruned cell retrains for this fraction of its pretraining (both
/// methods: the paper's iterative 30k of 200k steps; one-shot gets as long, so that the two
/// spend equal work).
pub const RETRAIN_FRACTION: f64 = 0.15;

/// Training multiply-adds of one step of `cfg`: the forward pass of both fields over every
/// sample (coarse at `n_coarse`, fine at `n_coarse + n_fine`), times 3 for the backward pass
/// ([`CapacityRow::train_macs`]'s convention).
pub fn train_macs_per_step(cfg: &NerfConfig) -> f64 {
    let samples = 2 * cfg.render.n_coarse + cfg.render.n_fine;
    3.0 * (cfg.train.rays_per_step * samples * cfg.field.macs_per_sample()) as f64
}

/// The steps `macs` training multiply-adds buy at `cfg`'s cost per step (at least 1).
pub fn steps_for(macs: f64, cfg: &NerfConfig) -> usize {
    ((macs / train_macs_per_step(cfg)).round() as usize).max(1)
}

/// `base` with a size's width, depth and samples.
fn size_args(base: &Overrides, size: &Size) -> Overrides {
    Overrides {
        width: Some(size.width),
        depth: Some(size.depth),
        nc: Some(size.n_coarse),
        nf: Some(size.n_fine),
        ..base.clone()
    }
}

/// The steps `macs` training multiply-adds buy `size` on `preset` with `base`'s rays.
pub fn steps_under(preset: Preset, base: &Overrides, size: &Size, macs: f64) -> Result<usize> {
    anyhow::ensure!(
        macs.is_finite() && macs > 0.0,
        "--work must be a positive number of multiply-adds, not {macs}"
    );
    Ok(steps_for(macs, &preset.with(&size_args(base, size))?))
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

impl Sweep {
    /// The full config of a size: under a work budget, trained for the steps it buys.
    pub fn config(&self, size: &Size) -> Result<NerfConfig> {
        self.config_for(size, self.work_macs)
    }

    /// The config of the pretraining a large size's pruned cells start from: the preset's
    /// dense cell, or under a work budget the steps that leave `RETRAIN_FRACTION` of them
    /// for retraining within the budget.
    pub fn pretrain_config(&self, size: &Size) -> Result<NerfConfig> {
        self.config_for(size, self.work_macs.map(|w| w / (1.0 + RETRAIN_FRACTION)))
    }

    fn config_for(&self, size: &Size, macs: Option<f64>) -> Result<NerfConfig> {
        let args = size_args(&self.base, size);
        match macs {
            None => Ok(self.preset.with(&args)?),
            Some(m) => {
                let mut cfg = self.preset.with(&Overrides {
                    steps: Some(steps_under(self.preset, &self.base, size, m)?),
                    ..args
                })?;
                // No collapse check: at equal work a size that has not left the all-white
                // image by its check is slow, not broken (a small budget buys a wide field
                // a few dozen steps), and its PSNR at the end of its work is the answer.
                cfg.train.collapse_check_step = 0;
                Ok(cfg)
            }
        }
    }

    /// The cell id of a job on a scene.
    pub fn cell_id(scene: &str, job: &Job) -> String {
        format!("{scene}-{}", job.id())
    }

    pub(super) fn cell_file(&self, id: &str) -> PathBuf {
        self.root.join("cells").join(format!("{id}.json"))
    }

    /// The lock of a cell (or pretraining) while a process runs it.
    pub fn lock_file(&self, id: &str) -> PathBuf {
        self.root.join("cells").join(format!("{id}.lock"))
    }

    pub(super) fn model_file(&self, id: &str) -> PathBuf {
        self.root.join("models").join(format!("{id}.safetensors"))
    }

    pub(super) fn hash(&self, job: &Job, scene: &str) -> Result<String> {
        let cfg = match job {
            Job::Dense(s) => self.config(s)?,
            Job::Pruned(p) => self.pretrain_config(&p.from)?,
            Job::Pretrain(s) => self.pretrain_config(s)?,
        };
        Ok(fnv(&format!(
            "{}|{scene}|{}|{}",
            serde_json::to_string(&cfg).expect("serialises"),
            self.eval_views,
            job.id()
        )))
    }

    /// Whether the job is done: its row finished, or for a pretraining its model kept.
    pub fn is_done(&self, scene: &SweepScene, job: &Job) -> Result<bool> {
        if !matches!(job, Job::Pretrain(_)) {
            let p = self.cell_file(&Self::cell_id(&scene.name, job));
            crate::runtime::damaged::set_aside_if_damaged::<CellFile>(&p)?;
        }
        match job {
            Job::Pretrain(s) => Ok(self.pretrained(scene, s)?.is_some()),
            _ => Ok(self.finished(scene, job)?.is_some()),
        }
    }

    /// The job's row if it finished under this config, on this scene (never for a pretraining,
    /// which makes no row).
    pub fn finished(&self, scene: &SweepScene, job: &Job) -> Result<Option<CapacityRow>> {
        if matches!(job, Job::Pretrain(_)) {
            return Ok(None);
        }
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
    pub(super) fn score(&self, model: &nerf::Model, rc: &nerf::RenderConfig, test: &Scene) -> (f64, f64, f64) {
        let (coarse, fine) = (
            Engine::compacted(&model.coarse, crate::engine::infer::EVAL_SPARSE_BELOW),
            Engine::compacted(&model.fine, crate::engine::infer::EVAL_SPARSE_BELOW),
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

    /// Runs every unfinished job on every scene, `jobs` at a time (dense sizes first: the
    /// pruned jobs start from them), then returns all rows in the given order.
    pub fn run(&self, scenes: &[SweepScene], work: &[Job], jobs: usize, progress: bool) -> Result<Vec<CapacityRow>> {
        let pairs: Vec<(usize, Job)> = (0..scenes.len())
            .flat_map(|i| work.iter().map(move |j| (i, *j)))
            .collect();
        self.run_pairs(scenes, &pairs, jobs, progress)?;
        self.rows(scenes.iter(), work)
    }

    /// Runs every unfinished (scene index, job) pair, `jobs` at a time, dense and pretraining
    /// jobs before pruned ones (which start from them), the most costly first.
    pub fn run_pairs(&self, scenes: &[SweepScene], pairs: &[(usize, Job)], jobs: usize, progress: bool) -> Result<()> {
        let bars = nerf::progress::multi(progress);
        let mut done = 0;
        for pruned in [false, true] {
            let mut todo = Vec::new();
            for (i, job) in pairs.iter().filter(|(_, j)| matches!(j, Job::Pruned(_)) == pruned) {
                if !self.is_done(&scenes[*i], job)? {
                    todo.push((*i, *job));
                } else {
                    done += 1;
                    let id = Self::cell_id(&scenes[*i].name, job);
                    if crate::runtime::lock::clear_stale(&self.lock_file(&id), &format!("cell {id}")) {
                        self.remove_partial(&id);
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
            let overall = nerf::progress::bar_in(&bars, todo.len() as u64, "capacity");
            let finished = std::sync::atomic::AtomicUsize::new(0);
            crate::runtime::lanes::run_in_lanes(&todo, jobs, |(i, job)| {
                self.stop.check()?;
                let Some(row) = self.run_job(&scenes[*i], job, &bars)? else {
                    overall.inc(1);
                    return Ok(());
                };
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
            eprintln!("{done} of {} capacity cells already finished, skipped", pairs.len());
        }
        Ok(())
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
