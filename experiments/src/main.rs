//! The `experiments` binary: parses arguments and dispatches to [`experiments::commands`].

use clap::Parser;
use experiments::cli::{Cli, Command};
use experiments::commands;

fn run(cli: Cli) -> anyhow::Result<()> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.max(1))
        .build_global()?;
    let progress = !cli.quiet;
    match cli.command {
        None => anyhow::bail!(
            "the replay is not built yet; see `experiments --help` for train, eval, render, bench"
        ),
        Some(Command::Train {
            data,
            preset,
            out,
            steps,
            seed,
            width,
            depth,
            eval,
        }) => {
            let mut cfg = commands::preset_config(&preset, width, depth)?;
            if let Some(s) = steps {
                cfg.train.steps = s;
            }
            if let Some(s) = seed {
                cfg.train.seed = s;
            }
            commands::train(&data, cfg, &out, eval, progress)
        }
        Some(Command::Eval {
            checkpoint,
            data,
            split,
        }) => commands::eval(&checkpoint, &data, &split, progress),
        Some(Command::Render {
            checkpoint,
            data,
            split,
            out,
        }) => commands::render(&checkpoint, &data, &split, &out, progress),
        Some(Command::Bench {
            data,
            preset,
            steps,
            width,
            depth,
            nc,
            nf,
            rays,
        }) => {
            let mut cfg = commands::preset_config(&preset, width, depth)?;
            cfg.render.n_coarse = nc.unwrap_or(cfg.render.n_coarse);
            cfg.render.n_fine = nf.unwrap_or(cfg.render.n_fine);
            cfg.train.rays_per_step = rays.unwrap_or(cfg.train.rays_per_step);
            commands::bench_train(&data, cfg, steps)
        }
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        // One line naming the problem, with its causes.
        eprintln!(
            "error: {}",
            e.chain()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(": ")
        );
        std::process::exit(1);
    }
}
