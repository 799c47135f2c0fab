//! An unfinished cell on disk, so that a cell killed or stopped mid-way (a Slurm preemption
//! or requeue, Ctrl-C, `kill -9`) resumes from its last save instead of from the pretrained
//! model, and ends with the numbers an uninterrupted run gives (a step's random draws depend
//! only on the seed and the step; Adam's state and the masks are saved with the weights).
//!
//! A save is three files named by its step (the retraining checkpoint, the coarse and the
//! fine masks; a fourth with the movement scores of a movement-pruning cell), then `progress.json`, written last, which names them: an interruption
//! between any two writes leaves the previous save whole. The files of older saves are
//! removed after the new `progress.json` is in place; the folder goes when the cell's file
//! is written.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nerf::{write_atomic, Checkpoint};
use prune::{MaskSet, Movement, NamedTensor};
use serde::{Deserialize, Serialize};

use crate::replay::record::Row;

/// Where a cell is at a save.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The replay config's hash: a save made under another config is not resumed.
    pub config_hash: String,
    /// Worker threads of the run that saved (results are deterministic for a given count).
    pub threads: usize,
    /// The next retraining step to run (its pruning event and evaluation not yet done).
    pub step: usize,
    /// The retraining step the cell runs to (grown by `--until-converged`).
    pub total: usize,
    /// The evaluations as (retraining step, paper step), done and to come.
    pub evals: Vec<(usize, usize)>,
    /// The rows of the evaluations done.
    pub rows: Vec<Row>,
    /// Seconds spent on the cell before this save (rows' `wall_s` go on from it).
    pub wall_s: f64,
}

/// A save read back (or a finished cell to go on from, as a save at its last checkpoint).
#[derive(Clone)]
pub struct Resumed {
    pub progress: Progress,
    pub checkpoint: Checkpoint,
    pub coarse: MaskSet,
    pub fine: MaskSet,
    /// Movement scores of the coarse and fine networks, where the cell keeps them.
    pub movement: [Option<Movement>; 2],
}

/// Tensor-name prefixes of the two networks' movement scores in one file.
const NETWORKS: [&str; 2] = ["coarse:", "fine:"];

fn movement_tensors(movement: &[Option<Movement>; 2]) -> Vec<NamedTensor> {
    let mut out = Vec::new();
    for (m, prefix) in movement.iter().zip(NETWORKS) {
        for mut t in m.iter().flat_map(Movement::to_tensors) {
            t.name = format!("{prefix}{}", t.name);
            out.push(t);
        }
    }
    out
}

fn movement_from(tensors: Vec<NamedTensor>, kept: [bool; 2]) -> [Option<Movement>; 2] {
    let mut by: [Vec<NamedTensor>; 2] = [Vec::new(), Vec::new()];
    for mut t in tensors {
        if let Some(i) = NETWORKS.iter().position(|p| t.name.starts_with(p)) {
            t.name = t.name[NETWORKS[i].len()..].to_string();
            by[i].push(t);
        }
    }
    let [c, f] = by;
    [
        kept[0].then(|| Movement::from_tensors(c)),
        kept[1].then(|| Movement::from_tensors(f)),
    ]
}

/// The folder of one cell's saves.
#[derive(Clone, Debug)]
pub struct Partial {
    pub dir: PathBuf,
}

#[derive(Serialize, Deserialize)]
struct Index {
    progress: Progress,
    checkpoint: String,
    coarse_masks: String,
    fine_masks: String,
    /// The movement scores' file and which networks have them (absent: no movement cell).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    movement: Option<(String, [bool; 2])>,
}

impl Partial {
    pub fn new(dir: PathBuf) -> Self {
        Self { dir }
    }

    fn index(&self) -> PathBuf {
        self.dir.join("progress.json")
    }

    /// The last save, when there is one made under `cfg` ([`crate::replay::preset::ReplayConfig::names`] its hash)
    /// on `threads` threads.
    ///
    /// A save under another config or thread count is named on stderr and removed (the cell
    /// starts again); a damaged one (unreadable, or naming files that do not load) is set
    /// aside as `progress.json.damaged`.
    ///
    /// # Errors
    /// The folder cannot be read or cleared.
    pub fn load(&self, cfg: &crate::replay::preset::ReplayConfig, threads: usize) -> Result<Option<Resumed>> {
        let path = self.index();
        let Ok(text) = std::fs::read(&path) else {
            return Ok(None);
        };
        let read = || -> Result<Resumed> {
            let ix: Index = serde_json::from_slice(&text).context("malformed progress")?;
            let checkpoint = Checkpoint::load(&self.dir.join(&ix.checkpoint))?;
            let coarse = prune::load_masks(&self.dir.join(&ix.coarse_masks))?;
            let fine = prune::load_masks(&self.dir.join(&ix.fine_masks))?;
            let movement = match &ix.movement {
                Some((file, kept)) => movement_from(prune::load_tensors(&self.dir.join(file))?, *kept),
                None => [None, None],
            };
            Ok(Resumed {
                progress: ix.progress,
                checkpoint,
                coarse,
                fine,
                movement,
            })
        };
        let r = match read() {
            Ok(r) => r,
            Err(e) => {
                crate::runtime::damaged::set_aside(&path, &format!("{e:#}"))?;
                return Ok(None);
            }
        };
        let p = &r.progress;
        if !cfg.names(&p.config_hash) || p.threads != threads {
            eprintln!(
                "note: the partial cell in {} was saved under another config or on {} threads (this run: {threads}); it starts again",
                self.dir.display(),
                p.threads
            );
            self.remove()?;
            return Ok(None);
        }
        Ok(Some(r))
    }

    /// Saves `progress` with the retraining state, the masks and the movement scores.
    ///
    /// # Errors
    /// A file cannot be written.
    pub fn save(
        &self,
        progress: &Progress,
        checkpoint: &Checkpoint,
        coarse: &MaskSet,
        fine: &MaskSet,
        movement: &[Option<Movement>; 2],
    ) -> Result<()> {
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating {}", self.dir.display()))?;
        let tag = format!("{:08}", progress.step);
        let ix = Index {
            progress: progress.clone(),
            checkpoint: format!("checkpoint-{tag}.safetensors"),
            coarse_masks: format!("coarse-masks-{tag}.safetensors"),
            fine_masks: format!("fine-masks-{tag}.safetensors"),
            movement: movement.iter().any(Option::is_some).then(|| {
                (
                    format!("movement-{tag}.safetensors"),
                    movement.each_ref().map(Option::is_some),
                )
            }),
        };
        checkpoint.save(&self.dir.join(&ix.checkpoint))?;
        prune::save_masks(&self.dir.join(&ix.coarse_masks), coarse)?;
        prune::save_masks(&self.dir.join(&ix.fine_masks), fine)?;
        if let Some((file, _)) = &ix.movement {
            prune::save_tensors(&self.dir.join(file), &movement_tensors(movement))?;
        }
        write_atomic(&self.index(), serde_json::to_string(&ix)?.as_bytes())?;
        // Older saves' files (and temp files of writes cut off) are no longer named.
        let moves = ix.movement.as_ref().map(|m| &m.0);
        let keep: Vec<&String> = [&ix.checkpoint, &ix.coarse_masks, &ix.fine_masks]
            .into_iter()
            .chain(moves)
            .collect();
        for e in std::fs::read_dir(&self.dir).with_context(|| format!("listing {}", self.dir.display()))? {
            let e = e?;
            let name = e.file_name().to_string_lossy().into_owned();
            if name.ends_with(".safetensors") && !keep.iter().any(|k| **k == name) {
                std::fs::remove_file(e.path()).with_context(|| format!("removing {}", e.path().display()))?;
            }
        }
        Ok(())
    }

    /// Removes the saves (the cell has finished, or starts again).
    ///
    /// # Errors
    /// The folder exists and cannot be removed.
    pub fn remove(&self) -> Result<()> {
        match std::fs::remove_dir_all(&self.dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing {}", self.dir.display()))
            }
            _ => Ok(()),
        }
    }
}

/// Whether `dir` holds a save (for listings and tests).
pub fn exists(dir: &Path) -> bool {
    dir.join("progress.json").is_file()
}
