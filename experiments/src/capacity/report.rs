//! What a capacity sweep writes: `capacity.md` with the sweep's table and choices, the training
//! cost table, large-sparse against small-dense, per-scene charts, the CSV files; and the
//! check that rows of sweeps run apart make one report.

use crate::capacity::Kind;
use std::path::Path;

use anyhow::{bail, Result};
use serde::Serialize;

use crate::capacity::choice::{choose, reach, unsaturated, Choice, Reach};
use crate::capacity::CapacityRow;
use crate::plots::{self, Chart, Series};

/// `capacity.md`: per scene, the sweep's table, the chosen sizes at 0.5 and 1 dB and those
/// that reach the `--target-db` PSNRs.
pub fn report(rows: &[CapacityRow], choices: &[Choice], reaches: &[Reach]) -> String {
    let mut md = String::from("# Capacity sweep\n\n");
    let works: Vec<f64> = rows.iter().filter_map(|r| r.work_budget).collect();
    match works.first() {
        Some(w) => md.push_str(&format!(
            "Every model trained with the same work: {w:.2e} training multiply-adds (forward and backward), its steps set inversely to its cost per step and its learning-rate decay to its own length; a large-sparse model spends the same work on pretraining and retraining together (retraining {:.0}% of its pretraining). PSNR is the mean over the scored test views.\n\n",
            100.0 * crate::capacity::sweep::RETRAIN_FRACTION
        )),
        None => md.push_str("Dense models of each size trained for the same steps with the same rays per step; PSNR is the mean over the scored test views.\n\n"),
    }
    let mut threads: Vec<usize> = rows
        .iter()
        .filter(|r| r.render_ms.is_finite())
        .map(|r| r.render_threads)
        .collect();
    threads.sort_unstable();
    threads.dedup();
    let threads: Vec<String> = threads.iter().map(|t| t.to_string()).collect();
    md.push_str(&format!(
        "Render times are the median over the scored views of one view, on {} thread(s) (one per lane while the sweep trains; all of them, one model at a time, after `--retime`).\n\n",
        threads.join(" or ")
    ));
    for c in choices {
        md.push_str(&format!("- {}\n", c.summary()));
        if let Some(w) = unsaturated(rows, c) {
            md.push_str(&format!("  - **{w}**\n"));
        }
    }
    for r in reaches {
        md.push_str(&format!("- {}\n", r.summary()));
    }
    md.push_str("\n| scene | size | kind | nonzero params | nonzero GMAC/image | steps | PSNR | SSIM | train s | render ms | status |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        md.push_str(&format!(
            "| {} | {}x{} {}+{} | {} | {} | {:.3} | {} | {:.2} | {:.3} | {:.0} | {:.0} | {} |\n",
            r.scene,
            r.depth,
            r.width,
            r.n_coarse,
            r.n_fine,
            if r.kind == Kind::Dense {
                "dense".to_string()
            } else {
                format!("{} {:.0}%", r.kind, 100.0 * r.target_sparsity)
            },
            r.nonzero_params,
            r.nonzero_macs_per_image as f64 / 1e9,
            r.steps,
            r.psnr_test,
            r.ssim_test,
            r.train_s,
            r.render_ms,
            r.status
        ));
    }
    md
}

/// PSNR against multiply-adds per image for one scene, one series per depth.
pub fn chart(rows: &[CapacityRow], scene: &str) -> Chart {
    let mut c = Chart::new(
        format!("Capacity: PSNR against multiply-adds ({scene})"),
        "MACs per image",
        "test PSNR (dB)",
    );
    c.log_x = true;
    for depth in crate::capacity::DEPTHS {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.scene == scene && r.depth == depth && r.psnr_test.is_finite())
            .map(|r| (r.macs_per_image as f64, r.psnr_test))
            .collect();
        if !pts.is_empty() {
            c.series.push(Series::scatter(format!("depth {depth}"), pts));
        }
    }
    c
}

/// A large-sparse model against the best small dense model of its scene that costs no more:
/// at most its nonzero parameters, and at most its render time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Versus {
    pub scene: String,
    pub pruned: String,
    pub psnr: f64,
    pub nonzero_params: usize,
    pub render_ms: f64,
    /// The best dense model with at most `nonzero_params` parameters, and its PSNR.
    pub dense_at_params: Option<(String, f64)>,
    /// The best dense model rendering in at most `render_ms`, and its PSNR.
    pub dense_at_ms: Option<(String, f64)>,
}

impl Versus {
    /// Whether the pruned model beats the dense one at equal parameters (None: no dense model
    /// is that small).
    pub fn wins_at_params(&self) -> Option<bool> {
        self.dense_at_params.as_ref().map(|d| self.psnr > d.1)
    }
    /// Whether it beats the dense one at equal render time.
    pub fn wins_at_ms(&self) -> Option<bool> {
        self.dense_at_ms.as_ref().map(|d| self.psnr > d.1)
    }
}

/// Every successful pruned row set against the dense rows of its scene.
pub fn large_vs_small(rows: &[CapacityRow]) -> Vec<Versus> {
    let ok = |r: &&CapacityRow| r.status.is_ok() && r.psnr_test.is_finite();
    let best = |scene: &str, fits: &dyn Fn(&CapacityRow) -> bool| {
        rows.iter()
            .filter(ok)
            .filter(|r| r.scene == scene && r.kind == Kind::Dense && fits(r))
            .max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))
            .map(|r| (r.cell.clone(), r.psnr_test))
    };
    rows.iter()
        .filter(ok)
        .filter(|r| r.kind != Kind::Dense)
        .map(|p| Versus {
            scene: p.scene.clone(),
            pruned: p.cell.clone(),
            psnr: p.psnr_test,
            nonzero_params: p.nonzero_params,
            render_ms: p.render_ms,
            dense_at_params: best(&p.scene, &|d| d.nonzero_params <= p.nonzero_params),
            dense_at_ms: best(&p.scene, &|d| d.render_ms <= p.render_ms),
        })
        .collect()
}

/// PSNR against nonzero parameters (or render ms) of one scene: small dense against large
/// pruned models.
pub fn versus_chart(rows: &[CapacityRow], scene: &str, by_ms: bool) -> Chart {
    let (what, x_label) = if by_ms {
        ("render time", "ms per image")
    } else {
        ("nonzero parameters", "nonzero parameters")
    };
    let mut c = Chart::new(
        format!("Small dense against large sparse, by {what} ({scene})"),
        x_label,
        "test PSNR (dB)",
    );
    c.log_x = true;
    for (kind, name) in [
        (Kind::Dense, "dense"),
        (Kind::OneShot, "pruned one-shot"),
        (Kind::Iterative, "pruned iterative"),
    ] {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.scene == scene && r.kind == kind && r.psnr_test.is_finite())
            .map(|r| (if by_ms { r.render_ms } else { r.nonzero_params as f64 }, r.psnr_test))
            .collect();
        if !pts.is_empty() {
            c.series.push(Series::scatter(name, pts));
        }
    }
    c
}

/// What the dense cells' training cost, per scene and in all: cells, seconds on their lanes,
/// the estimated multiply-adds and the rate that makes (rows without `train_macs`, from files
/// before the field, count in seconds only), and the longest cell, below which no number of
/// lanes brings the sweep.
pub fn cost_md(rows: &[CapacityRow]) -> String {
    let dense: Vec<&CapacityRow> = rows
        .iter()
        .filter(|r| r.kind == Kind::Dense && r.train_s.is_finite())
        .collect();
    if dense.is_empty() {
        return String::new();
    }
    let mut md = String::from("\n## What the training cost\n\nDense cells only; seconds are each cell's own, on its lane's threads (a resumed cell counts the time before its interruption). Multiply-adds are estimated as 3x the forward pass's weight products for every ray and sample trained; GFLOP/s = 2 x multiply-adds / seconds, per lane.\n\n| scene | cells | lane hours | training TMAC | GFLOP/s per lane | longest cell |\n|---|---|---|---|---|---|\n");
    let scenes = crate::analysis::tables::first_seen(dense.iter().map(|r| r.scene.as_str()));
    let line = |name: &str, group: &[&CapacityRow]| {
        let secs: f64 = group.iter().map(|r| r.train_s).sum();
        let macs: u64 = group.iter().map(|r| r.train_macs).sum();
        let timed: f64 = group.iter().filter(|r| r.train_macs > 0).map(|r| r.train_s).sum();
        let longest = group
            .iter()
            .max_by(|a, b| a.train_s.total_cmp(&b.train_s))
            .expect("a group has a row");
        let rate = if timed > 0.0 {
            format!("{:.1}", 2.0 * macs as f64 / timed / 1e9)
        } else {
            "-".into()
        };
        format!(
            "| {name} | {} | {:.2} | {:.0} | {rate} | {} ({:.2} h) |\n",
            group.len(),
            secs / 3600.0,
            macs as f64 / 1e12,
            longest.cell,
            longest.train_s / 3600.0
        )
    };
    for s in &scenes {
        let group: Vec<&CapacityRow> = dense.iter().copied().filter(|r| r.scene == *s).collect();
        md.push_str(&line(s, &group));
    }
    if scenes.len() > 1 {
        md.push_str(&line("all", &dense));
    }
    md
}

fn versus_md(v: &[Versus]) -> String {
    if v.is_empty() {
        return String::new();
    }
    let mut md = String::from("\n## Small dense against large sparse\n\nEach pruned model beside the best dense model of its scene with at most its nonzero parameters, and the best rendering at most as fast.\n\n| pruned model | PSNR | nonzero params | ms | best dense at <= params | best dense at <= ms |\n|---|---|---|---|---|---|\n");
    let show = |d: &Option<(String, f64)>| {
        d.as_ref()
            .map_or("none that small".into(), |(c, p)| format!("{c} {p:.2}"))
    };
    for x in v {
        md.push_str(&format!(
            "| {} | {:.2} | {} | {:.0} | {} | {} |\n",
            x.pruned,
            x.psnr,
            x.nonzero_params,
            x.render_ms,
            show(&x.dense_at_params),
            show(&x.dense_at_ms)
        ));
    }
    let count = |f: &dyn Fn(&Versus) -> Option<bool>| {
        let c: Vec<bool> = v.iter().filter_map(f).collect();
        (c.iter().filter(|w| **w).count(), c.len())
    };
    let (p, pn) = count(&|x| x.wins_at_params());
    let (m, mn) = count(&|x| x.wins_at_ms());
    md.push_str(&format!(
        "\nLarge-sparse beats small-dense in {p} of {pn} comparisons at equal nonzero parameters, and in {m} of {mn} at equal render time.\n"
    ));
    md
}

/// Writes `capacity.csv`, `capacity_choice.csv`, `capacity.md` and one chart per scene;
/// returns the choices at 0.5 and 1 dB and, per target PSNR of `targets_db`, what reached it.
pub fn write_outputs(root: &Path, rows: &[CapacityRow], targets_db: &[f64]) -> Result<(Vec<Choice>, Vec<Reach>)> {
    let mut choices = choose(rows, 0.5);
    choices.extend(choose(rows, 1.0));
    let reaches: Vec<Reach> = targets_db.iter().flat_map(|t| reach(rows, *t)).collect();
    crate::analysis::tables::write_rows(&root.join("capacity.csv"), rows)?;
    crate::analysis::tables::write_rows(&root.join("capacity_choice.csv"), &choices)?;
    let versus = large_vs_small(rows);
    let md = report(rows, &choices, &reaches) + &cost_md(rows) + &versus_md(&versus);
    nerf::write_atomic(&root.join("capacity.md"), md.as_bytes())?;
    let scenes = crate::analysis::tables::first_seen(rows.iter().map(|r| r.scene.as_str()));
    for s in scenes {
        plots::save(&chart(rows, s), &root.join("plots"), &format!("capacity_{s}"))?;
        if versus.iter().any(|v| v.scene == s) {
            plots::save(
                &versus_chart(rows, s, false),
                &root.join("plots"),
                &format!("large_vs_small_{s}"),
            )?;
            plots::save(
                &versus_chart(rows, s, true),
                &root.join("plots"),
                &format!("large_vs_small_ms_{s}"),
            )?;
        }
    }
    Ok((choices, reaches))
}

/// The rows of sweeps run apart, checked to make one report: each scene at one budget (the
/// choices compare a scene's rows, which must have trained alike), no cell given twice.
///
/// # Errors
/// A scene with rows at two budgets, or a cell given twice.
pub fn merge_rows(rows: Vec<CapacityRow>) -> Result<Vec<CapacityRow>> {
    for (i, r) in rows.iter().enumerate() {
        for q in &rows[..i] {
            if q.scene != r.scene {
                continue;
            }
            // Under --work each size has its own steps; the budget is the work.
            let same = match (q.work_budget, r.work_budget) {
                (Some(a), Some(b)) => a == b,
                (None, None) => (q.steps, q.rays_per_step) == (r.steps, r.rays_per_step),
                _ => false,
            };
            if !same {
                bail!(
                    "{} has rows at two budgets ({} steps x {} rays and {} x {}): report one budget at a time (`experiments budget` sets budgets side by side)",
                    r.scene,
                    q.steps,
                    q.rays_per_step,
                    r.steps,
                    r.rays_per_step
                );
            }
            if q.cell == r.cell {
                bail!("cell {} is given twice", r.cell);
            }
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capacity::choice::tests::row;

    #[test]
    fn the_cost_table_sums_each_scenes_dense_training() {
        let mut rows = vec![row("a", "x", 1, 20.0), row("a", "y", 1, 21.0), row("b", "z", 1, 22.0)];
        for (r, (s, m)) in rows.iter_mut().zip([(100.0, 1e12), (3500.0, 2e12), (7200.0, 0.0)]) {
            r.train_s = s;
            r.train_macs = m as u64;
        }
        let mut pruned = row("a", "p", 1, 20.0);
        pruned.kind = Kind::OneShot;
        pruned.train_s = 1e6;
        rows.push(pruned);
        let md = cost_md(&rows);
        // Scene a: 3600 s = 1 h, 3 TMAC in 3600 s = 1.7 GFLOP/s; the pruned cell is left out.
        assert!(md.contains("| a | 2 | 1.00 | 3 | 1.7 | y (0.97 h) |"), "{md}");
        // Scene b has no multiply-adds recorded: seconds only.
        assert!(md.contains("| b | 1 | 2.00 | 0 | - | z (2.00 h) |"), "{md}");
        assert!(md.contains("| all | 3 | 3.00 | 3 | 1.7 | z (2.00 h) |"), "{md}");
        assert_eq!(cost_md(&rows[3..]), "");
    }

    #[test]
    fn pruned_models_meet_the_best_dense_model_that_costs_no_more() {
        let mut small = row("s", "small", 10, 20.0);
        (small.nonzero_params, small.render_ms) = (100, 5.0);
        let mut mid = row("s", "mid", 20, 22.0);
        (mid.nonzero_params, mid.render_ms) = (300, 9.0);
        let mut pruned = row("s", "big-90", 50, 21.0);
        (pruned.kind, pruned.nonzero_params, pruned.render_ms) = (Kind::OneShot, 320, 6.0);
        let mut tiny = row("s", "big-99", 50, 19.0);
        (tiny.kind, tiny.nonzero_params, tiny.render_ms) = (Kind::Iterative, 50, 4.0);
        let v = large_vs_small(&[small, mid, pruned, tiny]);
        assert_eq!(v.len(), 2);
        // At <= 320 nonzero parameters the best dense is `mid` (22 dB): the pruned one loses;
        // at <= 6 ms only `small` (20 dB) renders as fast: there it wins.
        assert_eq!(v[0].dense_at_params, Some(("mid".into(), 22.0)));
        assert_eq!((v[0].wins_at_params(), v[0].wins_at_ms()), (Some(false), Some(true)));
        // Nothing dense is as small as 50 parameters or as fast as 4 ms.
        assert_eq!((v[1].wins_at_params(), v[1].wins_at_ms()), (None, None));
        // Pruned rows never become the recommendation.
        assert_eq!(choose(&[row("s", "a", 10, 20.0)], 0.5)[0].chosen, "a");
    }

    #[test]
    fn merged_tables_must_be_one_budget_per_scene_and_each_cell_once() {
        let budget = |mut r: CapacityRow, steps| {
            (r.steps, r.rays_per_step) = (steps, 1024);
            r
        };
        let rows = vec![
            budget(row("a", "x", 1, 20.0), 2000),
            budget(row("b", "x", 1, 20.0), 1000),
        ];
        // Scenes may differ in budget; each is reported against its own rows.
        assert_eq!(merge_rows(rows.clone()).unwrap().len(), 2);
        let mut two = rows.clone();
        two.push(budget(row("a", "y", 1, 21.0), 1000));
        let e = merge_rows(two).unwrap_err().to_string();
        assert!(
            e.contains("a has rows at two budgets (2000 steps x 1024 rays and 1000 x 1024)"),
            "{e}"
        );
        let mut again = rows;
        again.push(again[0].clone());
        assert!(merge_rows(again)
            .unwrap_err()
            .to_string()
            .contains("cell x is given twice"));
    }
}
