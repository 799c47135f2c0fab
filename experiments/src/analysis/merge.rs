//! `merge`: everything a researcher reads, built from the cells' files.

use std::path::Path;

use anyhow::{Context as _, Result};
use nerf::write_atomic;

use crate::analysis::claims::Protocol;
use crate::analysis::figures;
use crate::analysis::renders;
use crate::analysis::tables;
use crate::analysis::verdicts::Context;
use crate::plots::{self, Chart};
use crate::replay::controls::{self, Controls};
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{Status, Table};
use crate::replay::runner::{load_cells, Layout};

/// The verdicts' context of a replay: the all-white PSNR on the test views the cells were
/// scored on, and the coarse-network controls of every seed whose pretrained model is in the
/// cache (run once, then kept beside the checkpoint as `controls.json`).
///
/// # Errors
/// The scene cannot be loaded, or a checkpoint or controls file cannot be read or written.
pub fn context(
    cfg: &ReplayConfig,
    layout: &Layout,
    test: &nerf::Scene,
    seeds: &std::collections::BTreeSet<u64>,
) -> Result<Context> {
    let mut ctx = Context::for_views(test, cfg.eval_views);
    for &seed in seeds {
        let dir = layout.pretrain_dir(cfg, seed);
        let (ck, cached) = (dir.join("checkpoint.safetensors"), dir.join("controls.json"));
        if let Ok(text) = std::fs::read_to_string(&cached) {
            let c: Controls = serde_json::from_str(&text).with_context(|| format!("malformed {}", cached.display()))?;
            ctx.controls.push((seed, c));
            continue;
        }
        if !ck.is_file() {
            continue;
        }
        let model = nerf::Checkpoint::load(&ck)?;
        if model.step < model.config.train.steps {
            continue; // pretraining unfinished: the controls would describe another model
        }
        let c = controls::controls(&model.model, &model.config.render, test, cfg.eval_views)?;
        write_atomic(&cached, serde_json::to_string_pretty(&c)?.as_bytes())?;
        ctx.controls.push((seed, c));
    }
    Ok(ctx)
}

/// Refuses a merge that found none of the folder's cell files: they were run under another
/// config (a flag that changes a cell, such as `--until-converged`, left out), and merging
/// nothing would overwrite the tables of the last merge with empty ones.
fn refuse_if_cells_of_another_config(layout: &Layout) -> Result<()> {
    let dir = layout.root.join("cells");
    let on_disk = std::fs::read_dir(&dir).map_or(0, |d| {
        d.filter_map(|e| e.ok())
            .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
            .count()
    });
    if on_disk > 0 {
        anyhow::bail!(
            "none of the {on_disk} cell files in {} was run under this config: give merge the replay's flags (--preset, --seeds, --retrain-steps, --until-converged, --eval-views, ...); nothing written",
            dir.display()
        );
    }
    Ok(())
}

/// Writes the tables, tidy CSV, config and manifest under `layout.root`.
pub fn merge(cfg: &ReplayConfig, layout: &Layout, data: &Path) -> Result<()> {
    merge_tables(cfg, layout, data, &Subset::default())
}

/// The part of a replay's cells a merge takes: of these tables, of these seeds (all where
/// `None`): the finished part of a replay still running, say.
#[derive(Clone, Debug, Default)]
pub struct Subset {
    pub tables: Option<Vec<crate::replay::record::Table>>,
    pub seeds: Option<Vec<u64>>,
}

impl Subset {
    /// Whether the cell `spec` is in it.
    pub fn holds(&self, spec: &crate::replay::record::CellSpec) -> bool {
        self.tables.as_ref().is_none_or(|t| t.contains(&spec.table))
            && self.seeds.as_ref().is_none_or(|s| s.contains(&spec.seed))
    }
}

/// [`merge`] of the cells in `subset` only.
///
/// # Errors
/// Those of [`merge`]; no finished cell in `subset`.
pub fn merge_tables(cfg: &ReplayConfig, layout: &Layout, data: &Path, subset: &Subset) -> Result<()> {
    let mut cells = load_cells(layout, cfg)?;
    if cells.is_empty() {
        refuse_if_cells_of_another_config(layout)?;
    }
    if subset.tables.is_some() || subset.seeds.is_some() {
        cells.retain(|c| subset.holds(&c.spec));
        if cells.is_empty() {
            anyhow::bail!(
                "no finished cell of the tables --only names and the seeds --only-seeds names; nothing written"
            );
        }
    }
    // Every row carries its cell's ending; only the `ok` ones feed tables, means and plots.
    let mut all = Vec::new();
    for c in &cells {
        for r in &c.rows {
            if c.status == Status::Ok && !(r.psnr_test.is_finite() && r.psnr_val.is_finite()) {
                anyhow::bail!(
                    "cell {} (seed {}) ended ok but has a non-finite PSNR at step {}: its file is damaged",
                    c.spec.id,
                    r.seed,
                    r.step
                );
            }
            all.push(crate::replay::record::Row {
                status: c.status.clone(),
                ..r.clone()
            });
        }
    }
    let root = &layout.root;
    tables::write_tidy(&root.join("tidy.csv"), &all)?;
    let rows = tables::ok_rows(&all);
    for t in Table::SINGLE {
        tables::write_step_table(&root.join(format!("table{t}.csv")), &tables::step_table(&rows, t))?;
    }
    tables::write_table1(
        &root.join("table1.csv"),
        &tables::table1(&rows, Protocol::MaxOverCheckpoints),
    )?;
    tables::write_table1(&root.join("table1_final.csv"), &tables::table1(&rows, Protocol::Final))?;
    tables::write_table1(
        &root.join("table1_val_selected.csv"),
        &tables::table1(&rows, Protocol::ValSelected),
    )?;
    tables::write_summaries(&root.join("summary.csv"), &rows)?;
    for (t, ..) in crate::analysis::criteria::CRITERIA {
        let table = crate::analysis::criteria::vs_magnitude(&rows, t);
        if !table.is_empty() {
            crate::analysis::criteria::write_table(&root.join(format!("table{t}.csv")), &table)?;
        }
    }
    if let Some(u) = cfg.until_converged {
        tables::write_converged(&root.join("converged.csv"), &tables::converged(&rows, u.rule()))?;
    }
    let mut charts: Vec<(String, Chart)> = vec![
        ("fig6".into(), figures::fig6(&rows, Protocol::MaxOverCheckpoints)),
        (
            "fig6_vs_paper".into(),
            figures::fig6_vs_paper(&rows, Protocol::MaxOverCheckpoints),
        ),
        ("fig6_val_selected".into(), figures::fig6(&rows, Protocol::ValSelected)),
        (
            "psnr_vs_removed".into(),
            figures::psnr_vs_removed(&rows, Protocol::MaxOverCheckpoints),
        ),
    ];
    for t in Table::SINGLE {
        charts.push((format!("retraining_{t}"), figures::retraining_curves(&rows, t)));
    }
    for (name, chart) in &charts {
        plots::save(chart, &root.join("plots"), name)?;
    }
    let test = nerf::Scene::load(data, "test", cfg.nerf.downscale)?;
    renders::write_figures(layout, &cells, first_view(&test))?;
    let seeds: std::collections::BTreeSet<u64> = rows.iter().map(|r| r.seed).collect();
    let ctx = context(cfg, layout, &test, &seeds)?;
    let mut report = crate::analysis::report::report(cfg, &cells, &all, &ctx);
    if let Ok(speed) = std::fs::read_to_string(root.join("speed.md")) {
        // Written by `experiments bench` into the same folder.
        report.push('\n');
        report.push_str(&speed);
    }
    write_atomic(&root.join("report.md"), report.as_bytes())?;
    write_atomic(&root.join("config.json"), serde_json::to_string_pretty(cfg)?.as_bytes())?;
    // The record is self-contained: the controls and pretraining summaries beside the tables
    // (`experiments scales` reads them).
    let controls: Vec<serde_json::Value> = ctx
        .controls
        .iter()
        .map(|(seed, c)| serde_json::json!({ "seed": seed, "controls": c }))
        .collect();
    write_atomic(
        &root.join("controls.json"),
        serde_json::to_string_pretty(&controls)?.as_bytes(),
    )?;
    let summaries: Vec<serde_json::Value> = seeds
        .iter()
        .filter_map(|&s| std::fs::read_to_string(layout.pretrain_dir(cfg, s).join("summary.json")).ok())
        .filter_map(|t| serde_json::from_str(&t).ok())
        .collect();
    write_atomic(
        &root.join("pretrain_summary.json"),
        serde_json::to_string_pretty(&summaries)?.as_bytes(),
    )?;
    let manifest = serde_json::json!({
        "git_revision": git_revision(),
        "threads": rayon::current_num_threads(),
        "date_unix": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "machine": machine(),
        "data": data.display().to_string(),
        "cells": cells.len(),
        "failed_cells": cells.iter().filter(|c| c.status != Status::Ok).map(|c| format!("{}: {}", c.spec.id, c.message)).collect::<Vec<_>>(),
    });
    write_atomic(
        &root.join("manifest.json"),
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    eprintln!(
        "merged {} cells ({} rows) into {}",
        cells.len(),
        rows.len(),
        root.display()
    );
    Ok(())
}

/// The scene's first view as an 8-bit image (the ground truth of Figs. 7-9).
fn first_view(scene: &nerf::Scene) -> Option<image::RgbImage> {
    let (w, h) = (scene.camera.width as u32, scene.camera.height as u32);
    let bytes = scene
        .images
        .first()?
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    image::RgbImage::from_raw(w, h, bytes)
}

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    #[cfg(target_arch = "x86_64")]
    let simd = if std::arch::is_x86_feature_detected!("avx512f") {
        "avx512f"
    } else if std::arch::is_x86_feature_detected!("avx2") {
        "avx2"
    } else {
        "sse"
    };
    #[cfg(not(target_arch = "x86_64"))]
    let simd = "n/a";
    format!(
        "{cpu} ({simd}, {} logical cpus)",
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    )
}
