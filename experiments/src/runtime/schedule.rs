//! A study's units of work (pretraining per seed, one unit per cell, the final merge) written
//! out for a scheduler: plain command lines, a GNU parallel script, or a Slurm submission
//! script. Pure: the units come from the study (`commands::replay::plan`); this file only
//! formats them.

use std::fmt::Write as _;

/// Which phase a unit belongs to; a phase starts when the one before it is done.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Pretrain,
    Cell,
    Merge,
}

/// One unit of work: a shell command and the training it does.
#[derive(Clone, Debug, PartialEq)]
pub struct Unit {
    pub phase: Phase,
    /// Names the unit's log file (a cell's id, `pretrain-s0`, `merge`).
    pub id: String,
    /// The command, without `--threads` (the scheduler adds the task's count).
    pub command: String,
    /// Floating-point operations of its training (0 for merge).
    pub train_flop: f64,
}

/// How `plan` writes the units.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Scheduler {
    /// One command per line, in phase order.
    Lines,
    /// A shell script running each phase with GNU parallel.
    Parallel,
    /// A Slurm submission script: pretraining jobs, the cells as one array after them, merge.
    Slurm,
}

/// Training FLOP/s one thread is assumed to sustain when a time limit is set: well below
/// what the fused step measures on the machines tried (about 50 GFLOP/s per core), so a
/// slower node still finishes inside its limit.
pub const ASSUMED_FLOPS_PER_THREAD: f64 = 10e9;
/// Margin on top of the estimate for renders, evaluation and start-up.
pub const TIME_MARGIN: f64 = 2.0;
/// The shortest time limit a task is given (seconds).
pub const MIN_LIMIT_S: f64 = 600.0;

/// A task's time limit for `flop` of training on `threads` threads, as Slurm's `H:MM:SS`.
pub fn time_limit(flop: f64, threads: usize) -> String {
    let s = (TIME_MARGIN * flop / (ASSUMED_FLOPS_PER_THREAD * threads.max(1) as f64)).max(MIN_LIMIT_S);
    let s = s.ceil() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The units written for `scheduler`. `out` is the study's folder (logs go to `out/logs`),
/// `threads` each task's CPUs and `--threads`, `jobs` the cells run at once by `parallel`.
pub fn format(units: &[Unit], scheduler: Scheduler, out: &str, threads: usize, jobs: usize) -> String {
    let of = |p: Phase| units.iter().filter(move |u| u.phase == p);
    let with_threads = |u: &Unit| format!("{} --threads {threads}", u.command);
    let mut o = String::new();
    match scheduler {
        Scheduler::Lines => {
            for p in [Phase::Pretrain, Phase::Cell, Phase::Merge] {
                for u in of(p) {
                    let _ = writeln!(o, "{}", u.command);
                }
            }
        }
        Scheduler::Parallel => {
            let _ = writeln!(o, "#!/usr/bin/env bash\n# Each phase with GNU parallel: pretraining one seed at a time, then {jobs} cells at once, then merge.\nset -euo pipefail\nmkdir -p {}", quote(&format!("{out}/logs")));
            let pre: Vec<String> = of(Phase::Pretrain).map(&with_threads).collect();
            let cells: Vec<String> = of(Phase::Cell).map(&with_threads).collect();
            for (cmds, j) in [(pre, 1), (cells, jobs.max(1))] {
                let _ = writeln!(
                    o,
                    "parallel --halt now,fail=1 -j{j} <<'UNITS'\n{}\nUNITS",
                    cmds.join("\n")
                );
            }
            for u in of(Phase::Merge) {
                let _ = writeln!(o, "{}", u.command);
            }
        }
        Scheduler::Slurm => slurm(&mut o, units, out, threads),
    }
    o
}

/// `s` quoted for the shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn slurm(o: &mut String, units: &[Unit], out: &str, threads: usize) {
    let of = |p: Phase| units.iter().filter(move |u| u.phase == p).collect::<Vec<_>>();
    let (pre, cells, merge) = (of(Phase::Pretrain), of(Phase::Cell), of(Phase::Merge));
    let cell_flop = cells.iter().map(|u| u.train_flop).fold(0.0, f64::max);
    let logs = format!("{out}/logs");
    let _ = writeln!(
        o,
        "#!/usr/bin/env bash\n\
         # Slurm submission: {} pretraining job(s), then the {} cells as one array, then merge.\n\
         # OUT must be on storage every node sees: each task writes its cell there, merge reads them all.\n\
         # Submit from the folder the plan was made in (its paths are relative to it), with\n\
         # `experiments` on every node's PATH. Tasks are requeued when preempted (--requeue) and\n\
         # resume from their last save (a cell saves at every checkpoint and on SIGTERM); a task\n\
         # killed otherwise is requeued by hand (`scontrol requeue JOB_TASK`), or the plan is\n\
         # submitted again (finished cells are skipped). Merge runs when every task has ended, and names the cells that did\n\
         # not finish (exiting non-zero) if any. Logs: OUT/logs/<unit id>.log, appended to by\n\
         # every attempt.\n\
         # Time limits assume {:.0} GFLOP/s per thread with a margin of {TIME_MARGIN}x.\n\
         set -euo pipefail\n\
         OUT={}\n\
         mkdir -p \"$OUT/logs\"",
        pre.len(),
        cells.len(),
        ASSUMED_FLOPS_PER_THREAD / 1e9,
        quote(out)
    );
    // Named by its content, so that a later plan's list never changes what the tasks of an
    // array still running read.
    let listing: String = cells.iter().map(|u| format!("{} {}\n", u.id, u.command)).collect();
    let cells_txt = format!("{out}/cells-{}.txt", super::hash::fnv(&listing));
    if !cells.is_empty() {
        let _ = write!(o, "cat > {} <<'CELLS'\n{listing}CELLS\n", quote(&cells_txt));
    }
    let _ = writeln!(o, "PRE=");
    for u in &pre {
        let _ = writeln!(
            o,
            "PRE=\"$PRE:$(sbatch --parsable --job-name=cfp-{} --cpus-per-task={threads} --time={} --requeue --open-mode=append --output={} --wrap {})\"",
            u.id,
            time_limit(u.train_flop, threads),
            quote(&format!("{logs}/{}.log", u.id)),
            quote(&format!("{} --threads {threads}", u.command))
        );
    }
    // Each array task reads its line: the cell's id names its log, the rest is its command.
    let task = format!(
        "line=$(sed -n \"${{SLURM_ARRAY_TASK_ID}}p\" {cells_txt}); id=${{line%% *}}; {{ echo \"== $id: attempt ${{SLURM_RESTART_COUNT:-0}} of job ${{SLURM_JOB_ID:-?}} on $(hostname) at $(date -u +%FT%TZ)\"; eval \"${{line#* }} --threads {threads}\"; }} >> {logs_q}/\"$id\".log 2>&1",
        cells_txt = quote(&cells_txt),
        logs_q = quote(&logs),
    );
    let dep = if pre.is_empty() {
        String::new()
    } else {
        "--dependency=afterok${PRE} ".into()
    };
    // Merge waits for every task to end, whatever its outcome, and checks the cells itself.
    let merge_dep = if cells.is_empty() {
        dep.replace("afterok", "afterany")
    } else {
        let _ = writeln!(
            o,
            "ARRAY=$(sbatch --parsable {dep}--array=1-{} --job-name=cfp-cells --cpus-per-task={threads} --time={} --requeue --output=/dev/null --wrap {})",
            cells.len(),
            time_limit(cell_flop, threads),
            quote(&task)
        );
        "--dependency=afterany:$ARRAY ".into()
    };
    for u in &merge {
        let _ = writeln!(
            o,
            "sbatch --parsable {merge_dep}--job-name=cfp-merge --cpus-per-task={threads} --time={} --open-mode=append --output={} --wrap {}",
            time_limit(0.0, threads),
            quote(&format!("{logs}/merge.log")),
            quote(&format!("{} --threads {threads}", u.command))
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn units() -> Vec<Unit> {
        let u = |phase, id: &str, command: &str, train_flop| Unit {
            phase,
            id: id.into(),
            command: command.into(),
            train_flop,
        };
        vec![
            u(
                Phase::Pretrain,
                "pretrain-s0",
                "experiments pretrain --seed 0 --out /s/o",
                7.2e13,
            ),
            u(Phase::Cell, "A1-x-s0", "experiments run-cell A1-x-s0 --out /s/o", 1e12),
            u(Phase::Cell, "A2-y-s0", "experiments run-cell A2-y-s0 --out /s/o", 3e13),
            u(Phase::Merge, "merge", "experiments merge --out /s/o", 0.0),
        ]
    }

    #[test]
    fn time_limits_follow_the_training_work() {
        // 3e13 FLOP on 2 threads at 10 GFLOP/s each, twice over: 3000 s.
        assert_eq!(time_limit(3e13, 2), "0:50:00");
        assert_eq!(time_limit(0.0, 2), "0:10:00");
        assert_eq!(time_limit(7.2e14, 1), "40:00:00");
    }

    #[test]
    fn lines_keep_the_phase_order_and_parallel_adds_threads() {
        let l = format(&units(), Scheduler::Lines, "/s/o", 1, 2);
        let lines: Vec<&str> = l.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[0].contains("pretrain") && lines[3].contains("merge"));
        let p = format(&units(), Scheduler::Parallel, "/s/o", 1, 2);
        assert!(p.contains(
            "parallel --halt now,fail=1 -j2 <<'UNITS'\nexperiments run-cell A1-x-s0 --out /s/o --threads 1\n"
        ));
    }

    #[test]
    fn the_slurm_script_submits_pretraining_then_an_array_of_every_cell_then_merge() {
        let s = format(&units(), Scheduler::Slurm, "/s/o", 2, 1);
        assert!(s.contains("OUT='/s/o'"), "{s}");
        assert!(s.contains("A2-y-s0 experiments run-cell A2-y-s0 --out /s/o\n"), "{s}");
        // The array waits on the pretraining, has one task per cell and the longest cell's limit.
        assert!(s.contains("--dependency=afterok${PRE} --array=1-2 --job-name=cfp-cells --cpus-per-task=2 --time=0:50:00 --requeue"), "{s}");
        assert!(
            s.contains("--job-name=cfp-pretrain-s0 --cpus-per-task=2 --time=2:00:00 --requeue --open-mode=append"),
            "{s}"
        );
        // Merge waits for every task to end, ok or not (a requeued task's first failure would
        // leave `afterok` unsatisfiable for good), and checks the cells itself.
        assert!(s.contains("--dependency=afterany:$ARRAY --job-name=cfp-merge"), "{s}");
        // Every attempt appends to the cell's log (quoted once more inside --wrap's quotes).
        assert!(s.contains(r#"} >> '\''/s/o/logs'\''/"$id".log 2>&1"#), "{s}");
        assert!(s.contains("--threads 2"), "{s}");
        // Nothing left to run (a resumed plan): no array, merge only.
        let merge_only: Vec<Unit> = units().into_iter().filter(|u| u.phase == Phase::Merge).collect();
        let m = format(&merge_only, Scheduler::Slurm, "/s/o", 2, 1);
        assert!(!m.contains("--array") && !m.contains("$ARRAY"), "{m}");
        assert!(m.contains("sbatch --parsable --job-name=cfp-merge"), "{m}");
        // The script is valid bash.
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("submit.sh");
        std::fs::write(&f, &s).unwrap();
        let ok = std::process::Command::new("bash").arg("-n").arg(&f).status().unwrap();
        assert!(ok.success(), "bash -n refused:\n{s}");
    }
}
