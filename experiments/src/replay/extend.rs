//! A finished cell under another stop setting (`--until-converged`, `--noise-db`): read cut
//! short where that setting would have stopped it, or continued from where it stopped.
//!
//! A cell's checkpoints do not depend on how far it retrains (a step's random draws depend
//! only on the seed and the step), so a cell retrained longer holds, row for row, the
//! checkpoints of every shorter run; which of them a run under a setting reaches is decided
//! by walking the stop rule along them. A cell that stopped too soon for the setting now
//! asked for goes on from its retrained model (Adam's state and the step are in it) and its
//! masks, kept beside it when it finished.

use std::path::Path;

use anyhow::Context;
use nerf::Checkpoint;
use prune::{Mask, MaskSet};

use crate::replay::cell::{extends, paper_checkpoints};
use crate::replay::partial::{Progress, Resumed};
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{CellResult, Network, Status, Table};

/// The files beside a finished cell's `model.safetensors` holding its masks.
pub const MASK_FILES: [&str; 2] = ["coarse-masks.safetensors", "fine-masks.safetensors"];

/// A finished cell read under a config's stop setting.
#[derive(Clone, Debug, PartialEq)]
pub enum Reading {
    /// What a run under the setting gives (the rows past where it would stop left out).
    Done(CellResult),
    /// The setting retrains it further than it went: the cell as it is, to go on.
    Continue(CellResult),
}

/// `result` as a run under `cfg`'s stop setting would have left it.
///
/// A cell that diverged or collapsed is taken as it is (it stopped on its own, not by the
/// rule), as is a cell with no checkpoints or one scored nowhere (`no_eval`).
pub fn view(mut result: CellResult, cfg: &ReplayConfig) -> Reading {
    let Some(first) = result.rows.first() else {
        return Reading::Done(result);
    };
    if result.status != Status::Ok || cfg.no_eval {
        return Reading::Done(result);
    }
    let paper_end = paper_checkpoints(first.method).last().copied().unwrap_or(0);
    let rows = &result.rows;
    let mut n = rows.iter().take_while(|r| r.paper_step <= paper_end).count();
    loop {
        if !cfg.until_converged.is_some_and(|u| extends(&rows[..n], u, paper_end)) {
            result.rows.truncate(n);
            return Reading::Done(result);
        }
        if n == rows.len() {
            return Reading::Continue(result);
        }
        n += 1;
    }
}

/// The state to continue `result` from, read from its folder `dir`, as a save at its last
/// checkpoint (already scored, so not scored again; its rows kept, more added). `None`, said
/// on stderr, where it cannot be continued exactly: a model missing, damaged or at another
/// step than the cell's last checkpoint (`pre` is the pretrained model it started from),
/// another thread count, or masks damaged or neither kept nor recoverable. The cell then
/// starts again, and its finish writes every one of those files anew.
///
/// Cells finished before their masks were kept beside the model have them recovered from
/// the model's zeros, for the tables whose masks are exactly their weight matrices' zeros
/// (the paper's magnitude tables and CFP); the recovered sparsity must be the cell's target.
pub fn continuation(dir: &Path, result: CellResult, pre: &Checkpoint, threads: usize) -> Option<Resumed> {
    let id = &result.spec.id;
    let say = |why: &str| eprintln!("note: cell {id} cannot be continued ({why}); it starts again");
    if result.threads != threads {
        say(&format!("it ran on {} threads, this run on {threads}", result.threads));
        return None;
    }
    let model = dir.join("model.safetensors");
    if !model.is_file() {
        say("its retrained model is missing");
        return None;
    }
    let checkpoint = match Checkpoint::load(&model) {
        Ok(c) if c.config == pre.config => c,
        Ok(_) => {
            say("its retrained model is of another configuration than its pretrained one");
            return None;
        }
        Err(e) => {
            say(&format!("its retrained model does not load: {e}"));
            return None;
        }
    };
    let last = result.rows.last().map_or(0, |r| r.step);
    if checkpoint.step != pre.step + last {
        say(&format!(
            "its model is at retraining step {}, its last checkpoint at {last}",
            checkpoint.step.saturating_sub(pre.step)
        ));
        return None;
    }
    let [c, f] = MASK_FILES.map(|m| dir.join(m));
    let masks = if c.is_file() && f.is_file() {
        let load = |p: &Path| prune::load_masks(p).with_context(|| format!("{}", p.display()));
        load(&c)
            .and_then(|c| Ok((c, load(&f)?)))
            .map_err(|e| format!("its masks do not load: {e:#}"))
    } else {
        recovered(&result, &checkpoint)
    };
    match masks {
        Ok((coarse, fine)) => {
            let rows = result.rows;
            let last = rows.last()?;
            let progress = Progress {
                config_hash: result.config_hash,
                threads,
                step: last.step,
                total: last.step,
                evals: rows.iter().map(|r| (r.step, r.paper_step)).collect(),
                wall_s: last.wall_s,
                rows,
            };
            Some(Resumed {
                progress,
                checkpoint,
                coarse,
                fine,
                movement: [None, None],
            })
        }
        Err(why) => {
            say(&why);
            None
        }
    }
}

/// The masks of a magnitude-table cell from its model's zeros: every weight matrix of each
/// pruned network, kept where nonzero.
fn recovered(result: &CellResult, checkpoint: &Checkpoint) -> Result<(MaskSet, MaskSet), String> {
    let spec = &result.spec;
    if !matches!(spec.table, Table::A1 | Table::A2 | Table::A3 | Table::A4 | Table::Cfp) {
        return Err(format!(
            "no masks kept, and table {} masks more than zeros show",
            spec.table.name()
        ));
    }
    let mut out = [MaskSet::new(), MaskSet::new()];
    for (i, (net, field, target)) in [
        (Network::Coarse, &checkpoint.model.coarse, spec.coarse),
        (Network::Fine, &checkpoint.model.fine, spec.fine),
    ]
    .into_iter()
    .enumerate()
    {
        if !(spec.network == net || spec.network == Network::Both) || target == 0.0 {
            continue;
        }
        for p in field.params.params.iter().filter(|p| p.name.ends_with("weight")) {
            let keep = p.data.iter().map(|&w| w != 0.0).collect();
            let m = Mask::from_keep(&p.name, p.shape.clone(), keep).map_err(|e| e.to_string())?;
            out[i].insert(p.name.clone(), m);
        }
        let s = out[i].sparsity();
        if (s - target).abs() > 0.01 {
            return Err(format!(
                "the {} network's zeros give sparsity {s:.4}, not its {target}",
                net.name()
            ));
        }
    }
    let [c, f] = out;
    Ok((c, f))
}
