//! `capacity`, `capacity-report` and `size`: the capacity sweep's subcommands.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::capacity::budget;
use crate::capacity::choice::{check_target, recommendation, Rule};
use crate::capacity::descend::descend;
use crate::capacity::report::{merge_rows, write_outputs};
use crate::capacity::{CapacityRow, Job, Sweep, SweepScene};
use crate::cli::capacity::CapacityArgs;

/// `capacity`: the sweep (or its plan, or one cell), then its tables, report and charts.
pub fn capacity_cmd(args: &CapacityArgs, progress: bool) -> Result<()> {
    if args.scenes.is_empty() {
        bail!("no scenes: pass --scenes DIR[,DIR...] (experiments scene all --out DIR writes the analytic ones)");
    }
    if args.report && (args.retime || args.plan || args.cell.is_some()) {
        bail!("--report trains and renders nothing: it cannot go with --retime, --plan or --cell");
    }
    if args.schedule.resume && !(args.plan && args.schedule.scheduler != crate::runtime::schedule::Scheduler::Lines) {
        bail!("--resume plans what is left: it goes with --plan --scheduler parallel or slurm");
    }
    let work = args.work()?;
    if let Some(line) = args.left_out_line()? {
        eprintln!("{line}");
    }
    let downscale = crate::cli::config_from(&args.config)?.downscale;
    // Only a run that trains hears Ctrl-C: --retime, --report and --plan stop at once.
    let trains = !(args.plan || args.report || args.retime);
    let sweep = Sweep {
        preset: args.config.preset,
        base: args.config.overrides(),
        eval_views: args.eval_views,
        root: args.out.clone(),
        work_macs: args.work_macs,
        stop: if trains {
            crate::runtime::stop::Stop::on_signals()?
        } else {
            crate::runtime::stop::Stop::default()
        },
    };
    if args.plan && args.schedule.scheduler != crate::runtime::schedule::Scheduler::Lines {
        return plan_for_scheduler(args, &sweep, &work, downscale);
    }
    if args.plan {
        let scenes: Vec<String> = args.scenes.iter().map(|p| p.display().to_string()).collect();
        let flags = args.flags();
        let mut lines = Vec::new();
        for dir in &args.scenes {
            let name = dir
                .file_name()
                .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
            for s in &work {
                lines.push(format!(
                    "experiments capacity --cell {} --scenes {}{flags}",
                    Sweep::cell_id(&name, s),
                    dir.display(),
                ));
            }
        }
        // The closing whole run merges the cells; --retime then times every model alone.
        lines.push(format!("experiments capacity --scenes {}{flags}", scenes.join(",")));
        lines.push(format!(
            "experiments capacity --scenes {}{flags} --retime",
            scenes.join(",")
        ));
        if args.descend > 0 {
            eprintln!(
                "capacity --plan: the rounds below the grid's edge (--descend {}) depend on the grid's results; the closing whole run trains them",
                args.descend
            );
        }
        crate::runtime::print::print_lines(lines)?;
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
            sweep
                .run_job(scene, &job, &nerf::progress::multi(progress))?
                .into_iter()
                .collect()
        }
        None if args.retime => {
            let mut rows = retime_all(&sweep, &scenes, &work, progress)?;
            descend(&sweep, &scenes, &mut rows, args.descend, |pairs| {
                for (i, job) in pairs {
                    sweep.retime(&scenes[*i], job)?;
                }
                Ok(())
            })?;
            rows
        }
        None if args.report => {
            let mut rows = Vec::new();
            for s in &scenes {
                for job in &work {
                    rows.extend(sweep.fill_train_macs(s, job)?);
                }
            }
            // A large model's pretraining makes a model, not a row: count the rows' cells.
            let with_rows = work.iter().filter(|j| !matches!(j, Job::Pretrain(_))).count();
            let in_grid = rows.len();
            descend(&sweep, &scenes, &mut rows, args.descend, |_| Ok(()))?;
            eprintln!(
                "capacity: {in_grid} of {} cells of the grid finished, {} below it (the report covers those)",
                scenes.len() * with_rows,
                rows.len() - in_grid
            );
            rows
        }
        None => {
            let mut rows = sweep.run(&scenes, &work, args.jobs, progress)?;
            descend(&sweep, &scenes, &mut rows, args.descend, |pairs| {
                sweep.run_pairs(&scenes, pairs, args.jobs, progress)
            })?;
            rows
        }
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

/// `capacity-report`: the capacity outputs from the tables of sweeps run apart; prints the
/// choices.
///
/// # Errors
/// See [`crate::capacity::budget::read_sweeps`] and [`merge_rows`]; no rows; a file that cannot be written.
pub fn capacity_report_cmd(sweeps: &[PathBuf], out: &Path, targets_db: &[f64]) -> Result<()> {
    let rows = merge_rows(crate::capacity::budget::read_sweeps(sweeps)?)?;
    if rows.is_empty() {
        bail!("no rows in {}", crate::capacity::budget::list(sweeps));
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
    let downscale = crate::cli::config_from(&args.config)?.downscale;
    let scene = SweepScene::load(&args.scenes[0], downscale)?;
    let sweep = Sweep {
        preset: args.config.preset,
        base: args.config.overrides(),
        eval_views: args.eval_views,
        root: args.out.clone(),
        work_macs: args.work_macs,
        stop: crate::runtime::stop::Stop::on_signals()?,
    };
    let scenes = std::slice::from_ref(&scene);
    if let Some(line) = args.left_out_line()? {
        eprintln!("{line}");
    }
    let mut rows = sweep.run(scenes, &args.work()?, args.jobs, progress)?;
    descend(&sweep, scenes, &mut rows, args.descend, |pairs| {
        sweep.run_pairs(scenes, pairs, args.jobs, progress)
    })?;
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
            if r.status.is_ok() {
                String::new()
            } else {
                r.status.to_string()
            }
        );
    }
    println!("{}", recommendation(&rows, rule)?);
    Ok(())
}

/// `capacity --plan --scheduler parallel|slurm`: the cells as units of work. A large size's
/// model that pruned cells start from (its pretraining under a budget, else its dense cell)
/// is trained first, in the pretraining phase; the other cells form the array; the closing
/// whole run (which merges the cells and trains `--descend`'s rounds) and `--retime` come last.
fn plan_for_scheduler(args: &CapacityArgs, sweep: &Sweep, work: &[Job], downscale: usize) -> Result<()> {
    use crate::runtime::schedule::{format, Phase, Unit};
    let flags = args.flags();
    let per_step =
        |cfg: &nerf::NerfConfig| crate::engine::train_cost::train_flop_per_step(cfg) * cfg.train.steps as f64;
    // Sizes whose model pruned cells start from.
    let starts: Vec<String> = work
        .iter()
        .filter_map(|j| match j {
            Job::Pruned(p) => Some(p.from.id()),
            _ => None,
        })
        .collect();
    let mut units = Vec::new();
    let (mut left, mut all) = (0, 0);
    for dir in &args.scenes {
        let name = dir
            .file_name()
            .map_or("scene".into(), |n| n.to_string_lossy().into_owned());
        // With --resume, what the folder holds finished is left out.
        let scene = args
            .schedule
            .resume
            .then(|| crate::capacity::SweepScene::load(dir, downscale))
            .transpose()?;
        for job in work {
            all += 1;
            if let Some(scene) = &scene {
                if sweep.is_done(scene, job)? {
                    continue;
                }
            }
            left += 1;
            let (phase, flop) = match job {
                Job::Pretrain(s) => (Phase::Pretrain, per_step(&sweep.pretrain_config(s)?)),
                Job::Dense(s) => {
                    // Under a budget the pruned cells have a pretraining job of their own.
                    let first = args.work_macs.is_none() && starts.contains(&s.id());
                    let phase = if first { Phase::Pretrain } else { Phase::Cell };
                    (phase, per_step(&sweep.config(s)?))
                }
                Job::Pruned(p) => (Phase::Cell, per_step(&sweep.config(&p.from)?)),
            };
            let id = Sweep::cell_id(&name, job);
            units.push(Unit {
                phase,
                command: format!("experiments capacity --cell {id} --scenes {}{flags}", dir.display()),
                id,
                train_flop: flop,
            });
        }
    }
    if args.schedule.resume {
        eprintln!("capacity --plan --resume: {left} of {all} cells left");
    }
    let scenes: Vec<String> = args.scenes.iter().map(|p| p.display().to_string()).collect();
    let whole = format!("experiments capacity --scenes {}{flags}", scenes.join(","));
    units.push(Unit {
        phase: Phase::Merge,
        id: "merge".into(),
        // The scheduler gives the last command its --threads; the first gets the same here.
        command: format!("{whole} --threads {} && {whole} --retime", args.schedule.task_threads),
        train_flop: 0.0,
    });
    let text = format(
        &units,
        args.schedule.scheduler,
        &args.out.display().to_string(),
        args.schedule.task_threads,
        args.jobs,
    );
    crate::runtime::print::print_lines(text.lines())?;
    Ok(())
}

/// `experiments budget`: writes `budget.md`, `budget.csv` and one chart per scene to `out`,
/// and prints the report.
///
/// # Errors
/// See [`budget::read_sweeps`] and [`budget::points`]; no dense model that trained; a file that cannot be
/// written.
pub fn budget_cmd(sweeps: &[PathBuf], out: &Path) -> Result<()> {
    let pts = budget::points(&budget::read_sweeps(sweeps)?)?;
    if pts.is_empty() {
        bail!("no dense model that trained in {}", budget::list(sweeps));
    }
    let plots_dir = out.join("plots");
    std::fs::create_dir_all(&plots_dir).with_context(|| format!("cannot create {}", plots_dir.display()))?;
    crate::analysis::tables::write_rows(&out.join("budget.csv"), &pts)?;
    let md = budget::markdown(&pts);
    nerf::write_atomic(&out.join("budget.md"), md.as_bytes())?;
    for s in budget::scene_order(&pts) {
        crate::plots::save(&budget::chart(&s, &pts), &plots_dir, &format!("budget_{s}"))?;
    }
    print!("{md}");
    Ok(())
}
