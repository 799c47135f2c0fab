//! The replay as a sweep: the cached pretraining, running cells with resume (one atomic file
//! per finished cell), and loading them back for `merge` (the list of cells is `study.rs`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nerf::{write_atomic, Checkpoint, NoHook, Scene, Trainer};

use crate::replay::cell::{run_cell, save_renders, CellOutput, Persist, Scenes};
use crate::replay::extend;
use crate::replay::partial::Partial;
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{CellResult, CellSpec};
use crate::runtime::hash::fnv;
use crate::runtime::stop::{Stop, Stopped};

/// Where a replay keeps its files.
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    pub fn cells(&self) -> PathBuf {
        self.root.join("cells")
    }
    pub fn cell_file(&self, id: &str) -> PathBuf {
        self.cells().join(format!("{id}.json"))
    }
    pub fn renders(&self, id: &str) -> PathBuf {
        self.cells().join(id)
    }
    /// An unfinished cell's saves ([`Partial`]).
    pub fn partial_dir(&self, id: &str) -> PathBuf {
        self.cells().join(format!("{id}.partial"))
    }
    /// The lock held while a process runs the cell.
    pub fn lock_file(&self, id: &str) -> PathBuf {
        self.cells().join(format!("{id}.lock"))
    }
    /// The lock held while a process pretrains a seed.
    pub fn pretrain_lock(&self, seed: u64) -> PathBuf {
        self.root.join("pretrain").join(format!("seed{seed}.lock"))
    }
    /// The pretrained checkpoint of a seed, keyed by the exact NeRF config.
    pub fn pretrain_dir(&self, cfg: &ReplayConfig, seed: u64) -> PathBuf {
        self.root.join("pretrain").join(fnv(
            &serde_json::to_string(&pretrain_config(cfg, seed)).expect("serialises")
        ))
    }
}

fn pretrain_config(cfg: &ReplayConfig, seed: u64) -> nerf::NerfConfig {
    let mut c = cfg.nerf;
    c.train.seed = seed;
    c
}

/// Loads the training, validation and test splits.
pub fn load_scenes(data: &Path, cfg: &ReplayConfig) -> Result<Scenes> {
    let ds = cfg.nerf.downscale;
    Ok(Scenes {
        train: Scene::load(data, "train", ds)?,
        val: Scene::load(data, "val", ds)?,
        test: Scene::load(data, "test", ds)?,
    })
}

/// The pretrained dense model of `seed`: loaded from the cache when finished, resumed when
/// interrupted, trained otherwise (under a lock, checkpointing when `stop` is asked).
pub fn pretrain(
    cfg: &ReplayConfig,
    layout: &Layout,
    scenes: &Scenes,
    seed: u64,
    progress: bool,
    stop: &Stop,
) -> Result<Checkpoint> {
    let dir = layout.pretrain_dir(cfg, seed);
    // Another process pretraining this seed (or reading it back) is waited for.
    let what = format!("the pretraining of seed {seed}");
    let mut said = false;
    let _lock = loop {
        match crate::runtime::lock::acquire(&layout.pretrain_lock(seed), &what) {
            Ok(g) => break g,
            Err(e) if e.is::<crate::runtime::lock::Held>() => {
                if !said {
                    eprintln!("waiting: {e}");
                    said = true;
                }
                stop.check()?;
                std::thread::sleep(std::time::Duration::from_millis(500));
            }
            Err(e) => return Err(e),
        }
    };
    let path = dir.join("checkpoint.safetensors");
    let want = pretrain_config(cfg, seed);
    let summary_path = dir.join("summary.json");
    crate::runtime::damaged::set_aside_if_damaged::<serde_json::Value>(&summary_path)?;
    let mut trainer = match crate::runtime::damaged::checkpoint(&path)? {
        Some(ck) => {
            if ck.config != want {
                bail!("{} holds another config; delete it", path.display());
            }
            // Finished only with its summary: one cut off between the two is evaluated again.
            if ck.step >= want.train.steps && summary_path.is_file() {
                return Ok(ck);
            }
            Trainer::resume(ck, &scenes.train)
        }
        None => Trainer::new(want, &scenes.train)?,
    };
    write_atomic(
        &dir.join("config.json"),
        serde_json::to_string_pretty(&want)?.as_bytes(),
    )?;
    let t0 = Instant::now();
    let start = trainer.step;
    let asked = stop.clone();
    trainer.stop = Some(Box::new(move || asked.requested()));
    match trainer.train_until(want.train.steps, &mut NoHook, Some(&path), progress) {
        Err(nerf::NerfError::Stopped { .. }) => return Err(Stopped.into()),
        r => r.with_context(|| format!("pretraining seed {seed}"))?,
    }
    let secs = t0.elapsed().as_secs_f64();
    let (test, _) = crate::engine::infer::evaluate(&trainer.model, &want.render, &scenes.test, None, false);
    let summary = serde_json::json!({
        "seed": seed, "steps": want.train.steps, "trained_steps_this_run": want.train.steps - start,
        "train_seconds_this_run": secs, "test_mean_psnr": test.mean_psnr, "test_mean_ssim": test.mean_ssim,
    });
    write_atomic(&summary_path, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    eprintln!(
        "pretrained seed {seed}: {} steps in {secs:.0} s, test PSNR {:.2} dB",
        want.train.steps - start,
        test.mean_psnr
    );
    Ok(trainer.checkpoint())
}

/// Whether the pretraining of `seed` has finished (its checkpoint and, written after it, its
/// summary are there).
pub fn pretrained(cfg: &ReplayConfig, layout: &Layout, seed: u64) -> bool {
    let dir = layout.pretrain_dir(cfg, seed);
    dir.join("checkpoint.safetensors").is_file() && dir.join("summary.json").is_file()
}

/// A finished cell, if its file exists, was made under this config and retrained as far as
/// its stop setting asks: as a run under that setting leaves it ([`extend::view`]).
pub fn finished(layout: &Layout, cfg: &ReplayConfig, id: &str) -> Result<Option<CellResult>> {
    Ok(match stored(layout, cfg, id)? {
        Some(extend::Reading::Done(r)) => Some(r),
        _ => None,
    })
}

/// Whether a cell has finished under another stop setting and goes on under this config's
/// from where it stopped (rather than from the start).
pub fn continues(layout: &Layout, cfg: &ReplayConfig, id: &str) -> Result<bool> {
    Ok(continuing(layout, cfg, id)?.is_some())
}

/// A cell finished under another stop setting that goes on under this config's: as it is.
pub fn continuing(layout: &Layout, cfg: &ReplayConfig, id: &str) -> Result<Option<CellResult>> {
    Ok(match stored(layout, cfg, id)? {
        Some(extend::Reading::Continue(r)) => Some(r),
        _ => None,
    })
}

/// What is left of `todo`, priced by the finished cells under `layout` (`None` where
/// nothing is left, nothing has finished, or a file cannot be read back: the run itself says
/// what is wrong).
pub fn time_left(layout: &Layout, cfg: &ReplayConfig, todo: &[&CellSpec]) -> Option<super::estimate::Estimate> {
    use super::estimate::Left;
    if todo.is_empty() {
        return None;
    }
    let finished = load_cells(layout, cfg).ok()?;
    let going: Vec<Option<CellResult>> = todo
        .iter()
        .map(|c| continuing(layout, cfg, &c.id).ok().flatten())
        .collect();
    let cap = cfg.until_converged.map_or(1.0, |u| u.cap);
    let left: Vec<Left> = todo
        .iter()
        .zip(&going)
        .map(|(c, g)| match g {
            Some(result) => {
                let end = super::cell::paper_checkpoints(c.method).last().copied().unwrap_or(0);
                Left::Continues {
                    result,
                    cap_end: (end as f64 * cap).round() as usize,
                }
            }
            None => Left::Fresh(c),
        })
        .collect();
    let mut e = super::estimate::estimate(&finished, &left)?;
    e.partly = todo
        .iter()
        .filter(|c| super::partial::exists(&layout.partial_dir(&c.id)))
        .count();
    Some(e)
}

/// A cell's file read under this config: `None` where there is none or it was made under
/// another config.
fn stored(layout: &Layout, cfg: &ReplayConfig, id: &str) -> Result<Option<extend::Reading>> {
    let p = layout.cell_file(id);
    if !p.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let r: CellResult = serde_json::from_str(&text).with_context(|| format!("malformed cell file {}", p.display()))?;
    Ok(cfg.names(&r.config_hash).then(|| extend::view(r, cfg)))
}

/// Runs every cell not yet finished, writing each atomically as it ends; an overall bar
/// shows the ETA.
///
/// Pretraining (one seed at a time) gets every worker thread; then `jobs` cells run at once
/// ([`crate::runtime::lanes::run_in_lanes`]). A cell's numbers depend on its thread count (it is in
/// each cell's file), never on which cells ran beside it or in what order.
///
/// Each cell runs under its lock (a cell another live process runs is an error here, and not
/// run), resumes from its last save and saves as it goes ([`Partial`]); when `stop` is asked,
/// the running cells save, no new one starts, and the run returns [`Stopped`].
pub fn run_cells(
    cfg: &ReplayConfig,
    layout: &Layout,
    scenes: &Scenes,
    cells: &[CellSpec],
    progress: bool,
    jobs: usize,
    stop: &Stop,
) -> Result<()> {
    for c in cells {
        crate::runtime::damaged::set_aside_if_damaged::<CellResult>(&layout.cell_file(&c.id))?;
    }
    let todo: Vec<&CellSpec> = cells
        .iter()
        .filter(|c| {
            let done = matches!(finished(layout, cfg, &c.id), Ok(Some(_)));
            if done && crate::runtime::lock::clear_stale(&layout.lock_file(&c.id), &format!("cell {}", c.id)) {
                // Its holder died after writing the result: its save is left over too.
                let _ = Partial::new(layout.partial_dir(&c.id)).remove();
            }
            !done
        })
        .collect();
    if todo.len() < cells.len() {
        eprintln!(
            "{} of {} cells already finished, skipped",
            cells.len() - todo.len(),
            cells.len()
        );
        if let Some(e) = time_left(layout, cfg, &todo) {
            eprintln!("{}", e.line(jobs));
        }
    }
    let mut seeds: Vec<u64> = todo.iter().map(|c| c.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let pretrained = seeds
        .iter()
        .map(|&seed| Ok((seed, pretrain(cfg, layout, scenes, seed, progress, stop)?)))
        .collect::<Result<Vec<(u64, Checkpoint)>>>()?;
    let bars = nerf::progress::multi(progress);
    let overall = nerf::progress::bar_in(&bars, todo.len() as u64, "cells");
    let errors = std::sync::Mutex::new(Vec::new());
    // Cells another process holds: not failures, left to it (two replays on one folder share
    // the cells this way).
    let held = std::sync::Mutex::new(Vec::new());
    let done = crate::runtime::lanes::run_in_lanes(&todo, jobs, |&spec| {
        let pre = &pretrained
            .iter()
            .find(|p| p.0 == spec.seed)
            .expect("pretrained above")
            .1;
        if stop.requested() {
            return Ok(());
        }
        let fail = |e: anyhow::Error| {
            bars.suspend(|| eprintln!("error: {e:#}"));
            errors.lock().expect("no panic holds the lock").push(format!("{e:#}"));
            overall.inc(1);
        };
        let _lock = match crate::runtime::lock::acquire(&layout.lock_file(&spec.id), &format!("cell {}", spec.id)) {
            Ok(l) => l,
            Err(e) => {
                match e.downcast_ref::<crate::runtime::lock::Held>() {
                    Some(h) => {
                        bars.suspend(|| eprintln!("left to its holder: {h}"));
                        held.lock()
                            .expect("no panic holds the lock")
                            .push((spec.id.clone(), h.holder.clone()));
                        overall.inc(1);
                    }
                    None => fail(e),
                }
                return Ok(());
            }
        };
        // Finished meanwhile by another process (a `run-cell` beside this run, or during the
        // pretraining): not run twice.
        if matches!(finished(layout, cfg, &spec.id), Ok(Some(_))) {
            overall.inc(1);
            return Ok(());
        }
        // A finished cell the stop setting retrains further goes on from where it stopped.
        let continues = match stored(layout, cfg, &spec.id) {
            Ok(Some(extend::Reading::Continue(r))) => {
                extend::continuation(&layout.renders(&spec.id), r, pre, rayon::current_num_threads())
            }
            _ => None,
        };
        let persist = Persist {
            continues,
            partial: Partial::new(layout.partial_dir(&spec.id)),
            renders_dir: layout.renders(&spec.id),
            stop,
        };
        // An error is no result: reported, not saved, retried by a rerun; the other cells go on.
        let out = match run_cell(spec, cfg, pre, scenes, &bars, Some(&persist)) {
            Ok(out) => out,
            Err(e) if e.is::<Stopped>() => return Ok(()),
            Err(e) => {
                fail(e);
                return Ok(());
            }
        };
        save_cell(layout, scenes, spec, &out)?;
        persist.partial.remove()?;
        if !out.result.message.is_empty() {
            bars.suspend(|| eprintln!("cell {}: {:?}: {}", spec.id, out.result.status, out.result.message));
        }
        overall.inc(1);
        Ok(())
    });
    overall.finish_and_clear();
    done?;
    if stop.requested() {
        return Err(Stopped.into());
    }
    let errors = errors.into_inner().expect("no panic holds the lock");
    // The cells others held that they have finished meanwhile are done: a run whose every
    // cell is finished by the time it ends merges, so of two replays sharing a folder the one
    // that finishes last merges.
    let mut held = held.into_inner().expect("no panic holds the lock");
    held.retain(|(id, _)| !matches!(finished(layout, cfg, id), Ok(Some(_))));
    let left = if held.is_empty() {
        String::new()
    } else {
        let names: Vec<String> = held.iter().map(|(id, by)| format!("{id} (by {by})")).collect();
        format!(
            "{} cell(s) left to the process(es) running them, not merged here (a `replay` running them merges when it finishes them; else `merge` once they finish): {}",
            held.len(),
            names.join(", ")
        )
    };
    if !errors.is_empty() {
        let also = if left.is_empty() {
            String::new()
        } else {
            format!("; {left}")
        };
        bail!(
            "{} cell(s) failed with an error and were not saved (a rerun retries them): {}{also}",
            errors.len(),
            errors.join("; ")
        );
    }
    if !held.is_empty() {
        bail!(LeftToOthers(left));
    }
    Ok(())
}

/// Cells that another process was running when this run reached them and had not finished
/// when it ended: this run has not failed, but it cannot merge a study still in another's
/// hands.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct LeftToOthers(pub String);

/// Writes a cell's renders, its retrained model and, last, its file (whose existence marks
/// the cell finished), each atomically.
fn save_cell(layout: &Layout, scenes: &Scenes, spec: &CellSpec, out: &CellOutput) -> Result<()> {
    let dir = layout.renders(&spec.id);
    save_renders(&dir, &out.renders, &scenes.test)?;
    // The retrained model, for `eval`, `render` and `bench`, and its masks, so that a longer
    // cap can continue it.
    out.checkpoint.save(&dir.join("model.safetensors"))?;
    for (masks, file) in out.masks.iter().zip(extend::MASK_FILES) {
        prune::save_masks(&dir.join(file), masks)?;
    }
    write_atomic(
        &layout.cell_file(&spec.id),
        serde_json::to_string_pretty(&out.result)?.as_bytes(),
    )?;
    Ok(())
}

/// Every finished cell under `layout` made with `cfg`, sorted by id.
pub fn load_cells(layout: &Layout, cfg: &ReplayConfig) -> Result<Vec<CellResult>> {
    let dir = layout.cells();
    let mut out = Vec::new();
    if dir.is_dir() {
        for e in std::fs::read_dir(&dir).with_context(|| format!("listing {}", dir.display()))? {
            let p = e?.path();
            if p.extension().is_some_and(|x| x == "json") {
                let id = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
                if let Some(r) = finished(layout, cfg, &id)? {
                    out.push(r);
                }
            }
        }
    }
    out.sort_by(|a, b| a.spec.id.cmp(&b.spec.id));
    Ok(out)
}
