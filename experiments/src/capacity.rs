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

use crate::cli::ConfigArgs;
use crate::infer::Engine;
use crate::preset::fnv;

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
    /// Parameters of both fields (all nonzero: the sweep's models are dense).
    pub params: usize,
    /// Multiply-adds per image: coarse field at the coarse samples, fine at both.
    pub macs_per_image: u64,
    /// NaN when training failed (see `status`).
    pub psnr_test: f64,
    pub ssim_test: f64,
    pub train_s: f64,
    /// Median over the scored test views of one view's render (inference engine).
    pub render_ms: f64,
    pub threads: usize,
    /// `ok`, or why training stopped (collapse to white, divergence).
    pub status: String,
}

/// A finished cell's file: the row and the config it was made under.
#[derive(Serialize, Deserialize)]
struct CellFile {
    config_hash: String,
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
}

/// A scene of the sweep, loaded once for all its cells.
pub struct SweepScene {
    pub name: String,
    pub train: Scene,
    pub test: Scene,
}

impl SweepScene {
    /// Loads `dir`'s train and test splits at the preset's downscale; the scene is named by
    /// its folder.
    pub fn load(dir: &Path, downscale: usize) -> Result<Self> {
        let name = dir
            .file_name()
            .map_or_else(|| "scene".into(), |n| n.to_string_lossy().into_owned());
        Ok(Self {
            name,
            train: Scene::load(dir, "train", downscale)?,
            test: Scene::load(dir, "test", downscale)?,
        })
    }
}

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

    /// The cell id of a size on a scene.
    pub fn cell_id(scene: &str, size: &Size) -> String {
        format!("{scene}-{}", size.id())
    }

    fn cell_file(&self, id: &str) -> PathBuf {
        self.root.join("cells").join(format!("{id}.json"))
    }

    fn hash(&self, cfg: &NerfConfig, scene: &str) -> String {
        fnv(&format!(
            "{}|{scene}|{}",
            serde_json::to_string(cfg).expect("serialises"),
            self.eval_views
        ))
    }

    /// The cell's row if it finished under this config.
    pub fn finished(&self, scene: &str, size: &Size) -> Result<Option<CapacityRow>> {
        let p = self.cell_file(&Self::cell_id(scene, size));
        if !p.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let f: CellFile =
            serde_json::from_str(&text).with_context(|| format!("malformed cell file {}", p.display()))?;
        Ok((f.config_hash == self.hash(&self.config(size)?, scene)).then_some(f.row))
    }

    /// Trains, scores and times one size on one scene, and writes its cell file.
    pub fn run_cell(&self, scene: &SweepScene, size: &Size, bars: &indicatif::MultiProgress) -> Result<CapacityRow> {
        let cfg = self.config(size)?;
        let id = Self::cell_id(&scene.name, size);
        let mut trainer = Trainer::new(cfg, &scene.train)?;
        let bar = bars.add(nerf::progress::bar(cfg.train.steps as u64, true, &id));
        let t0 = Instant::now();
        let mut status = "ok".to_string();
        for _ in 0..cfg.train.steps {
            if let Err(e) = trainer.step(&mut NoHook) {
                status = e.to_string();
                break;
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        let train_s = t0.elapsed().as_secs_f64();
        let (coarse, fine) = (
            Engine::from_field(&trainer.model.coarse, 0.0),
            Engine::from_field(&trainer.model.fine, 0.0),
        );
        let (w, h) = (scene.test.camera.width, scene.test.camera.height);
        let (mut psnrs, mut ssims, mut ms) = (Vec::new(), Vec::new(), Vec::new());
        if status == "ok" {
            for v in 0..self.eval_views.min(scene.test.len()) {
                let t = Instant::now();
                let (img, _) = render_view_with(&coarse, &fine, &cfg.render, &scene.test, v);
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                psnrs.push(psnr(&img, &scene.test.images[v]) as f64);
                ssims.push(ssim(&img, &scene.test.images[v], w, h) as f64);
            }
        }
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        ms.sort_by(f64::total_cmp);
        let c = crate::pruning::cost(&trainer.model, size.n_coarse, size.n_fine);
        let row = CapacityRow {
            scene: scene.name.clone(),
            cell: id.clone(),
            width: size.width,
            depth: size.depth,
            n_coarse: size.n_coarse,
            n_fine: size.n_fine,
            seed: cfg.train.seed,
            steps: cfg.train.steps,
            rays_per_step: cfg.train.rays_per_step,
            params: c.nonzero_params,
            macs_per_image: c.dense_macs_per_ray * (w * h) as u64,
            psnr_test: mean(&psnrs),
            ssim_test: mean(&ssims),
            train_s,
            render_ms: ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN),
            threads: rayon::current_num_threads(),
            status,
        };
        let file = CellFile {
            config_hash: self.hash(&cfg, &scene.name),
            row: row.clone(),
        };
        write_atomic(&self.cell_file(&id), serde_json::to_string_pretty(&file)?.as_bytes())?;
        Ok(row)
    }

    /// Runs every unfinished (scene, size), `jobs` at a time, then returns all rows in grid
    /// order.
    pub fn run(&self, scenes: &[SweepScene], sizes: &[Size], jobs: usize, progress: bool) -> Result<Vec<CapacityRow>> {
        let mut todo = Vec::new();
        for (i, s) in scenes.iter().enumerate() {
            for size in sizes {
                if self.finished(&s.name, size)?.is_none() {
                    todo.push((i, *size));
                }
            }
        }
        let total = scenes.len() * sizes.len();
        if todo.len() < total {
            eprintln!(
                "{} of {total} capacity cells already finished, skipped",
                total - todo.len()
            );
        }
        // The biggest first, so that the small ones fill the lanes at the end.
        todo.sort_by_key(|(_, s)| std::cmp::Reverse(s.width * s.width * s.depth * (2 * s.n_coarse + s.n_fine)));
        let bars = nerf::progress::multi(progress);
        let overall = bars.add(nerf::progress::bar(todo.len() as u64, true, "capacity"));
        crate::lanes::run_in_lanes(&todo, jobs, |(i, size)| {
            let row = self.run_cell(&scenes[*i], size, &bars)?;
            if row.status != "ok" {
                bars.suspend(|| eprintln!("cell {}: {}", row.cell, row.status));
            }
            overall.inc(1);
            Ok(())
        })?;
        overall.finish_and_clear();
        self.rows(scenes.iter().map(|s| s.name.as_str()), sizes)
    }

    /// The finished rows of the given scenes and sizes, in that order.
    pub fn rows<'a>(&self, scenes: impl Iterator<Item = &'a str>, sizes: &[Size]) -> Result<Vec<CapacityRow>> {
        let mut rows = Vec::new();
        for s in scenes {
            for size in sizes {
                rows.extend(self.finished(s, size)?);
            }
        }
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
