//! One cell of the replay: prune a pretrained model, retrain it, evaluate it at the paper's
//! checkpoints. Pure of file output: it returns the cell's rows.

use std::time::Instant;

use nerf::eval::evaluate_with;
use nerf::{Checkpoint, Scene, Trainer};

use crate::bridge::pruning::{cost, MaskHook};
use crate::engine::infer::{Engine, EVAL_SPARSE_BELOW};
use crate::replay::convergence::{Rule, Trend};
use crate::replay::paper::{
    PAPER_CHECKPOINT_EVERY, PAPER_ITERATIVE_PRUNING_END, PAPER_ITERATIVE_STEPS, PAPER_ONE_SHOT_STEPS, PAPER_ROUND_EVERY,
};
use crate::replay::partial::{Partial, Progress, Resumed};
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
        Method::OneShot => PAPER_ONE_SHOT_STEPS,
        Method::Iterative => PAPER_ITERATIVE_STEPS,
    };
    (0..=end).step_by(CHECKPOINT_EVERY).collect()
}

/// Whether a row is at one of the paper's checkpoints (not past its length).
pub fn within_paper(r: &Row) -> bool {
    paper_checkpoints(r.method)
        .last()
        .is_some_and(|&end| r.paper_step <= end)
}

/// The paper step of a method's last pruning event: checkpoints from here on are retrained
/// at the cell's final sparsity (the ones the convergence rule looks at).
pub fn last_pruning_step(method: Method) -> usize {
    match method {
        Method::OneShot => 0,
        Method::Iterative => PAPER_ITERATIVE_PRUNING_END,
    }
}

/// The paper's interval between checkpoints, in paper steps; retraining past the paper's
/// length goes on by this much at a time.
pub const CHECKPOINT_EVERY: usize = PAPER_CHECKPOINT_EVERY;

/// The last paper step a cell whose paper length ends at `paper_end` may reach under
/// `--until-converged cap`: `cap` times that length, down to a whole checkpoint interval.
pub fn cap_paper_step(paper_end: usize, cap: f64) -> usize {
    ((paper_end as f64 * cap) as usize / CHECKPOINT_EVERY) * CHECKPOINT_EVERY
}

/// Whether a cell retrained until converged under `u` goes on past its checkpoints so far
/// (`rows`, the last at the current end), its paper length ending at `paper_end`: another
/// interval fits under the cap, [`still_rising`] says so and, from twice the paper's length
/// on, [`projected_end`] puts its convergence within the cap (a cell whose gain per doubling
/// does not shrink fast enough stops there, still rising, rather than spend the cap on
/// checkpoints that cannot decide anything). The one decision a run makes and
/// `extend.rs`'s view of a finished cell replays; at a cap of 2 or less the projection never
/// decides (the cap comes first).
pub fn extends(rows: &[Row], u: crate::replay::preset::UntilConverged, paper_end: usize) -> bool {
    let cap = cap_paper_step(paper_end, u.cap);
    let Some(last) = rows.last() else {
        return false;
    };
    last.paper_step + CHECKPOINT_EVERY <= cap
        && still_rising(rows, u.rule())
        && (last.paper_step < 2 * paper_end || projected_end(rows, u.rule()).is_some_and(|end| end <= cap))
}

/// The trends of a cell's score `f` (by step, from its last pruning event on): over the half
/// before the last and over the last half. Each half is one doubling of the retraining since
/// that event, so a curve rising like the log of its steps gains the same across both.
pub fn halves(rows: &[Row], f: fn(&Row) -> f64) -> (Option<Trend>, Option<Trend>) {
    let Some(first) = rows.first() else {
        return (None, None);
    };
    let from = last_pruning_step(first.method);
    let pts: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.paper_step >= from)
        .map(|r| (r.step as f64, f(r)))
        .collect();
    let mid = pts
        .first()
        .zip(pts.last())
        .map_or(0.0, |(a, b)| a.0 + (b.0 - a.0) / 2.0);
    let first_half: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.0 <= mid).collect();
    (Trend::of(&first_half), Trend::of(&pts))
}

/// For a cell whose test or val score is still rising by `rule`: the paper step by which
/// every rising score's gain per doubling would fall under the rule's material gain, if each
/// further doubling gained the last one's share of the one before
/// ([`crate::replay::convergence::projected_convergence`]); `None` where a rising score's
/// gains are not shrinking, or nothing is rising.
pub fn projected_end(rows: &[Row], rule: Rule) -> Option<usize> {
    let last = rows.last()?;
    let from = last_pruning_step(last.method);
    let mut end = None;
    for f in [|r: &Row| r.psnr_test, |r: &Row| r.psnr_val] {
        let (prev, now) = halves(rows, f);
        let Some(now) = now.filter(|t| rule.rising(t)) else {
            continue;
        };
        let at = crate::replay::convergence::projected_convergence(
            from,
            last.paper_step - from,
            now.gain_db,
            prev?.gain_db,
            rule.material_db,
        )?;
        end = Some(end.map_or(at, |e: usize| e.max(at)));
    }
    end
}

/// Whether a cell's checkpoints so far (its rows, by step) are still rising by `rule`, on
/// test or on val: the trend over the last half of those at its final sparsity. `false`
/// where there are too few to draw a trend.
pub fn still_rising(rows: &[Row], rule: Rule) -> bool {
    let Some(first) = rows.first() else {
        return false;
    };
    let from = last_pruning_step(first.method);
    let done: Vec<&Row> = rows.iter().filter(|r| r.paper_step >= from).collect();
    let trend = |f: fn(&Row) -> f64| Trend::of(&done.iter().map(|r| (r.step as f64, f(r))).collect::<Vec<_>>());
    [trend(|r| r.psnr_test), trend(|r| r.psnr_val)]
        .iter()
        .flatten()
        .any(|t| rule.rising(t))
}

/// The sparsity a pruned network should have after the pruning event at paper step `t`, if
/// one fires there. One-shot: all at step 0. Iterative (the paper's): round k = 1..10 at
/// step 1000 k prunes to s k/10 of the total, so step 0 is still dense, as in Tables A3/A4.
pub fn pruning_event(method: Method, target: f64, cfg: &ReplayConfig, step: usize) -> Option<f64> {
    match method {
        Method::OneShot => (step == 0).then_some(target),
        Method::Iterative => prune::Schedule::paper_iterative_every(target, cfg.scaled(PAPER_ROUND_EVERY) as u64)
            .round_at(step as u64)
            .expect("the paper's schedule with a sparsity in [0, 1] is valid"),
    }
}

/// Where a resumable cell saves its progress, and the stop it listens to.
pub struct Persist<'a> {
    pub partial: Partial,
    /// A finished cell to go on from (a longer cap or a lower noise asks more of it), as a
    /// save at its last checkpoint (that checkpoint already scored), used where there is no
    /// save of a later point.
    pub continues: Option<Resumed>,
    /// Where the renders of the checkpoints before a save are written at the save (the
    /// names the finished cell's are written under).
    pub renders_dir: std::path::PathBuf,
    pub stop: &'a crate::runtime::stop::Stop,
}

/// Writes a cell's renders of the first test view, (step, PSNR, image) each, into `dir` as
/// `test0_step<step>_psnr<psnr>.png` (the names Figs. 7-9 read back).
///
/// # Errors
/// A render cannot be written.
pub fn save_renders(dir: &std::path::Path, renders: &[(usize, f32, Vec<f32>)], test: &Scene) -> nerf::Result<()> {
    let (w, h) = (test.camera.width, test.camera.height);
    for (step, psnr, img) in renders {
        nerf::save_png(&dir.join(format!("test0_step{step:06}_psnr{psnr:.2}.png")), img, w, h)?;
    }
    Ok(())
}

/// A cell's result and its render of the first test view at every checkpoint.
pub struct CellOutput {
    pub result: CellResult,
    /// (step, test PSNR of that view, image (H, W, 3)); with [`Persist`], those made since the
    /// last save (earlier ones are on disk already).
    pub renders: Vec<(usize, f32, Vec<f32>)>,
    /// The retrained model at the cell's end (where it stopped, for a diverged cell).
    pub checkpoint: Checkpoint,
    /// The coarse and the fine network's masks at the end (kept beside the model, so a
    /// longer cap can continue the cell).
    pub masks: [prune::MaskSet; 2],
}

/// Runs one cell from the pretrained checkpoint `pre`: to the paper's length, then (with
/// [`ReplayConfig::until_converged`]) a checkpoint interval at a time while
/// [`still_rising`], up to the cap; rows past the paper's length carry their paper step.
///
/// A non-finite loss or PSNR ends the cell early with [`Status::Diverged`], a fall to the
/// all-white image with [`Status::Collapsed`], each with a message naming the step: results,
/// saved like any other.
///
/// With `persist`, the cell resumes from its last save (or else goes on from the finished
/// cell it continues) and saves after every evaluated checkpoint and when a stop is asked
/// for (then returns [`crate::runtime::stop::Stopped`]). A checkpoint already scored is not
/// scored again.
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
    persist: Option<&Persist<'_>>,
) -> anyhow::Result<CellOutput> {
    let t0 = Instant::now();
    let threads = rayon::current_num_threads();
    let hash = cfg.hash();
    let mut trainer = Trainer::resume(pre.clone(), &scenes.train);
    trainer.config.train.seed = spec.seed;
    let mut hook = MaskHook::default();
    if spec.table == Table::Movement {
        // The networks it prunes keep movement scores from the first retraining step.
        for (kept, net) in hook.movement.iter_mut().zip([Network::Coarse, Network::Fine]) {
            if spec.network == net || spec.network == Network::Both {
                *kept = Some(prune::Movement::new());
            }
        }
    }
    let mut evals: Vec<(usize, usize)> = paper_checkpoints(spec.method)
        .into_iter()
        .map(|p| (cfg.scaled(p), p))
        .collect();
    let paper_end = evals.last().map_or(0, |e| e.1);
    if cfg.no_eval {
        evals.clear();
    }
    let mut total = cfg.scaled(paper_end);
    let (mut rows, mut step, mut wall0) = (Vec::new(), 0, 0.0);
    let saved = persist.map(|p| p.partial.load(cfg, threads)).transpose()?.flatten();
    let continued = saved.is_none();
    if let Some(r) = saved.or_else(|| persist.and_then(|p| p.continues.clone())) {
        trainer = Trainer::resume(r.checkpoint, &scenes.train);
        // A continued cell comes without movement scores: past its last pruning event they
        // are no longer used.
        (hook.coarse, hook.fine, hook.movement) = (r.coarse, r.fine, r.movement);
        let p = r.progress;
        (evals, total, rows, step, wall0) = (p.evals, p.total, p.rows, p.step, p.wall_s);
        bars.suspend(|| {
            if continued {
                eprintln!("cell {}: continued from retraining step {step}", spec.id);
            } else {
                eprintln!("cell {}: resumed at retraining step {step} of {total}", spec.id);
            }
        });
    }
    let bar = nerf::progress::bar_in(bars, total as u64, &spec.id);
    bar.set_position(step as u64);
    // A resumed cell's rate and ETA count from here, not from a jump to `step`.
    bar.reset_eta();
    let (mut status, mut message) = (Status::Ok, String::new());
    let mut renders: Vec<(usize, f32, Vec<f32>)> = Vec::new();
    let rc = cfg.nerf.render;
    loop {
        let mut evaluated = false;
        for (net, target) in [(Network::Coarse, spec.coarse), (Network::Fine, spec.fine)] {
            let pruned = spec.network == net || spec.network == Network::Both;
            if let Some(s) = pruned.then(|| pruning_event(spec.method, target, cfg, step)).flatten() {
                let (field, masks) = match net {
                    Network::Coarse => (&mut trainer.model.coarse, &mut hook.coarse),
                    _ => (&mut trainer.model.fine, &mut hook.fine),
                };
                if s > 0.0 {
                    let scores = hook.movement[usize::from(net == Network::Fine)].as_ref();
                    if let Err(e) = crate::replay::choice::prune_for(spec, net, field, s, masks, scores) {
                        anyhow::bail!("cell {}: pruning at step {step}: {e:#}", spec.id);
                    }
                }
            }
        }
        let scored = rows.last().is_some_and(|r| r.step == step);
        if let Some(&(_, paper_step)) = evals.iter().find(|e| e.0 == step).filter(|_| !scored) {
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
                wall_s: wall0 + t0.elapsed().as_secs_f64(),
                status: Status::Ok,
            });
            evaluated = true;
            if !test.mean_psnr.is_finite() || !val.mean_psnr.is_finite() {
                status = Status::Diverged;
                message = format!("non-finite PSNR at step {step}");
                break;
            }
        }
        if step == total {
            // Retrain another checkpoint interval while the rule says it is still rising.
            let Some(u) = cfg.until_converged.filter(|_| !cfg.no_eval) else {
                break;
            };
            if !extends(&rows, u, paper_end) {
                break;
            }
            let next = evals.last().map_or(0, |e| e.1) + CHECKPOINT_EVERY;
            total = cfg.scaled(next);
            evals.push((total, next));
            bar.set_length(total as u64);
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
        step += 1;
        if let Some(p) = persist {
            let stopping = p.stop.requested();
            if evaluated || stopping {
                let progress = Progress {
                    config_hash: hash.clone(),
                    threads,
                    step,
                    total,
                    evals: evals.clone(),
                    rows: rows.clone(),
                    wall_s: wall0 + t0.elapsed().as_secs_f64(),
                };
                save_renders(&p.renders_dir, &renders, &scenes.test)?;
                renders.clear();
                p.partial.save(
                    &progress,
                    &trainer.checkpoint(),
                    &hook.coarse,
                    &hook.fine,
                    &hook.movement,
                )?;
            }
            if stopping {
                bar.abandon();
                return Err(crate::runtime::stop::Stopped.into());
            }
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
            threads,
        },
        renders,
        checkpoint: trainer.checkpoint(),
        masks: [hook.coarse, hook.fine],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: Method, paper_step: usize, test: f64, val: f64) -> Row {
        Row {
            cell: "c".into(),
            table: Table::A1,
            network: Network::Coarse,
            method,
            target_coarse: 0.9,
            target_fine: 0.0,
            seed: 0,
            step: paper_step / 25,
            paper_step,
            sparsity_coarse: 0.9,
            sparsity_fine: 0.0,
            nonzero_params: 1,
            removed_frac: 0.4,
            nonzero_macs_per_ray: 1,
            psnr_test: test,
            psnr_val: val,
            ssim_test: 0.5,
            wall_s: 0.0,
            status: Status::Ok,
        }
    }

    fn curve(method: Method, test: &[f64], val: &[f64]) -> Vec<Row> {
        test.iter()
            .zip(val)
            .enumerate()
            .map(|(i, (&t, &v))| row(method, i * CHECKPOINT_EVERY, t, v))
            .collect()
    }

    /// From twice the paper's length on, a cell goes on only where its gains per doubling
    /// shrink fast enough to converge within the cap.
    #[test]
    fn a_cell_past_twice_its_length_goes_on_only_when_projected_to_converge_within_the_cap() {
        use crate::replay::preset::UntilConverged;
        let upto = |n: usize, f: &dyn Fn(f64) -> f64| {
            let v: Vec<f64> = (0..n).map(|i| f((i * CHECKPOINT_EVERY) as f64)).collect();
            curve(Method::OneShot, &v, &v)
        };
        let at = |cap| UntilConverged::new(cap, 0.0).unwrap();
        // Rising linearly: each doubling gains twice the one before; never converges.
        let linear = |t: f64| 10.0 + t / 10_000.0;
        assert!(
            extends(&upto(8, &linear), at(4.0), 20_000),
            "35k: under twice the length"
        );
        assert!(!extends(&upto(9, &linear), at(4.0), 20_000), "40k: not converging");
        // 20 - 5 e^(-t/10k): +1.16 over 10k..20k, +0.59 over 20k..40k, so +0.25 by 160k.
        let saturating = |t: f64| 20.0 - 5.0 * (-t / 10_000.0).exp();
        let rows = upto(9, &saturating);
        assert_eq!(projected_end(&rows, Rule::at(0.0)), Some(160_000));
        assert!(!extends(&rows, at(4.0), 20_000), "projected past 4x");
        assert!(extends(&rows, at(8.0), 20_000), "projected within 8x");
        // At a cap of 2 the cap decides first: unchanged runs.
        assert!(!extends(&rows, at(2.0), 20_000));
    }

    #[test]
    fn a_cell_is_still_rising_when_its_test_or_val_trend_is() {
        let rule = Rule::at(0.0);
        // One-shot, 0..20k: the last half (10k, 15k, 20k) gains 0.4 on test.
        let rising = curve(
            Method::OneShot,
            &[10.0, 20.0, 20.0, 20.2, 20.4],
            &[10.0, 20.0, 20.0, 20.0, 20.0],
        );
        assert!(still_rising(&rising, rule));
        // The same rise on val alone is still rising; flat on both is not.
        let on_val = curve(
            Method::OneShot,
            &[10.0, 20.0, 20.0, 20.0, 20.0],
            &[10.0, 20.0, 20.0, 20.2, 20.4],
        );
        assert!(still_rising(&on_val, rule));
        let flat = curve(
            Method::OneShot,
            &[10.0, 20.0, 20.0, 20.1, 20.0],
            &[10.0, 20.0, 20.0, 20.0, 20.1],
        );
        assert!(!still_rising(&flat, rule));
        // At 0.2 dB of noise the 0.4 dB rise is within its error: not shown to rise.
        assert!(!still_rising(&rising, Rule::at(0.2)));
        // Iterative: checkpoints before its last pruning round (10k) are not looked at; the
        // climb from 0 to 10k is pruning's, and 10k..30k is flat.
        let iterative = curve(
            Method::Iterative,
            &[30.0, 25.0, 27.0, 27.1, 27.0, 27.05, 27.0],
            &[30.0, 25.0, 27.0, 27.0, 27.1, 27.0, 27.0],
        );
        assert!(!still_rising(&iterative, rule));
        assert!(!still_rising(&[], rule));
        assert!(within_paper(&row(Method::OneShot, 20_000, 0.0, 0.0)));
        assert!(!within_paper(&row(Method::OneShot, 25_000, 0.0, 0.0)));
        assert!(within_paper(&row(Method::Iterative, 30_000, 0.0, 0.0)));
    }
}
