//! `pilot`: runs the candidates (resumable) in lanes and writes the report after each run.

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::{bail, Result};

use crate::pilot::{candidate, report, run, Candidate, PilotRun};
use crate::runtime::{lanes::run_in_lanes, stop::Stop};

/// What `pilot` was asked for.
#[derive(Clone, Debug)]
pub struct PilotArgs {
    pub data_root: PathBuf,
    pub out: PathBuf,
    /// Candidate specs; empty: the built-in grid.
    pub candidates: Vec<String>,
    pub seeds: Vec<u64>,
    pub jobs: usize,
    pub list: bool,
    pub report_only: bool,
    /// Print the runs for a scheduler instead of running them.
    pub plan: Option<crate::cli::SchedulerArgs>,
    /// `--resume` given without `--plan` (refused).
    pub resume: bool,
}

/// Runs the pilot.
///
/// # Errors
/// A malformed candidate, a missing scene, a failed run or write.
pub fn pilot_cmd(a: &PilotArgs) -> Result<()> {
    let cands: Vec<Candidate> = if a.candidates.is_empty() {
        candidate::default_grid()
    } else {
        a.candidates
            .iter()
            .map(|s| Candidate::parse(s))
            .collect::<Result<_>>()?
    };
    if a.seeds.is_empty() {
        bail!("--seeds: give at least one seed");
    }
    // The costliest first, so the lanes finish together.
    let mut items: Vec<(Candidate, u64)> = cands
        .iter()
        .flat_map(|c| a.seeds.iter().map(move |&s| (c.clone(), s)))
        .collect();
    items.sort_by(|x, y| y.0.train_flop().total_cmp(&x.0.train_flop()).then(x.1.cmp(&y.1)));
    if let Some(schedule) = a.plan {
        return plan(a, &cands, &items, schedule);
    }
    if a.resume {
        bail!("--resume plans what is left: it goes with --plan");
    }
    if a.list {
        for (c, s) in &items {
            println!("{} seed {s}: {:.1} TFLOP", c.id(), c.train_flop() / 1e12);
        }
        return Ok(());
    }
    for c in &cands {
        let dir = a.data_root.join(&c.scene);
        if !dir.is_dir() {
            bail!("candidate {}: no scene folder {}", c.id(), dir.display());
        }
    }
    std::fs::create_dir_all(&a.out)?;
    let finished = Mutex::new(Vec::<PilotRun>::new());
    let jobs = a.jobs.max(1);
    // Finished runs are loaded in the lanes' thread count, the one they were run with.
    let per_lane = (rayon::current_num_threads() / jobs).max(1);
    let write = |runs: &[PilotRun]| -> Result<String> {
        let mut runs = runs.to_vec();
        runs.sort_by_key(|r| (items.iter().position(|i| i.0 == r.candidate && i.1 == r.seed), r.seed));
        report::write(&a.out, &runs)
    };
    if a.report_only {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(per_lane).build()?;
        let runs: Vec<PilotRun> = pool.install(|| {
            items
                .iter()
                .filter_map(|(c, s)| run::load_finished(&run::run_dir(&a.out, c, *s), c, *s))
                .collect()
        });
        print!("{}", write(&runs)?);
        return Ok(());
    }
    let stop = Stop::on_signals()?;
    let log = |m: &str| eprintln!("{m}");
    run_in_lanes(&items, jobs, |(c, s)| {
        let r = run::run(c, *s, &a.data_root, &a.out, &stop, &log)?;
        let mut f = finished.lock().map_err(|_| anyhow::anyhow!("a lane panicked"))?;
        f.push(r);
        write(&f)?;
        Ok(())
    })?;
    let f = finished.into_inner().map_err(|_| anyhow::anyhow!("a lane panicked"))?;
    print!("{}", write(&f)?);
    Ok(())
}

/// `pilot --plan`: one unit per candidate and seed (a resumable run on one lane), then the
/// report from every run (`--report-only`).
fn plan(
    a: &PilotArgs,
    cands: &[Candidate],
    items: &[(Candidate, u64)],
    schedule: crate::cli::SchedulerArgs,
) -> Result<()> {
    use crate::runtime::schedule::{format, Phase, Unit};
    let common = format!("--data-root {} --out {}", a.data_root.display(), a.out.display());
    // With --resume, the runs finished on the tasks' thread count are left out.
    let left: Vec<&(Candidate, u64)> = items
        .iter()
        .filter(|(c, s)| {
            !schedule.resume
                || run::load_finished_on(&run::run_dir(&a.out, c, *s), c, *s, schedule.task_threads).is_none()
        })
        .collect();
    if schedule.resume {
        eprintln!("pilot --plan --resume: {} of {} runs left", left.len(), items.len());
    }
    let mut units: Vec<Unit> = left
        .into_iter()
        .map(|(c, s)| Unit {
            phase: Phase::Cell,
            id: format!("{}-seed{s}", c.id()),
            command: format!(
                "experiments pilot {common} --candidate {} --seeds {s} --jobs 1",
                c.spec()
            ),
            train_flop: c.train_flop(),
        })
        .collect();
    let all: Vec<String> = cands.iter().map(Candidate::spec).collect();
    let seeds: Vec<String> = a.seeds.iter().map(u64::to_string).collect();
    units.push(Unit {
        phase: Phase::Merge,
        id: "merge".into(),
        command: format!(
            "experiments pilot {common} --candidate {} --seeds {} --jobs 1 --report-only",
            all.join(","),
            seeds.join(",")
        ),
        train_flop: 0.0,
    });
    let text = format(
        &units,
        schedule.scheduler,
        &a.out.display().to_string(),
        schedule.task_threads,
        a.jobs.max(1),
    );
    crate::runtime::print::print_lines(text.lines())?;
    Ok(())
}
