//! `merge`: everything a researcher reads, built from the cells' files.

use std::path::Path;

use anyhow::Result;
use nerf::write_atomic;

use crate::preset::ReplayConfig;
use crate::replay::{load_cells, Layout};
use crate::tables::{self, Protocol};

/// Writes the tables, tidy CSV, config and manifest under `layout.root`.
pub fn merge(cfg: &ReplayConfig, layout: &Layout, data: &Path) -> Result<()> {
    let cells = load_cells(layout, cfg)?;
    let rows: Vec<_> = cells.iter().flat_map(|c| c.rows.iter().cloned()).collect();
    let root = &layout.root;
    tables::write_tidy(&root.join("tidy.csv"), &rows)?;
    for t in ["A1", "A2", "A3", "A4"] {
        tables::write_step_table(
            &root.join(format!("table{t}.csv")),
            &tables::step_table(&rows, t),
        )?;
    }
    let sums = tables::summaries(&rows);
    tables::write_table1(
        &root.join("table1.csv"),
        &tables::table1(&sums, Protocol::Max),
    )?;
    tables::write_table1(
        &root.join("table1_final.csv"),
        &tables::table1(&sums, Protocol::Final),
    )?;
    tables::write_table1(
        &root.join("table1_val_selected.csv"),
        &tables::table1(&sums, Protocol::ValSelected),
    )?;
    tables::write_summaries(&root.join("summary.csv"), &sums)?;
    write_atomic(
        &root.join("config.json"),
        serde_json::to_string_pretty(cfg)?.as_bytes(),
    )?;
    let manifest = serde_json::json!({
        "git_revision": git_revision(),
        "threads": rayon::current_num_threads(),
        "date_unix": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "machine": machine(),
        "data": data.display().to_string(),
        "cells": cells.len(),
        "failed_cells": cells.iter().filter(|c| c.status != crate::record::Status::Ok).map(|c| format!("{}: {}", c.spec.id, c.message)).collect::<Vec<_>>(),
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
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    )
}
