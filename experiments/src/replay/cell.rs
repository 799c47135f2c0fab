//! One cell of the replay: prune a pretrained model, retrain it, evaluate it at the paper's
//! checkpoints. Pure of file output: it returns the cell's rows.

use std::time::Instant;

use nerf::eval::evaluate_with;
use nerf::{Checkpoint, Scene, Trainer};

use crate::bridge::pruning::{cost, prune_field, MaskHook};
use crate::engine::infer::{Engine, EVAL_SPARSE_BELOW};
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{CellResult, CellSpec, Method, Network, Row, Status, Table};

/// The scenes a cell trains and evaluates on.
pub struct Scenes {
    pub train: Scene,
    pub val: Scene,
    pub test: Scene,
}

/// The paper's checkpoints (paper steps) of a method: every 5k up to 20k (one-shot) or 30k
/// (iterative, whose first 10k prune).
pub fn paper_checkpoints(method: Method) -> Vec<usize> {
    let end = match method {
        Method::OneShot => 20_000,
        Method::Iterative => 30_000,
    };
    (0..=end).step_by(5_000).collect()
}

/// The sparsity a pruned network should have after the pruning event at paper step `t`, if
/// one fires there. One-shot: all at step 0. Iterative (the paper's): round k = 1..10 at
/// step 1000 k prunes to s k/10 of the total, so step 0 is still dense, as in Tables A3/A4.
pub fn pruning_event(method: Method, target: f64, cfg: &ReplayConfig, step: usize) -> Option<f64> {
    match method {
        Method::OneShot => (step == 0).then_some(target),
        Method::Iterative => prune::Schedule::paper_iterative_every(target, cfg.scaled(1_000) as u64)
            .round_at(step as u64)
            .expect("the paper's schedule with a sparsity in [0, 1] is valid"),
    }
}

/// A cell's result and its render of the first test view at every checkpoint.
pub struct CellOutput {
    pub result: CellResult,
    /// (step, test PSNR of that view, image (H, W, 3)).
    pub renders: Vec<(usize, f32, Vec<f32>)>,
    /// The retrained model at the cell's end (where it stopped, for a diverged cell).
    pub checkpoint: Checkpoint,
}

/// Runs one cell from the pretrained checkpoint `pre`.
///
/// A non-finite loss or PSNR ends the cell early with [`Status::Diverged`], a fall to the
/// all-white image with [`Status::Collapsed`], each with a message naming the step: results,
/// saved like any other.
///
/// # Errors
/// Pruning or holding the masks fails, or training fails otherwise (a bug or a stop, not a
/// property of the model): nothing of the cell is a result.
pub fn run_cell(
    spec: &CellSpec,
    cfg: &ReplayConfig,
    pre: &Checkpoint,
    scenes: &Scenes,
    bars: &indicatif::MultiProgress,
) -> anyhow::Result<CellOutput> {
    let t0 = Instant::now();
    let mut trainer = Trainer::resume(pre.clone(), &scenes.train);
    trainer.config.train.seed = spec.seed;
    let mut hook = MaskHook::default();
    let mut evals: Vec<(usize, usize)> = paper_checkpoints(spec.method)
        .into_iter()
        .map(|p| (cfg.scaled(p), p))
        .collect();
    let total = evals.last().map_or(0, |e| e.0);
    if cfg.no_eval {
        evals.clear();
    }
    let bar = nerf::progress::bar_in(bars, total as u64, &spec.id);
    let (mut rows, mut status, mut message) = (Vec::new(), Status::Ok, String::new());
    let mut renders = Vec::new();
    let rc = cfg.nerf.render;
    for step in 0..=total {
        for (net, target) in [(Network::Coarse, spec.coarse), (Network::Fine, spec.fine)] {
            let pruned = spec.network == net || spec.network == Network::Both;
            if let Some(s) = pruned.then(|| pruning_event(spec.method, target, cfg, step)).flatten() {
                let (field, masks) = match net {
                    Network::Coarse => (&mut trainer.model.coarse, &mut hook.coarse),
                    _ => (&mut trainer.model.fine, &mut hook.fine),
                };
                if s > 0.0 {
                    let pruned = if spec.table == Table::Structured {
                        crate::bridge::structured::prune_neurons(field, s, masks)
                    } else {
                        prune_field(field, s, masks)
                    };
                    if let Err(e) = pruned {
                        anyhow::bail!("cell {}: pruning at step {step}: {e}", spec.id);
                    }
                }
            }
        }
        if let Some(&(_, paper_step)) = evals.iter().find(|e| e.0 == step) {
            // The inference engine renders what the training-time forward pass does (tested
            // to 1e-4), faster.
            let coarse = Engine::from_field(&trainer.model.coarse, EVAL_SPARSE_BELOW);
            let fine = Engine::from_field(&trainer.model.fine, EVAL_SPARSE_BELOW);
            let views = Some(cfg.eval_views);
            let (test, mut images) = evaluate_with(&coarse, &fine, &rc, &scenes.test, views, false);
            renders.push((step, test.views[0].psnr, images.swap_remove(0)));
            let (val, _) = evaluate_with(&coarse, &fine, &rc, &scenes.val, views, false);
            let c = cost(&trainer.model, rc.n_coarse, rc.n_fine);
            rows.push(Row {
                cell: spec.id.clone(),
                table: spec.table,
                network: spec.network,
                method: spec.method,
                target_coarse: spec.coarse,
                target_fine: spec.fine,
                seed: spec.seed,
                step,
                paper_step,
                sparsity_coarse: c.sparsity_coarse,
                sparsity_fine: c.sparsity_fine,
                nonzero_params: c.nonzero_params,
                removed_frac: c.removed_frac,
                nonzero_macs_per_ray: c.nonzero_macs_per_ray,
                psnr_test: test.mean_psnr as f64,
                psnr_val: val.mean_psnr as f64,
                ssim_test: test.mean_ssim as f64,
                wall_s: t0.elapsed().as_secs_f64(),
            });
            if !test.mean_psnr.is_finite() || !val.mean_psnr.is_finite() {
                status = Status::Diverged;
                message = format!("non-finite PSNR at step {step}");
                break;
            }
        }
        if step == total {
            break;
        }
        match trainer.step(&mut hook) {
            Ok(s) => {
                bar.set_position(step as u64 + 1);
                bar.set_message(format!("psnr {:.2}", s.psnr_fine));
            }
            Err(e @ nerf::NerfError::Diverged { .. }) => {
                status = Status::Diverged;
                message = format!("step {step}: {e}");
                break;
            }
            Err(e @ nerf::NerfError::Collapsed { .. }) => {
                status = Status::Collapsed;
                message = format!("step {step}: {e}");
                break;
            }
            Err(e) => anyhow::bail!("cell {}: training at step {step}: {e}", spec.id),
        }
        if let Some(e) = &hook.error {
            anyhow::bail!("cell {}: holding masks at step {step}: {e}", spec.id);
        }
    }
    bar.finish_and_clear();
    Ok(CellOutput {
        result: CellResult {
            spec: spec.clone(),
            config_hash: cfg.hash(),
            status,
            message,
            rows,
            threads: rayon::current_num_threads(),
        },
        renders,
        checkpoint: trainer.checkpoint(),
    })
}
