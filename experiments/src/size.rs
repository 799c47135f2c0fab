//! What the capacity sweep says: per scene, the smallest model within a tolerance of the best
//! PSNR, as a table, a report and a chart; and the `capacity` and `size` subcommands.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::capacity::{grid, pruned_grid, CapacityRow, Grid, Job, Sweep, SweepScene};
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

impl Choice {
    /// One line: the scene, the chosen model against the best, and what it saves.
    pub fn summary(&self) -> String {
        self.line(&format!("within {:.1} dB", self.tolerance_db))
    }

    /// The summary's line under another rule's name (`at least 30.0 dB`).
    fn line(&self, rule: &str) -> String {
        format!(
            "{} ({rule}): {} at {:.2} dB (best {} at {:.2} dB), {:.3} GMAC/image ({:.0}% of the best's), {:.0} ms/image, {} params",
            self.scene,
            self.chosen,
            self.psnr_test,
            self.best,
            self.best_psnr_test,
            self.macs_per_image as f64 / 1e9,
            100.0 * self.macs_vs_best,
            self.render_ms,
            self.params
        )
    }

    fn new(tolerance_db: f64, chosen: &CapacityRow, best: &CapacityRow) -> Self {
        Choice {
            scene: chosen.scene.clone(),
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
        }
    }
}

/// Per scene (in order of first appearance): its best dense model, and the dense model with
/// the fewest multiply-adds per image (then fewest parameters) whose PSNR is at least
/// `floor(best PSNR)`, if any. Pruned rows, rows whose training failed and non-finite PSNRs
/// are ignored.
fn cheapest_above(rows: &[CapacityRow], floor: impl Fn(f64) -> f64) -> Vec<(&CapacityRow, Option<&CapacityRow>)> {
    crate::tables::first_seen(rows.iter().map(|r| r.scene.as_str()))
        .into_iter()
        .filter_map(|scene| {
            let ok: Vec<&CapacityRow> = rows
                .iter()
                .filter(|r| r.scene == scene && r.kind == "dense" && r.status == "ok" && r.psnr_test.is_finite())
                .collect();
            let best = *ok.iter().max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))?;
            let min = floor(best.psnr_test);
            let chosen = ok
                .iter()
                .filter(|r| r.psnr_test >= min)
                .min_by_key(|r| (r.macs_per_image, r.params, r.cell.clone()))
                .copied();
            Some((best, chosen))
        })
        .collect()
}

/// Per scene (in order of first appearance), the dense model with the fewest multiply-adds
/// per image (then fewest parameters) whose PSNR is within `tolerance_db` of the scene's best
/// dense model. Pruned rows, rows whose training failed and non-finite PSNRs are ignored.
pub fn choose(rows: &[CapacityRow], tolerance_db: f64) -> Vec<Choice> {
    cheapest_above(rows, |best| best - tolerance_db)
        .into_iter()
        .filter_map(|(best, chosen)| Some(Choice::new(tolerance_db, chosen?, best)))
        .collect()
}

/// The smallest model of a scene that reaches a fixed PSNR, or the scene's best where none did.
#[derive(Clone, Debug, PartialEq)]
pub struct Reach {
    pub scene: String,
    pub target_db: f64,
    pub best: String,
    pub best_psnr_test: f64,
    /// The cheapest model at or above the target; its `tolerance_db` is the best's PSNR less
    /// the target (the relative rule that would make the same choice).
    pub chosen: Option<Choice>,
}

impl Reach {
    /// One line: the scene, the model that reaches the target (or that none did), the best.
    pub fn summary(&self) -> String {
        match &self.chosen {
            Some(c) => c.line(&format!("at least {:.1} dB", self.target_db)),
            None => format!(
                "{} (at least {:.1} dB): no model of the sweep reached it (best {} at {:.2} dB)",
                self.scene, self.target_db, self.best, self.best_psnr_test
            ),
        }
    }
}

/// Per scene (in order of first appearance), the dense model with the fewest multiply-adds
/// per image (then fewest parameters) whose PSNR is at least `target_db`. A fixed quality
/// answers "how small" where a scene's own best is far above what its user needs: on
/// sphere_64 the relative rule measured how closely a size had learned one silhouette.
pub fn reach(rows: &[CapacityRow], target_db: f64) -> Vec<Reach> {
    cheapest_above(rows, |_| target_db)
        .into_iter()
        .map(|(best, chosen)| Reach {
            scene: best.scene.clone(),
            target_db,
            best: best.cell.clone(),
            best_psnr_test: best.psnr_test,
            chosen: chosen.map(|c| Choice::new(best.psnr_test - target_db, c, best)),
        })
        .collect()
}

/// A target PSNR of `--target-db`, checked: finite and between 0 and 100 dB.
pub fn check_target(target_db: f64) -> Result<f64> {
    if !(0.0..=100.0).contains(&target_db) {
        bail!("--target-db must be a PSNR between 0 and 100 dB (got {target_db})");
    }
    Ok(target_db)
}

/// A warning when a choice says less about the scene than about the budget: the chosen
/// model is the most expensive dense model of its scene that trained, so the curve had not
/// flattened within the sizes tried (at this step budget, more capacity still paid).
pub fn unsaturated(rows: &[CapacityRow], c: &Choice) -> Option<String> {
    let largest = rows
        .iter()
        .filter(|r| r.scene == c.scene && r.kind == "dense" && r.status == "ok" && r.psnr_test.is_finite())
        .max_by_key(|r| r.macs_per_image)?;
    (largest.cell == c.chosen).then(|| {
        format!(
            "not saturated: {} is the largest model that trained; the scene may need more, or the budget ({} steps x {} rays) may be too short for smaller models to catch up (a sweep at another --steps/--rays and `experiments budget` set the sizes by training work)",
            c.chosen, largest.steps, largest.rays_per_step
        )
    })
}

/// `capacity.md`: per scene, the sweep's table, the chosen sizes at 0.5 and 1 dB and those
/// that reach the `--target-db` PSNRs.
pub fn report(rows: &[CapacityRow], choices: &[Choice], reaches: &[Reach]) -> String {
    let mut md = String::from("# Capacity sweep\n\n");
    md.push_str("Dense models of each size trained for the same steps with the same rays per step; PSNR is the mean over the scored test views.\n\n");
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
    md.push_str("\n| scene | size | kind | nonzero params | nonzero GMAC/image | PSNR | SSIM | train s | render ms | status |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        md.push_str(&format!(
            "| {} | {}x{} {}+{} | {} | {} | {:.3} | {:.2} | {:.3} | {:.0} | {:.0} | {} |\n",
            r.scene,
            r.depth,
            r.width,
            r.n_coarse,
            r.n_fine,
            if r.kind == "dense" {
                "dense".to_string()
            } else {
                format!("{} {:.0}%", r.kind, 100.0 * r.target_sparsity)
            },
            r.nonzero_params,
            r.nonzero_macs_per_image as f64 / 1e9,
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
    let ok = |r: &&CapacityRow| r.status == "ok" && r.psnr_test.is_finite();
    let best = |scene: &str, fits: &dyn Fn(&CapacityRow) -> bool| {
        rows.iter()
            .filter(ok)
            .filter(|r| r.scene == scene && r.kind == "dense" && fits(r))
            .max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))
            .map(|r| (r.cell.clone(), r.psnr_test))
    };
    rows.iter()
        .filter(ok)
        .filter(|r| r.kind != "dense")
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
        ("dense", "dense"),
        ("one-shot", "pruned one-shot"),
        ("iterative", "pruned iterative"),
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
        .filter(|r| r.kind == "dense" && r.train_s.is_finite())
        .collect();
    if dense.is_empty() {
        return String::new();
    }
    let mut md = String::from("\n## What the training cost\n\nDense cells only; seconds are each cell's own, on its lane's threads (a resumed cell counts the time before its interruption). Multiply-adds are estimated as 3x the forward pass's weight products for every ray and sample trained; GFLOP/s = 2 x multiply-adds / seconds, per lane.\n\n| scene | cells | lane hours | training TMAC | GFLOP/s per lane | longest cell |\n|---|---|---|---|---|---|\n");
    let scenes = crate::tables::first_seen(dense.iter().map(|r| r.scene.as_str()));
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
    crate::tables::write_rows(&root.join("capacity.csv"), rows)?;
    crate::tables::write_rows(&root.join("capacity_choice.csv"), &choices)?;
    let versus = large_vs_small(rows);
    let md = report(rows, &choices, &reaches) + &cost_md(rows) + &versus_md(&versus);
    nerf::write_atomic(&root.join("capacity.md"), md.as_bytes())?;
    let scenes = crate::tables::first_seen(rows.iter().map(|r| r.scene.as_str()));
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
    /// Also prune the 128- and 256-wide base-depth models (large-sparse against small-dense).
    pub large_sparse: bool,
    /// Train nothing: render every finished cell's kept model again on all threads, one at
    /// a time, and rewrite the outputs.
    pub retime: bool,
    /// Train nothing: write the outputs from the cells finished so far.
    pub report: bool,
    /// Fixed PSNRs: the report also names the smallest model that reaches each.
    pub targets_db: Vec<f64>,
}

impl CapacityArgs {
    /// The command-line flags that make a cell what this sweep's cell is (preset, budget,
    /// grid, scored views, large-sparse, output folder), each with a leading space: `--plan`
    /// prints them so that a scheduled cell hashes like the cell a whole run would make.
    pub fn flags(&self) -> String {
        let c = &self.config;
        let mut f = format!(" --preset {}", c.preset);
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
        let grid = match self.grid {
            Grid::Full => "full",
            Grid::Axes => "axes",
        };
        f += &format!(" --grid {grid} --eval-views {}", self.eval_views);
        if self.large_sparse {
            f += " --large-sparse";
        }
        f + &format!(" --out {}", self.out.display())
    }

    /// The jobs of the sweep: the grid's dense sizes, then (with `large_sparse`) the pruned.
    pub fn work(&self) -> Vec<Job> {
        let sizes = grid(self.grid);
        let mut work: Vec<Job> = sizes.iter().map(|s| Job::Dense(*s)).collect();
        if self.large_sparse {
            work.extend(pruned_grid(&sizes).into_iter().map(Job::Pruned));
        }
        work
    }
}

/// `capacity`: the sweep (or its plan, or one cell), then its tables, report and charts.
pub fn capacity_cmd(args: &CapacityArgs, progress: bool) -> Result<()> {
    if args.scenes.is_empty() {
        bail!("no scenes: pass --scenes DIR[,DIR...] (experiments scene all --out DIR writes the analytic ones)");
    }
    if args.report && (args.retime || args.plan || args.cell.is_some()) {
        bail!("--report trains and renders nothing: it cannot go with --retime, --plan or --cell");
    }
    let work = args.work();
    let downscale = crate::commands::config_from(&args.config)?.downscale;
    // Only a run that trains hears Ctrl-C: --retime, --report and --plan stop at once.
    let trains = !(args.plan || args.report || args.retime);
    let sweep = Sweep {
        base: args.config.clone(),
        eval_views: args.eval_views,
        root: args.out.clone(),
        stop: if trains {
            crate::stop::Stop::on_signals()
        } else {
            crate::stop::Stop::default()
        },
    };
    if args.plan {
        let scenes: Vec<String> = args.scenes.iter().map(|p| p.display().to_string()).collect();
        let flags = args.flags();
        for dir in &args.scenes {
            let name = dir
                .file_name()
                .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
            for s in &work {
                println!(
                    "experiments capacity --cell {} --scenes {}{flags}",
                    Sweep::cell_id(&name, s),
                    dir.display(),
                );
            }
        }
        // The closing whole run merges the cells; --retime then times every model alone.
        println!("experiments capacity --scenes {}{flags}", scenes.join(","));
        println!("experiments capacity --scenes {}{flags} --retime", scenes.join(","));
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
            let (scene, job) = find_cell(&scenes, &work, id)?;
            vec![sweep.run_job(scene, &job, &nerf::progress::multi(progress))?]
        }
        None if args.retime => retime_all(&sweep, &scenes, &work, progress)?,
        None if args.report => {
            let mut rows = Vec::new();
            for s in &scenes {
                for job in &work {
                    rows.extend(sweep.fill_train_macs(s, job)?);
                }
            }
            eprintln!(
                "capacity: {} of {} cells finished (the report covers those)",
                rows.len(),
                scenes.len() * work.len()
            );
            rows
        }
        None => sweep.run(&scenes, &work, args.jobs, progress)?,
    };
    eprintln!(
        "capacity: {} cells in {:.0} s this run",
        rows.len(),
        t0.elapsed().as_secs_f64()
    );
    if args.cell.is_none() {
        let (choices, reaches) = write_outputs(&args.out, &rows, &args.targets_db)?;
        for c in choices {
            println!("{}", c.summary());
        }
        for r in reaches {
            println!("{}", r.summary());
        }
    }
    Ok(())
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
            if (q.steps, q.rays_per_step) != (r.steps, r.rays_per_step) {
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

/// `capacity-report`: the capacity outputs from the tables of sweeps run apart; prints the
/// choices.
///
/// # Errors
/// See [`crate::budget::read_sweeps`] and [`merge_rows`]; no rows; a file that cannot be written.
pub fn capacity_report_cmd(sweeps: &[PathBuf], out: &Path, targets_db: &[f64]) -> Result<()> {
    let rows = merge_rows(crate::budget::read_sweeps(sweeps)?)?;
    if rows.is_empty() {
        bail!("no rows in {}", crate::budget::list(sweeps));
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let (choices, reaches) = write_outputs(out, &rows, targets_db)?;
    for c in choices {
        println!("{}", c.summary());
    }
    for r in reaches {
        println!("{}", r.summary());
    }
    Ok(())
}

/// `--retime`: every finished cell whose model was kept, rendered again alone on all
/// threads (unfinished cells are left alone, not trained); then all finished rows.
fn retime_all(sweep: &Sweep, scenes: &[SweepScene], work: &[Job], progress: bool) -> Result<Vec<CapacityRow>> {
    let bar = nerf::progress::bar((scenes.len() * work.len()) as u64, progress, "retime");
    let (mut done, mut skipped) = (0, 0);
    for s in scenes {
        for job in work {
            match sweep.retime(s, job)? {
                Some(_) => done += 1,
                None => skipped += 1,
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    eprintln!(
        "retimed {done} cells on {} threads ({skipped} unfinished or without a kept model)",
        rayon::current_num_threads()
    );
    sweep.rows(scenes.iter(), work)
}

fn find_cell<'a>(scenes: &'a [SweepScene], work: &[Job], id: &str) -> Result<(&'a SweepScene, Job)> {
    for s in scenes {
        for job in work {
            if Sweep::cell_id(&s.name, job) == id {
                return Ok((s, *job));
            }
        }
    }
    bail!("no capacity cell {id:?} in this grid and these scenes (see --plan)")
}

/// How `size` picks its recommendation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rule {
    /// The smallest model within this many dB of the sweep's best.
    Within(f64),
    /// The smallest model at or above this PSNR.
    AtLeast(f64),
}

/// `size`: a short sweep of the user's scene that prints the evidence and recommends a size.
pub fn size_cmd(args: &CapacityArgs, rule: Rule, progress: bool) -> Result<()> {
    match rule {
        Rule::Within(t) if !(0.0..=10.0).contains(&t) => {
            bail!("--tolerance-db must be between 0 and 10 dB (got {t})")
        }
        Rule::AtLeast(t) => {
            check_target(t)?;
        }
        Rule::Within(_) => {}
    }
    let downscale = crate::commands::config_from(&args.config)?.downscale;
    let scene = SweepScene::load(&args.scenes[0], downscale)?;
    let sweep = Sweep {
        base: args.config.clone(),
        eval_views: args.eval_views,
        root: args.out.clone(),
        stop: crate::stop::Stop::on_signals(),
    };
    let rows = sweep.run(std::slice::from_ref(&scene), &args.work(), args.jobs, progress)?;
    let targets: Vec<f64> = match rule {
        Rule::AtLeast(t) => vec![t],
        Rule::Within(_) => Vec::new(),
    };
    write_outputs(&args.out, &rows, &targets)?;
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
    println!("{}", recommendation(&rows, rule)?);
    Ok(())
}

/// What `size` prints under its table: the recommended size and why, with a warning when
/// the sweep could not tell (the largest model chosen); an error when nothing qualifies.
pub fn recommendation(rows: &[CapacityRow], rule: Rule) -> Result<String> {
    let (c, why) = match rule {
        Rule::Within(t) => {
            let Some(c) = choose(rows, t).into_iter().next() else {
                bail!("every model of the sweep failed to train; see the table above");
            };
            let why = format!("within {t:.1} dB of the best, {} at {:.2} dB", c.best, c.best_psnr_test);
            (c, why)
        }
        Rule::AtLeast(t) => {
            let Some(r) = reach(rows, t).into_iter().next() else {
                bail!("every model of the sweep failed to train; see the table above");
            };
            let Some(c) = r.chosen else {
                bail!(
                    "no model of the sweep reached {t:.1} dB (best {} at {:.2} dB): lower --target-db, or sweep a larger --grid or budget",
                    r.best,
                    r.best_psnr_test
                );
            };
            let why = format!(
                "at least {t:.1} dB; the best, {}, has {:.2} dB",
                r.best, r.best_psnr_test
            );
            (c, why)
        }
    };
    let mut out = format!(
        "recommended: width {}, depth {}, {} + {} samples ({:.2} dB, {why}; {:.0}% of its multiply-adds)",
        c.width,
        c.depth,
        c.n_coarse,
        c.n_fine,
        c.psnr_test,
        100.0 * c.macs_vs_best
    );
    if let Some(w) = unsaturated(rows, &c) {
        out += &format!("\nwarning: {w}");
    }
    Ok(out)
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
            kind: "dense".into(),
            from: String::new(),
            target_sparsity: 0.0,
            params: macs as usize,
            nonzero_params: macs as usize,
            macs_per_image: macs,
            nonzero_macs_per_image: macs,
            psnr_test: psnr,
            ssim_test: 0.0,
            train_s: 0.0,
            train_macs: 0,
            render_ms: 0.0,
            threads: 1,
            render_threads: 1,
            status: "ok".into(),
        }
    }

    fn collapsed(mut r: CapacityRow) -> CapacityRow {
        r.status = "training collapsed".into();
        r
    }

    #[test]
    fn the_cost_table_sums_each_scenes_dense_training() {
        let mut rows = vec![row("a", "x", 1, 20.0), row("a", "y", 1, 21.0), row("b", "z", 1, 22.0)];
        for (r, (s, m)) in rows.iter_mut().zip([(100.0, 1e12), (3500.0, 2e12), (7200.0, 0.0)]) {
            r.train_s = s;
            r.train_macs = m as u64;
        }
        let mut pruned = row("a", "p", 1, 20.0);
        pruned.kind = "one-shot".into();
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
    fn chooses_the_cheapest_within_tolerance_per_scene() {
        let mut rows = vec![
            row("a", "big", 1000, 30.0),
            row("a", "mid", 100, 29.6),
            row("a", "small", 10, 29.0),
            row("b", "big", 1000, 20.0),
            row("b", "small", 10, 19.9),
        ];
        // A failed run is ignored even when its (stale) PSNR would win.
        rows.push(collapsed(row("a", "broken", 1, 31.0)));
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
    fn pruned_models_meet_the_best_dense_model_that_costs_no_more() {
        let mut small = row("s", "small", 10, 20.0);
        (small.nonzero_params, small.render_ms) = (100, 5.0);
        let mut mid = row("s", "mid", 20, 22.0);
        (mid.nonzero_params, mid.render_ms) = (300, 9.0);
        let mut pruned = row("s", "big-90", 50, 21.0);
        (pruned.kind, pruned.nonzero_params, pruned.render_ms) = ("one-shot".into(), 320, 6.0);
        let mut tiny = row("s", "big-99", 50, 19.0);
        (tiny.kind, tiny.nonzero_params, tiny.render_ms) = ("iterative".into(), 50, 4.0);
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
    fn a_choice_of_the_largest_model_is_flagged_unsaturated() {
        let rows = vec![row("a", "big", 1000, 30.0), row("a", "small", 10, 25.0)];
        let c = &choose(&rows, 0.5)[0];
        assert_eq!(c.chosen, "big");
        assert!(unsaturated(&rows, c).unwrap().contains("not saturated"));
        // With a flat curve the small one is chosen, and nothing is flagged.
        let flat = vec![row("a", "big", 1000, 30.0), row("a", "small", 10, 29.8)];
        let c = &choose(&flat, 0.5)[0];
        assert_eq!(c.chosen, "small");
        assert!(unsaturated(&flat, c).is_none());
    }

    #[test]
    fn a_fixed_target_picks_the_cheapest_model_at_or_above_it() {
        let mut rows = vec![
            row("a", "big", 1000, 35.0),
            row("a", "mid", 100, 32.0),
            row("a", "small", 10, 27.0),
            row("b", "big", 1000, 21.0),
        ];
        rows.push(collapsed(row("a", "broken", 1, 40.0)));
        let r = reach(&rows, 30.0);
        assert_eq!(r.len(), 2);
        // Scene a: mid is the cheapest at or above 30 dB (the relative rule at 35 - 30 dB agrees).
        let c = r[0].chosen.as_ref().unwrap();
        assert_eq!((c.chosen.as_str(), r[0].best.as_str()), ("mid", "big"));
        assert_eq!(c.tolerance_db, 5.0);
        assert_eq!(choose(&rows, 5.0)[0].chosen, "mid");
        // A model exactly at the target reaches it.
        assert_eq!(reach(&rows, 27.0)[0].chosen.as_ref().unwrap().chosen, "small");
        // Scene b never got there: no choice, its best named.
        assert!(r[1].chosen.is_none());
        assert!(
            r[1].summary()
                .contains("no model of the sweep reached it (best big at 21.00 dB)"),
            "{}",
            r[1].summary()
        );
        assert!(
            r[0].summary().starts_with("a (at least 30.0 dB): mid at 32.00 dB"),
            "{}",
            r[0].summary()
        );
        let md = report(&rows, &[], &r);
        assert!(md.contains("- b (at least 30.0 dB): no model"), "{md}");
    }

    #[test]
    fn the_recommendation_follows_its_rule_and_refuses_an_unreached_target() {
        let rows = vec![
            row("a", "big", 1000, 35.0),
            row("a", "mid", 100, 32.0),
            row("a", "small", 10, 27.0),
        ];
        let within = recommendation(&rows, Rule::Within(0.5)).unwrap();
        assert!(
            within.contains("within 0.5 dB of the best") && within.contains("warning: not saturated"),
            "{within}"
        );
        let at = recommendation(&rows, Rule::AtLeast(25.0)).unwrap();
        assert!(
            at.contains("(27.00 dB, at least 25.0 dB; the best, big, has 35.00 dB; 1% of its multiply-adds)"),
            "{at}"
        );
        assert!(!at.contains("warning"), "{at}");
        let err = recommendation(&rows, Rule::AtLeast(36.0)).unwrap_err().to_string();
        assert!(
            err.contains("no model of the sweep reached 36.0 dB (best big at 35.00 dB)"),
            "{err}"
        );
        assert!(recommendation(&[], Rule::AtLeast(20.0)).is_err());
        assert!(check_target(f64::NAN).is_err() && check_target(101.0).is_err() && check_target(30.0).is_ok());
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

    #[test]
    fn ties_in_cost_go_to_fewer_parameters() {
        let mut a = row("s", "wide", 100, 25.0);
        a.params = 50;
        let mut b = row("s", "deep", 100, 25.0);
        b.params = 40;
        assert_eq!(choose(&[a, b], 0.5)[0].chosen, "deep");
    }
}
