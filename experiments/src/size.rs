//! What the capacity sweep says: per scene, the smallest model within a tolerance of the best
//! PSNR, as a table, a report and a chart; and the `capacity` and `size` subcommands.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use serde::Serialize;

use crate::capacity::{grid, CapacityRow, Grid, Size, Sweep, SweepScene};
use crate::cli::ConfigArgs;
use crate::plots::{self, Chart, Series};

/// The smallest model of a scene within `tolerance_db` of its best.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Choice {
    pub scene: String,
    pub tolerance_db: f64,
    pub chosen: String,
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub psnr_test: f64,
    pub best: String,
    pub best_psnr_test: f64,
    pub macs_per_image: u64,
    /// The chosen model's multiply-adds as a fraction of the best one's.
    pub macs_vs_best: f64,
    pub render_ms: f64,
    pub params: usize,
}

/// Per scene (in order of first appearance), the model with the fewest multiply-adds per
/// image (then fewest parameters) whose PSNR is within `tolerance_db` of the scene's best.
/// Rows whose training failed or whose PSNR is not finite are ignored.
pub fn choose(rows: &[CapacityRow], tolerance_db: f64) -> Vec<Choice> {
    let mut scenes: Vec<&str> = Vec::new();
    for r in rows {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    scenes
        .into_iter()
        .filter_map(|scene| {
            let ok: Vec<&CapacityRow> = rows
                .iter()
                .filter(|r| r.scene == scene && r.status == "ok" && r.psnr_test.is_finite())
                .collect();
            let best = *ok.iter().max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))?;
            let chosen = *ok
                .iter()
                .filter(|r| r.psnr_test >= best.psnr_test - tolerance_db)
                .min_by_key(|r| (r.macs_per_image, r.params, r.cell.clone()))?;
            Some(Choice {
                scene: scene.into(),
                tolerance_db,
                chosen: chosen.cell.clone(),
                width: chosen.width,
                depth: chosen.depth,
                n_coarse: chosen.n_coarse,
                n_fine: chosen.n_fine,
                psnr_test: chosen.psnr_test,
                best: best.cell.clone(),
                best_psnr_test: best.psnr_test,
                macs_per_image: chosen.macs_per_image,
                macs_vs_best: chosen.macs_per_image as f64 / best.macs_per_image as f64,
                render_ms: chosen.render_ms,
                params: chosen.params,
            })
        })
        .collect()
}

/// `capacity.md`: per scene, the sweep's table and the chosen sizes at 0.5 and 1 dB.
pub fn report(rows: &[CapacityRow], choices: &[Choice]) -> String {
    let mut md = String::from("# Capacity sweep\n\n");
    md.push_str("Dense models of each size trained for the same steps with the same rays per step; PSNR is the mean over the scored test views.\n\n");
    for c in choices {
        md.push_str(&format!(
            "- **{}** (within {:.1} dB): {} at {:.2} dB (best {} at {:.2} dB), {:.3} GMAC/image ({:.0}% of the best's), {:.0} ms/image, {} params\n",
            c.scene,
            c.tolerance_db,
            c.chosen,
            c.psnr_test,
            c.best,
            c.best_psnr_test,
            c.macs_per_image as f64 / 1e9,
            100.0 * c.macs_vs_best,
            c.render_ms,
            c.params
        ));
    }
    md.push_str("\n| scene | size | params | GMAC/image | PSNR | SSIM | train s | render ms | status |\n|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        md.push_str(&format!(
            "| {} | {}x{} {}+{} | {} | {:.3} | {:.2} | {:.3} | {:.0} | {:.0} | {} |\n",
            r.scene,
            r.depth,
            r.width,
            r.n_coarse,
            r.n_fine,
            r.params,
            r.macs_per_image as f64 / 1e9,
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

/// Writes `capacity.csv`, `capacity_choice.csv`, `capacity.md` and one chart per scene.
pub fn write_outputs(root: &Path, rows: &[CapacityRow]) -> Result<Vec<Choice>> {
    let mut choices = choose(rows, 0.5);
    choices.extend(choose(rows, 1.0));
    crate::tables::write_rows(&root.join("capacity.csv"), rows)?;
    crate::tables::write_rows(&root.join("capacity_choice.csv"), &choices)?;
    nerf::write_atomic(&root.join("capacity.md"), report(rows, &choices).as_bytes())?;
    let mut scenes: Vec<&str> = rows.iter().map(|r| r.scene.as_str()).collect();
    scenes.dedup();
    for s in scenes {
        plots::save(&chart(rows, s), &root.join("plots"), &format!("capacity_{s}"))?;
    }
    Ok(choices)
}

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
    /// Run only this cell (`SCENE-SIZE`, as `--plan` prints them).
    pub cell: Option<String>,
}

/// `capacity`: the sweep (or its plan, or one cell), then its tables, report and charts.
pub fn capacity_cmd(args: &CapacityArgs, progress: bool) -> Result<()> {
    if args.scenes.is_empty() {
        bail!("no scenes: pass --scenes DIR[,DIR...] (experiments scene all --out DIR writes the analytic ones)");
    }
    let sizes = grid(args.grid);
    let downscale = crate::commands::config_from(&args.config)?.downscale;
    let sweep = Sweep {
        base: args.config.clone(),
        eval_views: args.eval_views,
        root: args.out.clone(),
    };
    if args.plan {
        let scenes: Vec<String> = args.scenes.iter().map(|p| p.display().to_string()).collect();
        for dir in &args.scenes {
            let name = dir
                .file_name()
                .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
            for s in &sizes {
                println!(
                    "experiments capacity --cell {} --scenes {} --preset {} --out {}",
                    Sweep::cell_id(&name, s),
                    dir.display(),
                    args.config.preset,
                    args.out.display()
                );
            }
        }
        println!(
            "experiments capacity --scenes {} --preset {} --out {}",
            scenes.join(","),
            args.config.preset,
            args.out.display()
        );
        return Ok(());
    }
    let scenes = args
        .scenes
        .iter()
        .map(|d| SweepScene::load(d, downscale))
        .collect::<Result<Vec<_>>>()?;
    let t0 = std::time::Instant::now();
    let rows = match &args.cell {
        Some(id) => {
            let (scene, size) = find_cell(&scenes, &sizes, id)?;
            vec![sweep.run_cell(scene, &size, &nerf::progress::multi(progress))?]
        }
        None => sweep.run(&scenes, &sizes, args.jobs, progress)?,
    };
    eprintln!(
        "capacity: {} cells in {:.0} s this run",
        rows.len(),
        t0.elapsed().as_secs_f64()
    );
    if args.cell.is_none() {
        for c in write_outputs(&args.out, &rows)? {
            println!(
                "{}: within {:.1} dB of the best ({}, {:.2} dB): {} at {:.2} dB, {:.0}% of its multiply-adds",
                c.scene,
                c.tolerance_db,
                c.best,
                c.best_psnr_test,
                c.chosen,
                c.psnr_test,
                100.0 * c.macs_vs_best
            );
        }
    }
    Ok(())
}

fn find_cell<'a>(scenes: &'a [SweepScene], sizes: &[Size], id: &str) -> Result<(&'a SweepScene, Size)> {
    for s in scenes {
        for size in sizes {
            if Sweep::cell_id(&s.name, size) == id {
                return Ok((s, *size));
            }
        }
    }
    bail!("no capacity cell {id:?} in this grid and these scenes (see --plan)")
}

/// `size`: a short sweep of the user's scene that prints the evidence and recommends a size.
pub fn size_cmd(args: &CapacityArgs, tolerance_db: f64, progress: bool) -> Result<()> {
    if !(0.0..=10.0).contains(&tolerance_db) {
        bail!("--tolerance-db must be between 0 and 10 dB (got {tolerance_db})");
    }
    let downscale = crate::commands::config_from(&args.config)?.downscale;
    let scene = SweepScene::load(&args.scenes[0], downscale)?;
    let sweep = Sweep {
        base: args.config.clone(),
        eval_views: args.eval_views,
        root: args.out.clone(),
    };
    let rows = sweep.run(std::slice::from_ref(&scene), &grid(args.grid), args.jobs, progress)?;
    write_outputs(&args.out, &rows)?;
    println!(
        "{:<16} {:>10} {:>12} {:>8} {:>10}",
        "size", "params", "GMAC/image", "PSNR", "ms/image"
    );
    for r in &rows {
        println!(
            "{:<16} {:>10} {:>12.3} {:>8.2} {:>10.0} {}",
            format!("{}x{} {}+{}", r.depth, r.width, r.n_coarse, r.n_fine),
            r.params,
            r.macs_per_image as f64 / 1e9,
            r.psnr_test,
            r.render_ms,
            if r.status == "ok" { "" } else { &r.status }
        );
    }
    match choose(&rows, tolerance_db).first() {
        Some(c) => println!(
            "recommended: width {}, depth {}, {} + {} samples ({:.2} dB, within {:.1} dB of the best, {} at {:.2} dB; {:.0}% of its multiply-adds)",
            c.width,
            c.depth,
            c.n_coarse,
            c.n_fine,
            c.psnr_test,
            tolerance_db,
            c.best,
            c.best_psnr_test,
            100.0 * c.macs_vs_best
        ),
        None => bail!("every model of the sweep failed to train; see the table above"),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(scene: &str, cell: &str, macs: u64, psnr: f64) -> CapacityRow {
        CapacityRow {
            scene: scene.into(),
            cell: cell.into(),
            width: 0,
            depth: 0,
            n_coarse: 0,
            n_fine: 0,
            seed: 0,
            steps: 0,
            rays_per_step: 0,
            params: macs as usize,
            macs_per_image: macs,
            psnr_test: psnr,
            ssim_test: 0.0,
            train_s: 0.0,
            render_ms: 0.0,
            threads: 1,
            status: "ok".into(),
        }
    }

    #[test]
    fn chooses_the_cheapest_within_tolerance_per_scene() {
        let mut rows = vec![
            row("a", "big", 1000, 30.0),
            row("a", "mid", 100, 29.6),
            row("a", "small", 10, 29.0),
            row("b", "big", 1000, 20.0),
            row("b", "small", 10, 19.9),
        ];
        // A failed run is ignored even when its (stale) PSNR would win.
        let mut bad = row("a", "broken", 1, 31.0);
        bad.status = "training collapsed".into();
        rows.push(bad);
        rows.push(row("a", "nan", 2, f64::NAN));
        let c = choose(&rows, 0.5);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].chosen.as_str(), c[0].best.as_str()), ("mid", "big"));
        assert!((c[0].macs_vs_best - 0.1).abs() < 1e-12);
        assert_eq!(c[1].chosen, "small");
        // At 1 dB the smallest of scene a qualifies; at 0 dB only the best does.
        assert_eq!(choose(&rows, 1.0)[0].chosen, "small");
        assert_eq!(choose(&rows, 0.0)[0].chosen, "big");
        // A scene whose runs all failed gets no choice.
        assert!(choose(&rows[5..6], 0.5).is_empty());
    }

    #[test]
    fn ties_in_cost_go_to_fewer_parameters() {
        let mut a = row("s", "wide", 100, 25.0);
        a.params = 50;
        let mut b = row("s", "deep", 100, 25.0);
        b.params = 40;
        assert_eq!(choose(&[a, b], 0.5)[0].chosen, "deep");
    }
}
