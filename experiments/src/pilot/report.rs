//! The pilot's table (`pilot.csv`, `pilot.md`), its curves (`curves.csv`) and a chart of the
//! curves against training seconds.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

use super::criteria::{self, judge, Judgement};
use super::guidance::HIGH_SPARSITY;
use super::run::PilotRun;
use super::Candidate;
use crate::plots::{self, Chart, Series};

/// One row of `pilot.csv`: a run, its cost and its criteria.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    pub candidate: String,
    pub scene: String,
    pub depth: usize,
    pub width: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub rays: usize,
    pub steps: usize,
    pub seed: u64,
    pub ending: String,
    pub threads: usize,
    pub kernel: String,
    /// Network arithmetic of the whole run, forward and backward (TFLOP).
    pub train_tflop: f64,
    pub train_s: f64,
    pub val_db: Option<f64>,
    pub white_db: f64,
    pub above_white_db: Option<f64>,
    pub plateau_gain_db: Option<f64>,
    pub even_db: Option<f64>,
    pub untrained_coarse_db: Option<f64>,
    pub control_cost_db: Option<f64>,
    pub row_weights_95: f64,
    /// What removing the guidance costs at the last point (model minus evenly spaced samples).
    pub guidance_cost_db: Option<f64>,
    /// Coarse one-shot 95% before retraining at the last point, and its drop.
    pub coarse95_db: Option<f64>,
    pub coarse95_drop_db: Option<f64>,
    /// Training seconds per step (one lane of `threads` threads, evaluation not included).
    pub s_per_step: f64,
    /// Training steps of one seed's replay at this candidate (pretraining and every cell's
    /// retraining at the paper's lengths, scaled), and their hours at `s_per_step`.
    pub replay_steps: usize,
    pub replay_h: f64,
    pub plateau_ok: bool,
    pub above_white_ok: bool,
    pub control_ok: bool,
    pub row_weights_ok: bool,
    pub guidance_ok: bool,
    pub coarse95_ok: bool,
    /// The first four criteria (the pilot's before the guidance ones).
    pub testable_old: bool,
    pub testable: bool,
}

/// Training steps of one seed's replay of candidate `c`: its pretraining plus every cell of
/// the paper's study retrained for the paper's length scaled as the replay scales it.
pub fn replay_steps(c: &Candidate) -> usize {
    let mut cfg = crate::replay::preset::ReplayConfig::for_preset(nerf::Preset::Testable);
    cfg.nerf = c.config(0);
    cfg.time_scale = c.steps as f64 / crate::replay::preset::PAPER_PRETRAIN_STEPS as f64;
    let cells = crate::replay::study::replay_cells(&cfg, &[0], None).unwrap_or_default();
    let retrain: usize = cells
        .iter()
        .map(|cell| {
            let last = crate::replay::cell::paper_checkpoints(cell.method).last().copied();
            cfg.scaled(last.unwrap_or(0))
        })
        .sum();
    c.steps + retrain
}

/// The row of a run.
pub fn row(r: &PilotRun) -> Row {
    let c = &r.candidate;
    let cfg = c.config(r.seed);
    let g = r.final_guidance();
    let j: Judgement = judge(
        &r.curve(),
        c.steps,
        r.white_db,
        r.controls.map(|k| k.cost_db()),
        g,
        &cfg.field,
    );
    let last_step = r.points.last().map_or(0, |p| p.step);
    let s_per_step = if last_step > 0 {
        r.train_s() / last_step as f64
    } else {
        f64::NAN
    };
    let replay = replay_steps(c);
    Row {
        candidate: c.id(),
        scene: c.scene.clone(),
        depth: c.depth,
        width: c.width,
        n_coarse: c.n_coarse,
        n_fine: c.n_fine,
        rays: c.rays,
        steps: c.steps,
        seed: r.seed,
        ending: format!("{:?}", r.ending).to_lowercase(),
        threads: r.threads,
        kernel: r.kernel.clone(),
        train_tflop: c.train_flop() / 1e12,
        train_s: r.train_s(),
        val_db: r.final_db(),
        white_db: r.white_db,
        above_white_db: j.above_white.value,
        plateau_gain_db: j.plateau.value,
        even_db: r.controls.map(|k| k.even_db),
        untrained_coarse_db: r.controls.map(|k| k.untrained_coarse_db),
        control_cost_db: j.control.value,
        row_weights_95: criteria::row_weights(&cfg.field, HIGH_SPARSITY).0,
        guidance_cost_db: j.guidance.value,
        coarse95_db: g.map(|g| g.coarse95_db),
        coarse95_drop_db: j.coarse95.value,
        s_per_step,
        replay_steps: replay,
        replay_h: replay as f64 * s_per_step / 3600.0,
        plateau_ok: j.plateau.pass,
        above_white_ok: j.above_white.pass,
        control_ok: j.control.pass,
        row_weights_ok: j.row_weights.pass,
        guidance_ok: j.guidance.pass,
        coarse95_ok: j.coarse95.pass,
        testable_old: j.testable_old(),
        testable: j.testable(),
    }
}

fn num(v: Option<f64>, prec: usize) -> String {
    v.map_or("—".into(), |v| format!("{v:.prec$}"))
}

fn mark(ok: bool) -> &'static str {
    if ok {
        "yes"
    } else {
        "**no**"
    }
}

/// `pilot.md`: the table, one row per run, and what each column means.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from("# Pilot: which configuration makes the paper's claims testable?\n\n");
    s.push_str(&format!(
        "Criteria (judged on `val`, every view): **plateau** — at most {} dB gained over the last quarter of training; \
         **white** — at least {} dB above the all-white image; **coarse** — removing the coarse network's \
         guidance (evenly spaced fine samples, or an untrained coarse network) costs at least {} dB; \
         **rows** — pruning {:.0}% per layer leaves at least {} weights per output row on average; \
         **guided** — evenly spaced fine samples alone cost at least {} dB; **c95** — coarse one-shot {:.0}% \
         loses at least {} dB before retraining (the paper: 10.3 dB). *old* is the first four, *all* every one. \
         That retrained cells converge is judged by the replay itself. *s/step* is one lane's training \
         seconds per step; *replay h* one seed's replay training at that rate (pretraining and every cell \
         at the paper's lengths, scaled; renders not included).\n\n",
        criteria::PLATEAU_DB,
        criteria::ABOVE_WHITE_DB,
        criteria::CONTROL_DB,
        HIGH_SPARSITY * 100.0,
        criteria::ROW_WEIGHTS,
        criteria::GUIDANCE_DB,
        HIGH_SPARSITY * 100.0,
        criteria::COARSE95_DB,
    ));
    s.push_str("| candidate | seed | TFLOP | train s | s/step | replay h | val dB | above white | last-quarter gain | even / untrained / c95 dB | guidance removed | untrained | c95 drop | rows @95% | plateau | white | coarse | rows | guided | c95 | old | all |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let untrained_cost = r.val_db.zip(r.untrained_coarse_db).map(|(v, u)| v - u);
        s.push_str(&format!(
            "| {}{} | {} | {:.1} | {:.0} | {:.4} | {:.2} | {} | {} | {} | {} / {} / {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.candidate,
            if r.ending == "finished" {
                String::new()
            } else {
                format!(" ({})", r.ending)
            },
            r.seed,
            r.train_tflop,
            r.train_s,
            r.s_per_step,
            r.replay_h,
            num(r.val_db, 2),
            num(r.above_white_db, 2),
            num(r.plateau_gain_db, 2),
            num(r.even_db, 2),
            num(r.untrained_coarse_db, 2),
            num(r.coarse95_db, 2),
            num(r.guidance_cost_db, 2),
            num(untrained_cost, 2),
            num(r.coarse95_drop_db, 2),
            r.row_weights_95,
            mark(r.plateau_ok),
            mark(r.above_white_ok),
            mark(r.control_ok),
            mark(r.row_weights_ok),
            mark(r.guidance_ok),
            mark(r.coarse95_ok),
            if r.testable_old { "yes" } else { "no" },
            if r.testable { "**yes**" } else { "no" },
        ));
    }
    let testable = rows.iter().filter(|r| r.testable).count();
    let old = rows.iter().filter(|r| r.testable_old).count();
    s.push_str(&format!(
        "\n{testable} of {} runs meet every criterion; {old} the first four.\n",
        rows.len()
    ));
    let ext = extrapolations(rows);
    if !ext.is_empty() {
        s.push_str(&format!(
            "\n## What {} dB above white would cost\n\nFrom runs of one configuration at two lengths (same seed): the dB gained per doubling of the steps, and the steps (and seconds, at the longer run's rate) that gain would need to reach the bar, if it held. An extrapolation, not a measurement.\n\n| configuration | steps | val dB | gain per doubling | dB short | steps needed | seconds needed |\n|---|---|---|---|---|---|---|\n",
            criteria::ABOVE_WHITE_DB
        ));
        for e in ext {
            s.push_str(&format!(
                "| {} | {} → {} | {:.2} → {:.2} | {:.2} | {:.2} | {} | {} |\n",
                e.config,
                e.short_steps,
                e.long_steps,
                e.short_db,
                e.long_db,
                e.gain_per_doubling,
                e.short_of_bar,
                e.steps_needed.map_or("never (no gain)".into(), |v| format!("{v:.0}")),
                e.seconds_needed.map_or("—".into(), |v| format!("{v:.0}")),
            ));
        }
    }
    s
}

/// An extrapolation of the distance-above-white criterion from one configuration at two
/// lengths.
#[derive(Clone, Debug, PartialEq)]
pub struct Extrapolation {
    /// The candidate's id without its steps.
    pub config: String,
    pub short_steps: usize,
    pub long_steps: usize,
    pub short_db: f64,
    pub long_db: f64,
    pub gain_per_doubling: f64,
    /// dB the longer run is below the bar (negative: above it).
    pub short_of_bar: f64,
    /// Steps at which the gain per doubling would reach the bar; `None` without gain.
    pub steps_needed: Option<f64>,
    pub seconds_needed: Option<f64>,
}

/// Every pair of finished runs that differ only in their steps (same scene, shape, samples,
/// rays and seed), shortest against longest (pure).
pub fn extrapolations(rows: &[Row]) -> Vec<Extrapolation> {
    let key = |r: &Row| (r.scene.clone(), r.depth, r.width, r.n_coarse, r.n_fine, r.rays, r.seed);
    let mut out = Vec::new();
    let mut seen = Vec::new();
    for r in rows {
        let k = key(r);
        if seen.contains(&k) {
            continue;
        }
        seen.push(k.clone());
        let mut same: Vec<&Row> = rows.iter().filter(|q| key(q) == k && q.val_db.is_some()).collect();
        same.sort_by_key(|q| q.steps);
        let (Some(short), Some(long)) = (same.first(), same.last()) else {
            continue;
        };
        if short.steps == long.steps {
            continue;
        }
        let (a, b) = (short.val_db.unwrap_or(f64::NAN), long.val_db.unwrap_or(f64::NAN));
        let gain = (b - a) / (long.steps as f64 / short.steps as f64).log2();
        let short_of_bar = long.white_db + criteria::ABOVE_WHITE_DB - b;
        let steps_needed = (gain > 0.0).then(|| long.steps as f64 * 2f64.powf(short_of_bar.max(0.0) / gain));
        let per_step = long.train_s / long.steps as f64;
        out.push(Extrapolation {
            config: format!("{} {}x{} {}+{} r{} seed {}", k.0, k.1, k.2, k.3, k.4, k.5, k.6),
            short_steps: short.steps,
            long_steps: long.steps,
            short_db: a,
            long_db: b,
            gain_per_doubling: gain,
            short_of_bar,
            steps_needed,
            seconds_needed: steps_needed.map(|s| s * per_step),
        });
    }
    out
}

/// One row of `curves.csv`.
#[derive(Serialize)]
struct CurveRow<'a> {
    candidate: &'a str,
    seed: u64,
    step: usize,
    val_db: f64,
    train_s: f64,
    even_db: Option<f64>,
    untrained_db: Option<f64>,
    coarse95_db: Option<f64>,
    guidance_cost_db: Option<f64>,
    coarse95_drop_db: Option<f64>,
}

/// Writes `pilot.csv`, `pilot.md`, `curves.csv` and `plots/pilot_curves.{svg,png}` into `out`.
///
/// # Errors
/// A file cannot be written.
pub fn write(out: &Path, runs: &[PilotRun]) -> Result<String> {
    let rows: Vec<Row> = runs.iter().map(row).collect();
    crate::analysis::tables::write_rows(&out.join("pilot.csv"), &rows)?;
    let ids: Vec<String> = runs.iter().map(|r| r.candidate.id()).collect();
    let curve_rows: Vec<CurveRow> = runs
        .iter()
        .zip(&ids)
        .flat_map(|(r, id)| {
            r.points.iter().map(move |p| CurveRow {
                candidate: id,
                seed: r.seed,
                step: p.step,
                val_db: p.val_db,
                train_s: p.train_s,
                even_db: p.guidance.map(|g| g.even_db),
                untrained_db: p.guidance.map(|g| g.untrained_db),
                coarse95_db: p.guidance.map(|g| g.coarse95_db),
                guidance_cost_db: p.guidance.map(|g| g.even_cost()),
                coarse95_drop_db: p.guidance.map(|g| g.coarse95_drop()),
            })
        })
        .collect();
    crate::analysis::tables::write_rows(&out.join("curves.csv"), &curve_rows)?;
    let md = markdown(&rows);
    nerf::write_atomic(&out.join("pilot.md"), md.as_bytes())?;
    let mut chart = Chart::new(
        "Pilot: dense validation PSNR",
        "training seconds (this machine)",
        "val PSNR (dB)",
    );
    for (r, id) in runs.iter().zip(&ids) {
        let pts: Vec<(f64, f64)> = r.points.iter().map(|p| (p.train_s, p.val_db)).collect();
        if !pts.is_empty() {
            chart.series.push(Series::line(format!("{id} s{}", r.seed), pts));
        }
    }
    let plots_dir = out.join("plots");
    std::fs::create_dir_all(&plots_dir).with_context(|| format!("cannot create {}", plots_dir.display()))?;
    if !chart.series.is_empty() {
        plots::save(&chart, &plots_dir, "pilot_curves")?;
    }
    let mut guided = Chart::new(
        "Pilot: what the coarse network's guidance is worth as training goes on",
        "training step",
        "PSNR lost (dB, val)",
    );
    for (r, id) in runs.iter().zip(&ids) {
        let at = |f: fn(&super::guidance::Guidance) -> f64| -> Vec<(f64, f64)> {
            r.points
                .iter()
                .filter_map(|p| p.guidance.as_ref().map(|g| (p.step as f64, f(g))))
                .collect()
        };
        let (even, c95) = (at(|g| g.even_cost()), at(|g| g.coarse95_drop()));
        if !even.is_empty() {
            guided
                .series
                .push(Series::line(format!("{id} s{}: guidance removed", r.seed), even));
            guided
                .series
                .push(Series::line(format!("{id} s{}: coarse 95%", r.seed), c95).dashed());
        }
    }
    if !guided.series.is_empty() {
        plots::save(&guided, &plots_dir, "pilot_guidance")?;
    }
    Ok(md)
}

#[cfg(test)]
mod tests;
