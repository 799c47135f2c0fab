//! The `experiments` binary: parses arguments and dispatches to [`experiments::commands`].

use clap::error::ErrorKind;
use clap::Parser;
use experiments::cli::capacity::CapacityArgs;
use experiments::cli::{Cli, Command};
use experiments::commands::{self, model, replay};

#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn run(cli: Cli) -> anyhow::Result<()> {
    #[cfg(not(feature = "mimalloc"))]
    for name in experiments::runtime::alloc::keep_freed_memory() {
        eprintln!("warning: glibc refused mallopt({name}); training may run slower");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.max(1))
        .build_global()?;
    let progress = !cli.quiet;
    match cli.command {
        None => {
            // No command is `replay` with every default, as clap defines them.
            let Some(Command::Replay { replay: args }) = Cli::try_parse_from(["experiments", "replay"])?.command else {
                anyhow::bail!("`experiments replay` did not parse as the replay command");
            };
            replay::replay(&args, progress)
        }
        Some(Command::Bench {
            preset,
            models,
            out,
            scenes,
            reps,
            kernels_only,
            only,
        }) => commands::bench::bench_cmd(
            preset,
            models,
            out,
            &scenes,
            commands::bench::BenchOpts {
                reps,
                kernels_only,
                only,
            },
            progress,
        ),
        Some(Command::Replay { replay }) => replay::replay(&replay, progress),
        Some(Command::Plan {
            replay,
            stability,
            schedule,
        }) => replay::plan(&replay, stability, schedule),
        Some(Command::Pretrain { replay, seed }) => replay::pretrain_cmd(&replay, seed, progress),
        Some(Command::RunCell { id, replay }) => replay::run_one(&id, &replay, progress),
        Some(Command::Merge { replay, only_seeds }) => replay::merge(&replay, only_seeds.as_deref()),
        Some(Command::Report {
            tidy,
            preset,
            data,
            pretrained,
            out,
        }) => replay::report_cmd(&tidy, preset, &data, &pretrained, &out),
        Some(Command::Stability { replay }) => replay::stability(&replay, progress),
        Some(Command::Prune {
            checkpoint,
            data,
            coarse,
            fine,
            method,
            preset,
            out,
        }) => replay::prune_cmd(&checkpoint, &data, coarse, fine, method, preset, &out, progress),
        Some(Command::Train {
            data,
            out,
            config,
            eval,
            log_every,
            no_collapse_check,
        }) => {
            let mut cfg = experiments::cli::config_from(&config)?;
            if no_collapse_check {
                cfg.train.collapse_check_step = 0;
            }
            model::train(&data, cfg, &out, eval, log_every, progress)
        }
        Some(Command::Eval {
            checkpoint,
            data,
            split,
        }) => model::eval(&checkpoint, &data, &split, progress),
        Some(Command::Render {
            checkpoint,
            data,
            split,
            out,
        }) => model::render(&checkpoint, &data, &split, &out, progress),
        Some(Command::Capacity {
            sweep,
            scenes,
            plan,
            schedule,
            cell,
            large_sparse,
            retime,
            report,
            target_db,
        }) => {
            let mut args = CapacityArgs::from_sweep(&sweep, scenes, plan, cell);
            args.large_sparse = large_sparse;
            args.schedule = schedule;
            args.retime = retime;
            args.report = report;
            args.targets_db = target_db
                .into_iter()
                .map(experiments::capacity::choice::check_target)
                .collect::<anyhow::Result<_>>()?;
            commands::capacity::capacity_cmd(&args, progress)
        }
        Some(Command::Size {
            data,
            tolerance_db,
            target_db,
            sweep,
        }) => commands::capacity::size_cmd(
            &CapacityArgs::for_size(&sweep, data),
            match target_db {
                Some(t) => experiments::capacity::choice::Rule::AtLeast(t),
                None => experiments::capacity::choice::Rule::Within(tolerance_db),
            },
            progress,
        ),
        Some(Command::Export { checkpoint, out, dense }) => model::export(&checkpoint, &out, dense),
        Some(Command::Scene { name, size, out }) => commands::scene::scene_cmd(&name, size, &out),
        Some(Command::CapacityReport { sweeps, out, target_db }) => {
            let targets = target_db
                .into_iter()
                .map(experiments::capacity::choice::check_target)
                .collect::<anyhow::Result<Vec<_>>>()?;
            commands::capacity::capacity_report_cmd(&sweeps, &out, &targets)
        }
        Some(Command::Budget { sweeps, out }) => commands::capacity::budget_cmd(&sweeps, &out),
        Some(Command::Scales { replay, out }) => commands::scales::scales_cmd(&replay, &out),
        Some(Command::Pilot {
            data_root,
            out,
            candidate,
            seeds,
            jobs,
            list,
            report_only,
            plan,
            schedule,
        }) => {
            let args = commands::pilot::PilotArgs {
                data_root,
                out,
                candidates: candidate,
                seeds,
                jobs,
                list,
                report_only,
                plan: plan.then_some(schedule),
                resume: schedule.resume,
            };
            commands::pilot::pilot_cmd(&args)
        }
        Some(Command::BenchTrain {
            data,
            config,
            timed,
            block_samples,
        }) => model::bench_train(&data, experiments::cli::config_from(&config)?, timed, block_samples),
    }
}

/// The command line, parsed. A value clap refuses (an unknown preset, a sparsity that is not
/// a number) is reported in one line, as every other bad input is, without clap's hint line.
fn parse_args() -> Cli {
    match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::InvalidValue | ErrorKind::ValueValidation) => {
            let msg = e.to_string();
            eprintln!("{}", msg.lines().next().unwrap_or("error: invalid value"));
            std::process::exit(2);
        }
        Err(e) => e.exit(),
    }
}

fn main() {
    let checked = experiments::runtime::stop::write_errors_not_signals()
        .map_err(anyhow::Error::from)
        .and_then(|()| nerf::kernels::Kernel::check_env().map_err(anyhow::Error::from));
    if let Err(e) = checked.and_then(|_| run(parse_args())) {
        // One line naming the problem, with its causes.
        let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
        eprintln!("error: {}", chain.join(": "));
        // 130, as a shell reports a command stopped by Ctrl-C.
        let stopped = e.downcast_ref::<experiments::runtime::stop::Stopped>().is_some()
            || matches!(e.downcast_ref(), Some(nerf::NerfError::Stopped { .. }));
        std::process::exit(if stopped { 130 } else { 1 });
    }
}
