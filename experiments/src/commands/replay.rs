//! The replay's subcommands: replay, plan, pretrain, run-cell, merge, report, stability, prune.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nerf::{Checkpoint, Preset};

use crate::cli::ReplayArgs;
use crate::replay::cell::run_cell;
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{Method, Network, Table};
use crate::replay::runner::{self, load_scenes, pretrain, run_cells, Layout};
use crate::replay::study::{self, replay_cells, stability_cells};
use crate::runtime::stop::Stop;

/// The config and output layout of a replay's arguments.
pub fn setup(args: &ReplayArgs) -> Result<(ReplayConfig, Layout)> {
    let preset = args.preset;
    let mut cfg = ReplayConfig::for_preset(preset);
    cfg.nerf.train.engine = args.engine;
    cfg.nerf.train.precision = args.precision;
    if let Some(n) = args.retrain_steps {
        cfg = cfg.with_retrain_steps(n)?;
    }
    if let Some(cap) = args.until_converged {
        cfg.until_converged = Some(crate::replay::preset::UntilConverged::new(cap, args.noise_db)?);
    }
    if let Some(v) = args.eval_views {
        cfg.eval_views = if v == 0 { usize::MAX } else { v };
    }
    cfg.nerf.train.check_engine()?;
    let root = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(preset.name()));
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    Ok((cfg, Layout { root }))
}

/// Cells at once: `--jobs`, or one per worker thread.
fn jobs(args: &ReplayArgs) -> usize {
    args.jobs.unwrap_or_else(rayon::current_num_threads).max(1)
}

fn seeds(args: &ReplayArgs) -> Vec<u64> {
    (0..args.seeds).collect()
}

/// `replay`: pretrain, run all cells, merge.
pub fn replay(args: &ReplayArgs, progress: bool) -> Result<()> {
    let stop = Stop::on_signals()?;
    let (cfg, layout) = setup(args)?;
    let cells = replay_cells(&cfg, &seeds(args), args.only.as_deref())?;
    let scenes = load_scenes(&args.data(), &cfg)?;
    let t0 = std::time::Instant::now();
    run_cells(&cfg, &layout, &scenes, &cells, progress, jobs(args), &stop)?;
    eprintln!(
        "replay: {} cells done in {:.0} s this run",
        cells.len(),
        t0.elapsed().as_secs_f64()
    );
    crate::analysis::merge::merge(&cfg, &layout, &args.data())
}

/// `stability`: the failure cells and CFP over `--seeds` (at least 3).
pub fn stability(args: &ReplayArgs, progress: bool) -> Result<()> {
    let stop = Stop::on_signals()?;
    let (cfg, layout) = setup(args)?;
    if args.seeds < 3 {
        bail!("the stability study needs --seeds 3 or more (got {})", args.seeds);
    }
    let cells = stability_cells(&cfg, &seeds(args));
    let scenes = load_scenes(&args.data(), &cfg)?;
    run_cells(&cfg, &layout, &scenes, &cells, progress, jobs(args), &stop)?;
    crate::analysis::merge::merge(&cfg, &layout, &args.data())
}

/// `plan`: one shell command per unit of work, pretraining first.
pub fn plan(args: &ReplayArgs, stability: bool, schedule: crate::cli::SchedulerArgs) -> Result<()> {
    let resume = schedule.resume;
    use crate::runtime::schedule::{Phase, Unit};
    let (cfg, layout) = setup(args)?;
    let s = seeds(args);
    let cells = if stability {
        stability_cells(&cfg, &s)
    } else {
        replay_cells(&cfg, &s, args.only.as_deref())?
    };
    let common = format!(
        "--preset {} --data {} --out {}{}",
        args.preset.name(),
        args.data().display(),
        layout.root.display(),
        config_flags(args)
    );
    let per_step = crate::engine::train_cost::train_flop_per_step(&cfg.nerf);
    let cap = cfg.until_converged.map_or(1.0, |u| u.cap);
    // What is left: with --resume, the cells not finished and the seeds they still need.
    let mut todo: Vec<&crate::replay::record::CellSpec> = Vec::new();
    for c in &cells {
        if !resume || runner::finished(&layout, &cfg, &c.id)?.is_none() {
            todo.push(c);
        }
    }
    let pretrain_seeds: Vec<u64> = s
        .iter()
        .copied()
        .filter(|&seed| !resume || (todo.iter().any(|c| c.seed == seed) && !runner::pretrained(&cfg, &layout, seed)))
        .collect();
    if resume {
        let mut going_on = 0;
        for c in &todo {
            going_on += usize::from(runner::continues(&layout, &cfg, &c.id)?);
        }
        let on = if going_on > 0 {
            format!(" ({going_on} of them finished and retrained further from where they stopped)")
        } else {
            String::new()
        };
        eprintln!(
            "plan --resume: {} of {} cells{on} and {} of {} pretrainings left",
            todo.len(),
            cells.len(),
            pretrain_seeds.len(),
            s.len()
        );
        if let Some(e) = runner::time_left(&layout, &cfg, &todo) {
            eprintln!("{}", e.line(jobs(args)));
        }
    }
    let mut units: Vec<Unit> = pretrain_seeds
        .iter()
        .map(|seed| Unit {
            phase: Phase::Pretrain,
            id: format!("pretrain-s{seed}"),
            command: format!("experiments pretrain --seed {seed} {common}"),
            train_flop: per_step * cfg.nerf.train.steps as f64,
        })
        .collect();
    units.extend(todo.iter().map(|c| {
        let paper_steps = crate::replay::cell::paper_checkpoints(c.method)
            .last()
            .copied()
            .unwrap_or(0);
        Unit {
            phase: Phase::Cell,
            id: c.id.clone(),
            command: format!("experiments run-cell {} {common}", c.id),
            train_flop: per_step * cfg.scaled(paper_steps) as f64 * cap,
        }
    }));
    units.push(Unit {
        phase: Phase::Merge,
        id: "merge".into(),
        command: format!("experiments merge {common}"),
        train_flop: 0.0,
    });
    // Recorded first, so the merge at the end can name any cell that did not finish.
    std::fs::create_dir_all(&layout.root).with_context(|| format!("creating {}", layout.root.display()))?;
    let ids: Vec<&str> = cells.iter().map(|c| c.id.as_str()).collect();
    nerf::write_atomic(&plan_file(&layout), serde_json::to_string_pretty(&ids)?.as_bytes())?;
    let text = crate::runtime::schedule::format(
        &units,
        schedule.scheduler,
        &layout.root.display().to_string(),
        schedule.task_threads,
        jobs(args),
    );
    crate::runtime::print::print_lines(text.lines())?;
    Ok(())
}

/// The flags that change a replay's config beyond its preset, as `plan` must repeat them on
/// every command it writes (a cell run without them hashes differently and is another cell).
fn config_flags(args: &ReplayArgs) -> String {
    let mut f = String::new();
    if args.engine != nerf::TrainEngine::Fused {
        f.push_str(" --engine dfdx");
    }
    if args.precision != nerf::Precision::Fp32 {
        f.push_str(" --precision bf16");
    }
    if let Some(n) = args.retrain_steps {
        f.push_str(&format!(" --retrain-steps {n}"));
    }
    if let Some(cap) = args.until_converged {
        f.push_str(&format!(" --until-converged {cap} --noise-db {}", args.noise_db));
    }
    if let Some(v) = args.eval_views {
        f.push_str(&format!(" --eval-views {v}"));
    }
    f
}

/// `pretrain`: the cached dense model of one seed.
pub fn pretrain_cmd(args: &ReplayArgs, seed: u64, progress: bool) -> Result<()> {
    let stop = Stop::on_signals()?;
    let (cfg, layout) = setup(args)?;
    let scenes = load_scenes(&args.data(), &cfg)?;
    pretrain(&cfg, &layout, &scenes, seed, progress, &stop)?;
    Ok(())
}

/// `run-cell ID`: one cell, found among the replay's and the stability study's cells for
/// seeds up to the one its id names.
pub fn run_one(id: &str, args: &ReplayArgs, progress: bool) -> Result<()> {
    let stop = Stop::on_signals()?;
    let (cfg, layout) = setup(args)?;
    let seed: u64 = id
        .rsplit_once("-s")
        .and_then(|(_, s)| s.parse().ok())
        .with_context(|| format!("cell id '{id}' does not end in -s<seed>"))?;
    let all: Vec<u64> = (0..=seed).collect();
    let Some(spec) = study::every_cell(&cfg, &all).into_iter().find(|c| c.id == id) else {
        bail!(
            "no cell '{id}' in the {} replay (see `experiments plan`)",
            args.preset.name()
        );
    };
    let scenes = load_scenes(&args.data(), &cfg)?;
    run_cells(&cfg, &layout, &scenes, &[spec], progress, jobs(args), &stop)
}

/// `merge`: tables, plots and report from the cells' files; with `--only` (tables) and
/// `only_seeds`, of those cells alone (the planned cells of other tables or seeds may still
/// be running).
pub fn merge(args: &ReplayArgs, only_seeds: Option<&[u64]>) -> Result<()> {
    let (cfg, layout) = setup(args)?;
    let subset = crate::analysis::merge::Subset {
        tables: args.only.as_deref().map(|o| study::tables(Some(o))).transpose()?,
        seeds: only_seeds.map(<[u64]>::to_vec),
    };
    check_planned_cells_done(&cfg, &layout, &subset)?;
    crate::analysis::merge::merge_tables(&cfg, &layout, &args.data(), &subset)
}

/// Where `plan` records the cells it planned, for `merge` to check.
fn plan_file(layout: &Layout) -> std::path::PathBuf {
    layout.root.join("plan.json")
}

/// The cells `plan` recorded (of `subset`) that are not finished under this config, named
/// in the error (the first ten); no plan recorded, nothing to check.
fn check_planned_cells_done(
    cfg: &ReplayConfig,
    layout: &Layout,
    subset: &crate::analysis::merge::Subset,
) -> Result<()> {
    let path = plan_file(layout);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    let mut planned: Vec<String> =
        serde_json::from_str(&text).with_context(|| format!("malformed {}", path.display()))?;
    if let Some(t) = &subset.tables {
        // A cell id starts with its table's name (`A1-coarse-one-shot-50-s0`).
        planned.retain(|id| {
            id.split('-')
                .next()
                .and_then(|p| p.parse::<Table>().ok())
                .is_some_and(|x| t.contains(&x))
        });
    }
    if let Some(s) = &subset.seeds {
        // ... and ends with its seed's.
        planned.retain(|id| {
            id.rsplit_once("-s")
                .and_then(|(_, n)| n.parse::<u64>().ok())
                .is_some_and(|n| s.contains(&n))
        });
    }
    let mut missing = Vec::new();
    for id in &planned {
        if crate::replay::runner::finished(layout, cfg, id)?.is_none() {
            missing.push(id.as_str());
        }
    }
    if !missing.is_empty() {
        let more = if missing.len() > 10 {
            format!(" and {} more", missing.len() - 10)
        } else {
            String::new()
        };
        bail!(
            "{} of the {} cells planned in {} are not finished: {}{more}; run them, then merge again",
            missing.len(),
            planned.len(),
            path.display(),
            missing[..missing.len().min(10)].join(", ")
        );
    }
    Ok(())
}

/// `report`: `report.md` from a tidy CSV, with the all-white PSNR of `data`'s test views and
/// the coarse-network controls of the given `SEED=PATH` pretrained checkpoints.
///
/// # Errors
/// An unreadable or malformed tidy CSV, a malformed `SEED=PATH`, a checkpoint that cannot be
/// loaded, a scene that cannot be loaded, an output that cannot be written.
pub fn report_cmd(tidy: &Path, preset: Preset, data: &Path, pretrained: &[String], out: &Path) -> Result<()> {
    let cfg = ReplayConfig::for_preset(preset);
    let rows = crate::analysis::tables::read_tidy(tidy)?;
    let test = nerf::Scene::load(data, "test", cfg.nerf.downscale)?;
    let mut ctx = crate::analysis::verdicts::Context::for_views(&test, cfg.eval_views);
    for p in pretrained {
        let Some((seed, path)) = p.split_once('=') else {
            bail!("--pretrained takes SEED=PATH, not {p:?}");
        };
        let seed: u64 = seed
            .parse()
            .with_context(|| format!("--pretrained: bad seed in {p:?}"))?;
        let ck = nerf::Checkpoint::load(Path::new(path))?;
        let c = crate::replay::controls::controls(&ck.model, &ck.config.render, &test, cfg.eval_views)?;
        println!(
            "seed {seed}: model {:.2} dB, even samples {:.2}, untrained coarse {:.2}, white {:.2} ({} views)",
            c.model_db, c.even_db, c.untrained_coarse_db, c.white_db, c.views
        );
        ctx.controls.push((seed, c));
    }
    let report = crate::analysis::report::report(&cfg, &[], &rows, &ctx);
    nerf::write_atomic(out, report.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}

/// `prune`: one cell by hand on a user's checkpoint.
#[allow(clippy::too_many_arguments)]
pub fn prune_cmd(
    checkpoint: &Path,
    data: &Path,
    coarse: f64,
    fine: f64,
    method: Method,
    preset: Preset,
    out: &Path,
    progress: bool,
) -> Result<()> {
    for (name, s) in [("--coarse", coarse), ("--fine", fine)] {
        prune::check_sparsity(s).with_context(|| name.to_string())?;
    }
    let pre = Checkpoint::load(checkpoint)?;
    let mut cfg = ReplayConfig::for_preset(preset);
    if pre.config.field != cfg.nerf.field {
        bail!(
            "{} is of another architecture ({}) than the {} preset ({})",
            checkpoint.display(),
            pre.config.field.describe(),
            preset.name(),
            cfg.nerf.field.describe()
        );
    }
    cfg.nerf = pre.config;
    let scenes = load_scenes(data, &cfg)?;
    let network = match (coarse > 0.0, fine > 0.0) {
        (true, false) => Network::Coarse,
        (false, true) => Network::Fine,
        _ => Network::Both,
    };
    let spec = study::cell(Table::Manual, network, method, coarse, fine, pre.config.train.seed);
    let res = run_cell(&spec, &cfg, &pre, &scenes, &nerf::progress::multi(progress), None)?.result;
    crate::analysis::tables::write_tidy(&out.join("rows.csv"), &res.rows)?;
    nerf::write_atomic(&out.join("cell.json"), serde_json::to_string_pretty(&res)?.as_bytes())?;
    let last = res.rows.last().context("the cell produced no rows")?;
    println!(
        "{}",
        serde_json::json!({
            "status": res.status, "message": res.message, "final_psnr_test": last.psnr_test, "final_psnr_val": last.psnr_val,
            "sparsity_coarse": last.sparsity_coarse, "sparsity_fine": last.sparsity_fine, "removed_frac": last.removed_frac,
        })
    );
    Ok(())
}
