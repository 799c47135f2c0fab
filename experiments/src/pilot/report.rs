//! The pilot's table (`pilot.csv`, `pilot.md`), its curves (`curves.csv`) and a chart of the
//! curves against training seconds.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

use super::criteria::{self, judge, Judgement};
use super::run::PilotRun;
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
    pub plateau_ok: bool,
    pub above_white_ok: bool,
    pub control_ok: bool,
    pub row_weights_ok: bool,
    pub testable: bool,
}

/// The row of a run.
pub fn row(r: &PilotRun) -> Row {
    let c = &r.candidate;
    let cfg = c.config(r.seed);
    let j: Judgement = judge(
        &r.curve(),
        c.steps,
        r.white_db,
        r.controls.map(|k| k.cost_db()),
        &cfg.field,
    );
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
        row_weights_95: criteria::row_weights(&cfg.field, criteria::HIGH_SPARSITY).0,
        plateau_ok: j.plateau.pass,
        above_white_ok: j.above_white.pass,
        control_ok: j.control.pass,
        row_weights_ok: j.row_weights.pass,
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
        "Criteria (judged on `val`): **plateau** — at most {} dB gained over the last quarter of training; \
         **white** — at least {} dB above the all-white image; **coarse** — removing the coarse network's \
         guidance (evenly spaced fine samples, or an untrained coarse network) costs at least {} dB; \
         **rows** — pruning {:.0}% per layer leaves at least {} weights per output row on average. \
         That retrained cells converge is judged by the replay itself.\n\n",
        criteria::PLATEAU_DB,
        criteria::ABOVE_WHITE_DB,
        criteria::CONTROL_DB,
        criteria::HIGH_SPARSITY * 100.0,
        criteria::ROW_WEIGHTS
    ));
    s.push_str("| candidate | seed | TFLOP | train s | val dB | above white | last-quarter gain | even / untrained coarse dB | control cost | rows @95% | plateau | white | coarse | rows | testable |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {}{} | {} | {:.1} | {:.0} | {} | {} | {} | {} / {} | {} | {:.1} | {} | {} | {} | {} | {} |\n",
            r.candidate,
            if r.ending == "finished" {
                String::new()
            } else {
                format!(" ({})", r.ending)
            },
            r.seed,
            r.train_tflop,
            r.train_s,
            num(r.val_db, 2),
            num(r.above_white_db, 2),
            num(r.plateau_gain_db, 2),
            num(r.even_db, 2),
            num(r.untrained_coarse_db, 2),
            num(r.control_cost_db, 2),
            r.row_weights_95,
            mark(r.plateau_ok),
            mark(r.above_white_ok),
            mark(r.control_ok),
            mark(r.row_weights_ok),
            if r.testable { "**yes**" } else { "no" },
        ));
    }
    let testable = rows.iter().filter(|r| r.testable).count();
    s.push_str(&format!("\n{testable} of {} runs meet every criterion.\n", rows.len()));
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
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(steps: usize, val: f64) -> Row {
        Row {
            candidate: format!("s-4x64-16+32-r512-{steps}"),
            scene: "s".into(),
            depth: 4,
            width: 64,
            n_coarse: 16,
            n_fine: 32,
            rays: 512,
            steps,
            seed: 0,
            ending: "finished".into(),
            threads: 1,
            kernel: "avx2".into(),
            train_tflop: 1.0,
            train_s: steps as f64 * 0.1,
            val_db: Some(val),
            white_db: 9.5,
            above_white_db: Some(val - 9.5),
            plateau_gain_db: Some(0.5),
            even_db: None,
            untrained_coarse_db: None,
            control_cost_db: None,
            row_weights_95: 3.6,
            plateau_ok: false,
            above_white_ok: false,
            control_ok: false,
            row_weights_ok: false,
            testable: false,
        }
    }

    #[test]
    fn two_lengths_of_one_configuration_give_the_steps_the_bar_would_need() {
        // 8k -> 32k (two doublings) gains 1 dB: 0.5 per doubling; 24.5 needs 1 dB more after
        // 23.5, two more doublings: 128k steps, 12,800 s at 0.1 s per step.
        let rows = [row(8000, 22.5), row(32_000, 23.5)];
        let e = extrapolations(&rows);
        assert_eq!(e.len(), 1);
        assert!((e[0].gain_per_doubling - 0.5).abs() < 1e-9);
        assert!((e[0].steps_needed.unwrap() - 128_000.0).abs() < 1e-6, "{:?}", e[0]);
        assert!((e[0].seconds_needed.unwrap() - 12_800.0).abs() < 1e-6);
        // One length alone, or no gain: nothing to extrapolate, or never.
        assert!(extrapolations(&rows[..1]).is_empty());
        let flat = extrapolations(&[row(8000, 23.0), row(16_000, 22.9)]);
        assert_eq!(flat[0].steps_needed, None);
        assert!(markdown(&rows).contains("What 15 dB above white would cost"));
    }
}
