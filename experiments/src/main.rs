//! The `experiments` binary: parses arguments and dispatches to [`experiments::commands`].

use clap::Parser;
use experiments::cli::{Cli, Command};
use experiments::commands;

fn run(cli: Cli) -> anyhow::Result<()> {
    experiments::alloc::keep_freed_memory();
    rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads.max(1))
        .build_global()?;
    let progress = !cli.quiet;
    match cli.command {
        None => anyhow::bail!("the replay is not built yet; see `experiments --help`"),
        Some(Command::Train {
            data,
            out,
            config,
            eval,
        }) => commands::train(&data, commands::config_from(&config)?, &out, eval, progress),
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
            config,
            timed,
        }) => commands::bench_train(&data, commands::config_from(&config)?, timed),
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        // One line naming the problem, with its causes.
        let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
        eprintln!("error: {}", chain.join(": "));
        std::process::exit(1);
    }
}
