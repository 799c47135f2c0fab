//! One pilot run: a candidate trained densely on one seed, its validation PSNR recorded every
//! `steps / SEGMENTS` steps, the coarse network's guidance
//! measured at every fourth point and the last (`guidance.rs`). Resumable:
//! the curve is saved before the checkpoint at every point, so a run killed anywhere resumes
//! from its last checkpoint with the curve (and its training seconds) up to that step.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nerf::{NerfError, NoHook, Scene, Trainer};
use serde::{Deserialize, Serialize};

use super::candidate::{Candidate, SEGMENTS};
use super::guidance::{self, Guidance};
use crate::replay::controls::{controls, white_psnr, Controls};
use crate::runtime::stop::Stop;

/// A point of a run's curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub step: usize,
    /// Mean PSNR over every `val` view (dB).
    pub val_db: f64,
    /// Training seconds up to this step (evaluation not included).
    pub train_s: f64,
    /// What the coarse network's guidance is worth here, on every `val` view: measured at
    /// every [`GUIDANCE_EVERY`]-th point and the last (absent in runs from before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guidance: Option<Guidance>,
}

/// The guidance controls are measured at every this many curve points (and at the last):
/// each costs three more renders of the `val` split, about three times the point's own.
pub const GUIDANCE_EVERY: usize = SEGMENTS / 4;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Ending {
    Finished,
    /// The trainer's collapse check fired (the all-white image).
    Collapsed,
    Diverged,
}

/// A run's record: `result.json` once it has ended, `curve.json` (without controls) before.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PilotRun {
    pub candidate: Candidate,
    pub seed: u64,
    pub threads: usize,
    pub kernel: String,
    pub ending: Ending,
    pub points: Vec<Point>,
    /// All-white PSNR on the same views.
    pub white_db: f64,
    /// The controls on `val`, for a finished run.
    pub controls: Option<Controls>,
}

impl PilotRun {
    /// The curve as (step, PSNR).
    pub fn curve(&self) -> Vec<(usize, f64)> {
        self.points.iter().map(|p| (p.step, p.val_db)).collect()
    }
    /// Training seconds of the whole run (to its last point).
    pub fn train_s(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.train_s)
    }
    /// The guidance measured at the last point, if it was.
    pub fn final_guidance(&self) -> Option<Guidance> {
        self.points.last().and_then(|p| p.guidance)
    }
    /// The last point's validation PSNR.
    pub fn final_db(&self) -> Option<f64> {
        self.points.last().map(|p| p.val_db)
    }
}

/// The folder of a run under the pilot's output.
pub fn run_dir(out: &Path, c: &Candidate, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{}-seed{seed}", c.id()))
}

fn save(path: &Path, run: &PilotRun) -> Result<()> {
    Ok(nerf::write_atomic(path, serde_json::to_string_pretty(run)?.as_bytes())?)
}

/// Loads a finished run, if `dir` holds one of this candidate, seed and thread count.
pub fn load_finished(dir: &Path, c: &Candidate, seed: u64) -> Option<PilotRun> {
    load_finished_on(dir, c, seed, rayon::current_num_threads())
}

/// [`load_finished`] for a run made on `threads` threads (`pilot --plan --resume` asks for
/// the tasks' count, not its own).
pub fn load_finished_on(dir: &Path, c: &Candidate, seed: u64, threads: usize) -> Option<PilotRun> {
    let text = std::fs::read_to_string(dir.join("result.json")).ok()?;
    let r: PilotRun = serde_json::from_str(&text).ok()?;
    (r.candidate == *c && r.seed == seed && r.threads == threads).then_some(r)
}

/// The lock a process holds while it runs the candidate on a seed (beside its folder).
pub fn lock_file(out: &Path, c: &Candidate, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{}-seed{seed}.lock", c.id()))
}

/// Runs (or resumes, or loads) candidate `c` on `seed`, its scene read from `data_root`.
///
/// # Errors
/// The scene cannot be read, a file cannot be written, a stop was asked for (the run keeps
/// its last checkpoint), or training failed for another reason than collapse or divergence.
pub fn run(
    c: &Candidate,
    seed: u64,
    data_root: &Path,
    out: &Path,
    stop: &Stop,
    log: &dyn Fn(&str),
) -> Result<PilotRun> {
    let dir = run_dir(out, c, seed);
    if let Some(r) = load_finished(&dir, c, seed) {
        crate::runtime::lock::clear_stale(&lock_file(out, c, seed), &format!("pilot run {} seed {seed}", c.id()));
        return Ok(r);
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // Two processes given one run (two tasks of a plan, a task beside a whole run): one runs
    // it, the other errs naming the holder.
    let what = format!("pilot run {} seed {seed}", c.id());
    let _lock = crate::runtime::lock::acquire(&lock_file(out, c, seed), &what)?;
    // Finished while this process waited to start it.
    if let Some(r) = load_finished(&dir, c, seed) {
        return Ok(r);
    }
    let cfg = c.config(seed);
    let data = data_root.join(&c.scene);
    let train = Scene::load(&data, "train", cfg.downscale)?;
    let val = Scene::load(&data, "val", cfg.downscale)?;
    let threads = rayon::current_num_threads();
    let (ck_path, curve_path) = (dir.join("checkpoint.safetensors"), dir.join("curve.json"));
    let mut rec = PilotRun {
        candidate: c.clone(),
        seed,
        threads,
        kernel: cfg.train.precision.kernel().name().to_string(),
        ending: Ending::Finished,
        points: Vec::new(),
        white_db: white_psnr(&val, val.len()),
        controls: None,
    };
    let mut trainer = match resume(&ck_path, &curve_path, &rec, &train)? {
        Some((t, points)) => {
            log(&format!("{}: resuming at step {}", dir.display(), t.step));
            rec.points = points;
            t
        }
        None => Trainer::new(cfg, &train)?,
    };
    // A stop ends the segment in progress at once; the run resumes from the last point's
    // checkpoint (each step's draw is a function of the step, so it retrains the same).
    let asked = stop.clone();
    trainer.stop = Some(Box::new(move || asked.requested()));
    let seg = c.steps / SEGMENTS;
    while trainer.step < c.steps {
        if stop.requested() {
            bail!(crate::runtime::stop::Stopped);
        }
        let until = (trainer.step / seg + 1) * seg;
        let before = rec.train_s();
        let t0 = Instant::now();
        let done = trainer.train_until(until, &mut NoHook, None, false);
        let secs = t0.elapsed().as_secs_f64();
        match done {
            Ok(()) => {}
            Err(NerfError::Collapsed { .. }) => rec.ending = Ending::Collapsed,
            Err(NerfError::Diverged { .. }) => rec.ending = Ending::Diverged,
            Err(e) => return Err(e.into()),
        }
        if rec.ending != Ending::Finished {
            log(&format!("{}: {:?} at step {}", c.id(), rec.ending, trainer.step));
            break;
        }
        let (res, _) = crate::engine::infer::evaluate(&trainer.model, &cfg.render, &val, None, false);
        let point = trainer.step / seg;
        let guidance = (point.is_multiple_of(GUIDANCE_EVERY) || trainer.step >= c.steps)
            .then(|| guidance::measure(&trainer.model, &cfg.render, &val))
            .transpose()?;
        rec.points.push(Point {
            step: trainer.step,
            val_db: f64::from(res.mean_psnr),
            train_s: before + secs,
            guidance,
        });
        // The curve first: a checkpoint never runs ahead of the curve that resumes it.
        save(&curve_path, &rec)?;
        trainer.checkpoint().save(&ck_path)?;
        let g = guidance.map_or(String::new(), |g| {
            format!(
                "; guidance removed {:+.2}, untrained coarse {:+.2}, coarse 95% {:+.2} dB",
                -g.even_cost(),
                -g.untrained_cost(),
                -g.coarse95_drop()
            )
        });
        log(&format!(
            "{} seed {seed}: step {} val {:.2} dB ({:.0} s){g}",
            c.id(),
            trainer.step,
            res.mean_psnr,
            before + secs
        ));
    }
    if rec.ending == Ending::Finished {
        // The last point's guidance holds the two controls, measured on the same views.
        rec.controls = match rec.final_guidance() {
            Some(g) => Some(Controls {
                views: val.len(),
                model_db: g.model_db,
                even_db: g.even_db,
                untrained_coarse_db: g.untrained_db,
                white_db: rec.white_db,
            }),
            None => Some(controls(&trainer.model, &cfg.render, &val, val.len())?),
        };
    }
    save(&dir.join("result.json"), &rec)?;
    Ok(rec)
}

/// The trainer and curve of an interrupted run, when its checkpoint is of this config and its
/// curve of this thread count and reaches the checkpoint's step.
fn resume<'s>(
    ck_path: &Path,
    curve_path: &Path,
    rec: &PilotRun,
    train: &'s Scene,
) -> Result<Option<(Trainer<'s>, Vec<Point>)>> {
    // Damaged files are named and set aside; then the run starts over.
    crate::runtime::damaged::set_aside_if_damaged::<PilotRun>(curve_path)?;
    let Some(ck) = crate::runtime::damaged::checkpoint(ck_path)? else {
        return Ok(None);
    };
    let Ok(text) = std::fs::read_to_string(curve_path) else {
        return Ok(None);
    };
    let curve: PilotRun = serde_json::from_str(&text)?;
    if ck.config != rec.candidate.config(rec.seed) || curve.threads != rec.threads || curve.candidate != rec.candidate {
        return Ok(None);
    }
    let points: Vec<Point> = curve.points.into_iter().filter(|p| p.step <= ck.step).collect();
    if points.last().map(|p| p.step) != Some(ck.step) {
        return Ok(None);
    }
    Ok(Some((Trainer::resume(ck, train), points)))
}
