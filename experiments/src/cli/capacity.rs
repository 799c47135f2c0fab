//! Arguments of `capacity` and `size`, as the commands take them (`main` builds them from clap's).

use std::path::PathBuf;

use anyhow::{bail, Result};

use crate::capacity::{grid, pruned_grid, steps_under, Grid, Job, Size};
use crate::cli::{ConfigArgs, SweepArgs};

/// Arguments of `capacity` and `size`.
pub struct CapacityArgs {
    pub config: ConfigArgs,
    pub scenes: Vec<PathBuf>,
    pub out: PathBuf,
    pub grid: Grid,
    pub eval_views: usize,
    pub jobs: usize,
    /// Print one command per cell instead of running.
    pub plan: bool,
    /// How `--plan` writes the cells.
    pub schedule: crate::cli::SchedulerArgs,
    /// Run only this cell (`SCENE-SIZE`, as `--plan` prints them).
    pub cell: Option<String>,
    /// Also prune the 128- and 256-wide base-depth models (large-sparse against small-dense).
    pub large_sparse: bool,
    /// Train nothing: render every finished cell's kept model again on all threads, one at
    /// a time, and rewrite the outputs.
    pub retime: bool,
    /// Train nothing: write the outputs from the cells finished so far.
    pub report: bool,
    /// Fixed PSNRs: the report also names the smallest model that reaches each.
    pub targets_db: Vec<f64>,
    /// Training multiply-adds per cell (`--work`): each size trains for as many steps as the
    /// budget buys it, instead of the preset's steps.
    pub work_macs: Option<f64>,
    /// Rounds below the grid's edge ([`crate::capacity::descend`]): after the grid, train the
    /// missing halvings of each scene's best model, this many times at most.
    pub descend: usize,
    /// Under `--work`, leave out the grid's dense sizes the budget buys fewer steps than this
    /// (`--min-steps`).
    pub min_steps: Option<usize>,
}

impl CapacityArgs {
    /// `capacity`'s arguments from its flags: the output folder defaults to
    /// `results/capacity-<preset>`; the other options are set by the caller.
    pub fn from_sweep(s: &SweepArgs, scenes: Vec<PathBuf>, plan: bool, cell: Option<String>) -> Self {
        let out = s
            .out
            .clone()
            .unwrap_or_else(|| format!("results/capacity-{}", s.config.preset.name()).into());
        Self::with_out(s, scenes, out, plan, cell)
    }

    /// `size`'s arguments: one scene, the output folder defaulting to `results/size-<scene>`.
    pub fn for_size(s: &SweepArgs, data: PathBuf) -> Self {
        let name = data
            .file_name()
            .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
        let out = s.out.clone().unwrap_or_else(|| format!("results/size-{name}").into());
        Self::with_out(s, vec![data], out, false, None)
    }

    fn with_out(s: &SweepArgs, scenes: Vec<PathBuf>, out: PathBuf, plan: bool, cell: Option<String>) -> Self {
        Self {
            config: s.config.clone(),
            scenes,
            out,
            grid: s.grid.clone(),
            eval_views: s.eval_views,
            jobs: s.jobs.unwrap_or_else(rayon::current_num_threads),
            plan,
            schedule: crate::cli::SchedulerArgs::default(),
            cell,
            large_sparse: false,
            retime: false,
            report: false,
            targets_db: Vec::new(),
            work_macs: s.work,
            descend: s.descend,
            min_steps: s.min_steps,
        }
    }

    /// The command-line flags that make a cell what this sweep's cell is (preset, budget,
    /// grid, scored views, large-sparse, output folder), each with a leading space: `--plan`
    /// prints them so that a scheduled cell hashes like the cell a whole run would make.
    pub fn flags(&self) -> String {
        let c = &self.config;
        let mut f = format!(" --preset {}", c.preset.name());
        for (name, v) in [("steps", c.steps), ("rays", c.rays)] {
            if let Some(v) = v {
                f += &format!(" --{name} {v}");
            }
        }
        if let Some(seed) = c.seed {
            f += &format!(" --seed {seed}");
        }
        if let Some(b) = c.sigma_bias_init {
            f += &format!(" --sigma-bias-init {b}");
        }
        if let Some(m) = c.collapse_margin_db {
            f += &format!(" --collapse-margin-db {m}");
        }
        f += &format!(" --grid {} --eval-views {}", self.grid.name(), self.eval_views);
        if self.large_sparse {
            f += " --large-sparse";
        }
        if let Some(w) = self.work_macs {
            f += &format!(" --work {w:e}");
        }
        if self.descend > 0 {
            f += &format!(" --descend {}", self.descend);
        }
        if let Some(n) = self.min_steps {
            f += &format!(" --min-steps {n}");
        }
        f + &format!(" --out {}", self.out.display())
    }

    /// The jobs of the sweep: the grid's dense sizes (under `min_steps`, those the budget buys
    /// enough steps), then (with `large_sparse`) the pruned, whose pretraining the grid's
    /// large sizes name whether or not their dense cells are left out.
    pub fn work(&self) -> Result<Vec<Job>> {
        let sizes = grid(&self.grid);
        let short: Vec<Size> = self.left_out()?.into_iter().map(|(s, _)| s).collect();
        let mut work: Vec<Job> = sizes
            .iter()
            .filter(|s| !short.contains(s))
            .map(|s| Job::Dense(*s))
            .collect();
        if self.large_sparse {
            let pruned = pruned_grid(&sizes);
            if self.work_macs.is_some() {
                let mut froms: Vec<_> = pruned.iter().map(|p| p.from).collect();
                froms.dedup();
                work.extend(froms.into_iter().map(Job::Pretrain));
            }
            work.extend(pruned.into_iter().map(Job::Pruned));
        }
        Ok(work)
    }

    /// The grid's sizes `--min-steps` leaves out, each with the steps the budget buys it: at
    /// equal work a wide size gets a few dozen steps and ends at about the all-white image,
    /// which says nothing about what the scene needs and costs as much training as any cell.
    pub fn left_out(&self) -> Result<Vec<(Size, usize)>> {
        let Some(min) = self.min_steps else {
            return Ok(Vec::new());
        };
        let Some(w) = self.work_macs else {
            bail!("--min-steps needs --work: at equal steps every size trains for the same steps");
        };
        let mut out = Vec::new();
        for s in grid(&self.grid) {
            let steps = steps_under(self.config.preset, &self.config.overrides(), &s, w)?;
            if steps < min {
                out.push((s, steps));
            }
        }
        Ok(out)
    }

    /// One line naming what [`CapacityArgs::left_out`] leaves out, if anything.
    pub fn left_out_line(&self) -> Result<Option<String>> {
        let short = self.left_out()?;
        if short.is_empty() {
            return Ok(None);
        }
        let names: Vec<String> = short
            .iter()
            .map(|(s, steps)| format!("{} ({steps} steps)", s.id()))
            .collect();
        Ok(Some(format!(
            "capacity: --min-steps {} leaves out {} of the grid's sizes, which --work {:e} buys fewer steps: {}",
            self.min_steps.unwrap_or(0),
            short.len(),
            self.work_macs.unwrap_or(0.0),
            names.join(", ")
        )))
    }
}
