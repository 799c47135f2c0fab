//! The binary's contract on bad input: one line on stderr naming the problem, non-zero exit.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The longest any child of these tests may run. Each command here ends within a minute at
/// the smoke preset; one that hangs is killed and its test fails, instead of the suite
/// waiting forever on its output.
const CHILD_LIMIT: Duration = Duration::from_secs(600);

/// Waits for `child` until `deadline`; past it, kills the child and fails the test.
fn wait_until(child: &mut Child, deadline: Instant, what: &str) -> ExitStatus {
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after its time limit; killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Reads `r` to its end on a thread of its own (so a full pipe never blocks the child).
fn read_all(mut r: impl Read + Send + 'static) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = r.read_to_end(&mut v);
        v
    })
}

/// Runs the binary with `args` (quiet), its output captured, killed after [`CHILD_LIMIT`].
fn exp(args: &[&str]) -> Output {
    exp_with(args, &[])
}

/// `exp` with environment variables set.
fn exp_with(args: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args(["--quiet"])
        .args(args)
        .envs(envs.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (out, err) = (
        read_all(child.stdout.take().unwrap()),
        read_all(child.stderr.take().unwrap()),
    );
    let status = wait_until(
        &mut child,
        Instant::now() + CHILD_LIMIT,
        &format!("experiments {args:?}"),
    );
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

fn fails_with(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line, got: {err}");
    assert!(lines[0].contains(needle), "'{}' does not name '{needle}'", lines[0]);
    assert!(!err.contains("panicked"), "{err}");
}

fn lego() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/lego_100")
        .to_string_lossy()
        .into_owned()
}

#[test]
fn bad_inputs_give_one_line_and_nonzero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    fails_with(
        &exp(&["train", "--data", "/no/such/scene", "--preset", "smoke", "--out", &out]),
        "/no/such/scene",
    );
    fails_with(
        &exp(&["train", "--data", &lego(), "--preset", "huge", "--out", &out]),
        "huge",
    );
    fails_with(
        &exp(&["eval", "--checkpoint", "/no/such.safetensors", "--data", &lego()]),
        "/no/such.safetensors",
    );
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"garbage").unwrap();
    fails_with(
        &exp(&["eval", "--checkpoint", &junk.to_string_lossy(), "--data", &lego()]),
        "junk.safetensors",
    );
    let bf16_on_dfdx = ["--preset", "smoke", "--engine", "dfdx", "--precision", "bf16"];
    fails_with(
        &exp(&[&["train", "--data", &lego(), "--out", &out][..], &bf16_on_dfdx].concat()),
        "precision bf16 needs the fused engine",
    );
    fails_with(
        &exp(&[&["replay", "--out", &out][..], &bf16_on_dfdx].concat()),
        "precision bf16 needs the fused engine",
    );
}

/// `bench-train` times steps and judges no model: a preset's first few dozen steps are near
/// white, and its collapse check (scaled down with `--steps`) must not turn the timing into
/// an error (it did: "training collapsed at step 4" for `--preset reduced --steps 30`).
#[test]
fn bench_train_times_early_steps_without_a_collapse_check() {
    let t = exp(&[
        "bench-train",
        "--data",
        &lego(),
        "--preset",
        "reduced",
        "--steps",
        "30",
        "--timed",
        "2",
        "--threads",
        "1",
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let stdout = String::from_utf8_lossy(&t.stdout);
    let row: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert!(row["median_sec_per_step"].as_f64().unwrap() > 0.0, "{row}");
}

#[test]
fn train_then_eval_prints_json_and_rejects_a_missing_split() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let t = exp(&[
        "train",
        "--data",
        &lego(),
        "--preset",
        "smoke",
        "--steps",
        "3",
        "--out",
        &out,
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    // The run records what computed it: the default engine and precision, and a kernel.
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run.json")).unwrap()).unwrap();
    assert_eq!(
        (run["engine"].as_str(), run["precision"].as_str()),
        (Some("fused"), Some("fp32"))
    );
    assert!(
        nerf::kernels::Kernel::parse(run["kernel"].as_str().unwrap()).is_some(),
        "{run}"
    );
    let ck = dir.path().join("checkpoint.safetensors").to_string_lossy().into_owned();
    let e = exp(&["eval", "--checkpoint", &ck, "--data", &lego(), "--split", "val"]);
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let stdout = String::from_utf8_lossy(&e.stdout);
    let last: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert!(last["mean_psnr"].as_f64().unwrap() > 5.0);
    assert_eq!(last["views"].as_array().unwrap().len(), 10);
    fails_with(
        &exp(&["eval", "--checkpoint", &ck, "--data", &lego(), "--split", "holdout"]),
        "holdout",
    );
}

#[test]
fn new_commands_refuse_bad_input_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    fails_with(&exp(&["scene", "teapot", "--out", &out]), "teapot");
    fails_with(&exp(&["scene", "sphere", "--size", "4", "--out", &out]), "--size");
    fails_with(
        &exp(&["export", "--checkpoint", "/no/such.safetensors", "--out", &out]),
        "/no/such.safetensors",
    );
    fails_with(
        &exp(&["size", "--data", &lego(), "--tolerance-db=-1", "--out", &out]),
        "--tolerance-db",
    );
    fails_with(
        &exp(&["size", "--data", &lego(), "--target-db", "150", "--out", &out]),
        "--target-db",
    );
    fails_with(
        &exp(&[
            "capacity",
            "--scenes",
            &lego(),
            "--target-db",
            "30,-2",
            "--report",
            "--out",
            &out,
        ]),
        "--target-db",
    );
    fails_with(
        &exp(&["capacity", "--grid", "diagonal", "--scenes", &lego(), "--out", &out]),
        "diagonal",
    );
    fails_with(
        &exp(&[
            "capacity",
            "--scenes",
            "/no/such/scene",
            "--preset",
            "smoke",
            "--out",
            &out,
        ]),
        "/no/such/scene",
    );
    fails_with(&exp(&["bench", "--reps", "0", "--out", &out]), "--reps");
    fails_with(
        &exp(&["replay", "--preset", "smoke", "--until-converged", "0.5", "--out", &out]),
        "--until-converged",
    );
    fails_with(
        &exp(&[
            "replay",
            "--preset",
            "smoke",
            "--until-converged",
            "2",
            "--noise-db",
            "NaN",
            "--out",
            &out,
        ]),
        "--noise-db",
    );
    // A plan repeats every flag that changes the replay's config on each command it writes.
    let plan = exp(&[
        "plan",
        "--preset",
        "smoke",
        "--precision",
        "bf16",
        "--retrain-steps",
        "40",
        "--until-converged",
        "2",
        "--eval-views",
        "0",
        "--out",
        &out,
    ]);
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    let text = String::from_utf8_lossy(&plan.stdout);
    assert!(text.lines().count() > 3, "{text}");
    for line in text.lines() {
        for flag in [
            "--precision bf16",
            "--retrain-steps 40",
            "--until-converged 2 --noise-db 0.1",
            "--eval-views 0",
        ] {
            assert!(line.contains(flag), "{line} lacks {flag}");
        }
    }
    fails_with(
        &exp(&["budget", "--sweeps", "/no/such/sweep", "--out", &out]),
        "no sweep at /no/such/sweep",
    );
    fails_with(
        &exp(&["capacity-report", "--sweeps", "/no/such/capacity.csv", "--out", &out]),
        "no sweep at /no/such/capacity.csv",
    );
    let junk = dir.path().join("junk");
    std::fs::create_dir_all(&junk).unwrap();
    // A folder without the table names the file it looked for.
    fails_with(
        &exp(&["budget", "--sweeps", &junk.to_string_lossy(), "--out", &out]),
        "junk/capacity.csv",
    );
    std::fs::write(junk.join("capacity.csv"), "scene,cell\nlego,x\n").unwrap();
    fails_with(
        &exp(&["budget", "--sweeps", &junk.to_string_lossy(), "--out", &out]),
        "malformed row",
    );
}

/// A planned cell must be the cell a whole run makes: the plan repeats the sweep's budget,
/// grid, scored views and large-sparse flag (a cell run without them hashes differently and
/// a later whole run would retrain it).
#[test]
fn capacity_plan_carries_the_sweeps_flags() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let flags = [
        "--preset",
        "smoke",
        "--steps",
        "30",
        "--rays",
        "64",
        "--seed",
        "3",
        "--eval-views",
        "2",
        "--large-sparse",
        "--sigma-bias-init",
        "0.1",
        "--collapse-margin-db",
        "0.5",
        "--descend",
        "2",
    ];
    let lego = lego();
    let mut args = vec!["capacity", "--plan", "--scenes", &lego, "--out", &out];
    args.extend(flags);
    let o = exp(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = text.lines().collect();
    // The rounds below the edge cannot be planned: the closing run trains them, and says so.
    assert!(String::from_utf8_lossy(&o.stderr).contains("--descend 2"));
    // 9 dense sizes, 2 wide ones x 2 methods x 4 sparsities, the closing merge and retime.
    assert_eq!(lines.len(), 9 + 16 + 2, "{text}");
    assert!(lines[lines.len() - 1].ends_with("--retime"));
    assert!(lines
        .iter()
        .any(|l| l.contains("--cell lego_100-4x256-32+64-iterative-90 ")));
    for l in &lines {
        for want in [
            "--preset smoke",
            "--steps 30",
            "--rays 64",
            "--seed 3",
            "--grid axes",
            "--eval-views 2",
            "--large-sparse",
            "--sigma-bias-init 0.1",
            "--collapse-margin-db 0.5",
            "--descend 2",
        ] {
            assert!(l.contains(want), "{l:?} lacks {want:?}");
        }
        assert!(
            l.trim_end_matches(" --retime").ends_with(&format!("--out {out}")),
            "{l}"
        );
    }
}

/// `--min-steps` under `--work` leaves out the grid's sizes the budget buys too few steps,
/// names them with their steps, keeps the large sizes' pretraining for `--large-sparse`, and
/// is refused without `--work`.
#[test]
fn capacity_min_steps_leaves_out_what_the_work_cannot_train() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let lego = lego();
    let base = ["capacity", "--plan", "--scenes", &lego, "--out", &out, "--rays", "256"];
    let mut args = base.to_vec();
    args.extend(["--work", "1e12", "--min-steps", "500", "--large-sparse"]);
    let o = exp(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    // At 256 rays, 1e12 buys 4x64 32+64 370 steps, 4x64 64+128 185, 8x64 232, 4x128 111,
    // 4x256 31: five of the nine sizes; 4x64 16+32 (739) and the narrower ones stay.
    assert!(
        err.contains("--min-steps 500 leaves out 5 of the grid's sizes"),
        "{err}"
    );
    assert!(err.contains("4x128-32+64 (111 steps)"), "{err}");
    let cell = |id: &str| text.lines().any(|l| l.contains(&format!("--cell lego_100-{id} ")));
    for kept in [
        "4x16-32+64",
        "4x64-16+32",
        "4x128-32+64-pretrain",
        "4x256-32+64-one-shot-95",
    ] {
        assert!(cell(kept), "{kept} missing:\n{text}");
    }
    for gone in ["4x64-32+64", "8x64-32+64", "4x128-32+64", "4x256-32+64"] {
        assert!(!cell(gone), "{gone} planned:\n{text}");
    }
    assert!(text.lines().all(|l| l.contains("--min-steps 500")), "{text}");
    let mut args = base.to_vec();
    args.extend(["--min-steps", "500"]);
    fails_with(&exp(&args), "--min-steps needs --work");
}

/// `capacity --report` trains nothing: it writes the outputs from the cells finished so far.
#[test]
fn capacity_report_trains_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("sphere_16").to_string_lossy().into_owned();
    let o = exp(&["scene", "sphere", "--size", "16", "--out", &scene]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("sweep");
    let out_s = out.to_string_lossy().into_owned();
    let o = exp(&[
        "capacity", "--report", "--scenes", &scene, "--preset", "smoke", "--out", &out_s,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("0 of 9 cells of the grid finished, 0 below it"), "{err}");
    assert!(out.join("capacity.md").is_file());
    assert!(!out.join("cells").exists() && !out.join("models").exists());
    fails_with(
        &exp(&["capacity", "--report", "--retime", "--scenes", &scene, "--out", &out_s]),
        "--retime",
    );
}

/// Starts the binary with `args`, waits (at most [`CHILD_LIMIT`]) for stderr to show
/// `ready`, sends SIGINT and returns the exit code and the rest of stderr (failing if it
/// runs on for 60 s after the signal).
#[cfg(unix)]
fn interrupt(args: &[&str], ready: &str) -> (Option<i32>, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args(["--quiet", "--threads", "1"])
        .args(args)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // stderr's lines arrive on a channel, so that waiting for one can time out.
    let (tx, lines) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + CHILD_LIMIT;
    let mut seen = String::new();
    while !seen.contains(ready) {
        let left = deadline.saturating_duration_since(Instant::now());
        match lines.recv_timeout(left) {
            Ok(line) => {
                seen.push_str(&line);
                seen.push('\n');
            }
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("{args:?}: no '{ready}' on stderr ({e:?}; killed): {seen}");
            }
        }
    }
    // SAFETY: signals a child this test owns.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) }, 0);
    let what = format!("{args:?} after SIGINT");
    let status = wait_until(&mut child, Instant::now() + Duration::from_secs(60), &what);
    // The child has exited: its stderr is at its end, and the reader thread ends with it.
    let mut rest = String::new();
    while let Ok(line) = lines.recv_timeout(Duration::from_secs(10)) {
        rest.push_str(&line);
        rest.push('\n');
    }
    (status.code(), rest)
}

/// Ctrl-C (SIGINT) during `capacity` stops the cells in training at their next step with a
/// partial checkpoint each, writes no cell file, and exits with status 130.
#[cfg(unix)]
#[test]
fn capacity_stops_on_sigint_and_keeps_a_partial_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("sphere_16").to_string_lossy().into_owned();
    let o = exp(&["scene", "sphere", "--size", "16", "--out", &scene]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("sweep");
    // Far more steps than the test waits for: only the signal ends it.
    let (code, rest) = interrupt(
        &[
            "capacity",
            "--preset",
            "smoke",
            "--steps",
            "1000000",
            "--jobs",
            "1",
            "--scenes",
            &scene,
            "--out",
            &out.to_string_lossy(),
        ],
        ": training",
    );
    assert_eq!(code, Some(130), "{rest}");
    assert!(
        rest.contains("partial checkpoint saved") && rest.contains("stopped by a signal"),
        "{rest}"
    );
    let partials: Vec<_> = std::fs::read_dir(out.join("models"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial.json"))
        .collect();
    assert_eq!(partials.len(), 1, "one cell was training");
    let cells = out.join("cells");
    assert!(!cells.exists() || std::fs::read_dir(cells).unwrap().next().is_none());
}

/// Ctrl-C during `train` checkpoints the step it reached; the same command resumes there.
#[cfg(unix)]
#[test]
fn train_stops_on_sigint_with_a_checkpoint_that_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let lego = lego();
    let args = [
        "train",
        "--data",
        &lego,
        "--preset",
        "smoke",
        "--steps",
        "1000000",
        "--log-every",
        "1",
        "--out",
        &out,
    ];
    let (code, rest) = interrupt(&args, "step 1:");
    assert_eq!(code, Some(130), "{rest}");
    assert!(rest.contains("training stopped at step"), "{rest}");
    let ck = dir.path().join("checkpoint.safetensors");
    assert!(ck.is_file());
    let (_, rest) = interrupt(&args, "resuming from step");
    assert!(rest.contains("training stopped at step"), "{rest}");
}

/// A listing read only in part (`plan | head`) ends quietly: the reader closing the pipe
/// is not an error (before, the binary panicked with "failed printing to stdout").
#[test]
fn a_plan_read_in_part_ends_quietly() {
    // 40 seeds: far more than a pipe's buffer, so the binary is still writing when the
    // reader goes away.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let mut child = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args(["--quiet", "plan", "--preset", "smoke", "--seeds", "40", "--out", &out])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = read_all(child.stderr.take().unwrap());
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("experiments pretrain --seed 0"), "{first}");
    let status = wait_until(&mut child, Instant::now() + CHILD_LIMIT, "plan");
    let err = String::from_utf8_lossy(&err.join().unwrap()).into_owned();
    assert!(status.success() && err.is_empty(), "{status}: {err}");
}

#[test]
fn a_kernel_that_cannot_be_honoured_is_an_error_naming_the_ones_this_cpu_runs() {
    use nerf::kernels::Kernel;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let plan = ["plan", "--preset", "smoke", "--out", &out];
    let runs: Vec<&str> = Kernel::ALL
        .into_iter()
        .filter(|k| k.supported())
        .map(Kernel::name)
        .collect();
    let out = exp_with(&plan, &[("CFP_KERNEL", "nosuch")]);
    fails_with(
        &out,
        &format!("CFP_KERNEL=nosuch: no such kernel; this CPU runs {}", runs.join(", ")),
    );
    for k in Kernel::ALL {
        let out = exp_with(&plan, &[("CFP_KERNEL", k.name())]);
        if k.supported() {
            assert!(
                out.status.success(),
                "{}: {}",
                k.name(),
                String::from_utf8_lossy(&out.stderr)
            );
        } else {
            fails_with(&out, &format!("CFP_KERNEL={}: this CPU lacks its features", k.name()));
        }
    }
}

#[test]
fn merge_names_the_planned_cells_that_did_not_finish() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let flags = [
        "--preset",
        "smoke",
        "--data",
        &lego(),
        "--only",
        "CFP",
        "--seeds",
        "2",
        "--out",
        &out,
    ];
    let plan = exp(&[&["plan"][..], &flags].concat());
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    fails_with(&exp(&[&["merge"][..], &flags].concat()), "2 of the 2 cells planned in");
    let err = String::from_utf8_lossy(&exp(&[&["merge"][..], &flags].concat()).stderr).into_owned();
    assert!(
        err.contains("CFP-both-iterative-90-50-s0, CFP-both-iterative-90-50-s1"),
        "{err}"
    );
}

/// `merge --only` (tables) and `--only-seeds` merge the finished part of a study whose other
/// planned cells are still to run, and check only their own cells; without them the plan's
/// unfinished cells are named.
#[test]
fn merge_only_merges_the_finished_tables_of_a_study_still_running() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let data = lego();
    let base = ["--preset", "smoke", "--data", &data, "--out", &out];
    let plan = exp(&[&["plan", "--only", "CFP,S", "--seeds", "2"][..], &base].concat());
    assert!(plan.status.success(), "{}", String::from_utf8_lossy(&plan.stderr));
    let run = exp(&[
        &["--threads", "1", "run-cell", "CFP-both-iterative-90-50-s0"][..],
        &base,
    ]
    .concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    fails_with(&exp(&[&["merge"][..], &base].concat()), "5 of the 6 cells planned in");
    fails_with(
        &exp(&[&["merge", "--only", "S"][..], &base].concat()),
        "4 of the 4 cells planned in",
    );
    fails_with(
        &exp(&[&["merge", "--only", "CFP"][..], &base].concat()),
        "1 of the 2 cells planned in",
    );
    fails_with(
        &exp(&[&["merge", "--only", "CFP", "--only-seeds", "1"][..], &base].concat()),
        "1 of the 1 cells planned in",
    );
    let only = exp(&[&["merge", "--only", "CFP", "--only-seeds", "0"][..], &base].concat());
    assert!(only.status.success(), "{}", String::from_utf8_lossy(&only.stderr));
    let tidy = std::fs::read_to_string(dir.path().join("tidy.csv")).unwrap();
    assert!(tidy.lines().count() > 1, "{tidy}");
    assert!(
        tidy.lines()
            .skip(1)
            .all(|l| l.starts_with("CFP-both-iterative-90-50-s0,")),
        "{tidy}"
    );
}

/// A merge given other flags than the replay's finds none of its cells: refused in one line,
/// and the last merge's tables are not overwritten with empty ones.
#[test]
fn merge_under_other_flags_than_the_replays_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let flags = ["--preset", "smoke", "--data", &lego(), "--only", "CFP", "--out", &out];
    let run = exp(&[&["--threads", "1", "replay"][..], &flags].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let tidy = dir.path().join("tidy.csv");
    let before = std::fs::read(&tidy).unwrap();
    fails_with(
        &exp(&[&["merge"][..], &flags, &["--retrain-steps", "40"]].concat()),
        "none of the 1 cell files",
    );
    assert_eq!(std::fs::read(&tidy).unwrap(), before);
    let again = exp(&[&["merge"][..], &flags].concat());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
}

/// `tidy.csv` without its last column (wall seconds), line by line.
fn tidy_without_wall(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("tidy.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string())
        .collect()
}

/// A replay killed as `kill -9` would (`CFP_KILL_AT`: the process aborts, no handler runs) at
/// exact points, one after another in the same folder: the pretraining's checkpoint half
/// written, right after a cell's second save, mid-way through a cell's third save (its
/// checkpoint written, its index not), a finished cell's file half written, and right after a
/// cell's file was written (its lock and save not yet removed). Each time the
/// same command goes on from what was saved, and the last run's `tidy.csv` equals an
/// uninterrupted run's in every column but the wall seconds. Not timed: each kill lands
/// where it is named.
#[cfg(unix)]
#[test]
fn a_replay_killed_at_any_save_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    let data = lego();
    let args = |out: &Path| -> Vec<String> {
        let out = out.to_string_lossy().into_owned();
        [
            "--threads",
            "1",
            "replay",
            "--preset",
            "smoke",
            "--data",
            &data,
            "--only",
            "A2",
            "--jobs",
            "1",
            "--out",
            &out,
        ]
        .map(String::from)
        .to_vec()
    };
    let run = |out: &Path, kill: Option<&str>| {
        let a = args(out);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        exp_with(&a, &kill.map(|k| ("CFP_KILL_AT", k)).into_iter().collect::<Vec<_>>())
    };
    let o = run(&whole, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut resumed = 0;
    for kill in [
        "checkpoint.safetensors:1:before",
        "progress.json:2:after",
        "progress.json:3:before",
        "A2-fine-one-shot-70-s0.json:1:before",
        // Its result written, then killed before its lock and save were removed.
        "A2-fine-one-shot-80-s0.json:1:after",
    ] {
        let o = run(&killed, Some(kill));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("CFP_KILL_AT: killed at write"),
            "{kill}: not killed: {err}"
        );
        resumed += err.matches("resumed at retraining step").count();
    }
    let o = run(&killed, None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    resumed += err.matches("resumed at retraining step").count();
    // The cell killed after its result was written is not run again, and what its holder
    // left (its lock, its save) is gone.
    assert!(
        err.contains("cell A2-fine-one-shot-80-s0 is finished; its stale lock"),
        "{err}"
    );
    let left: Vec<String> = std::fs::read_dir(killed.join("cells"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".lock") || n.ends_with(".partial"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    // The kills after and mid-way through a save each left a cell to resume from a save.
    assert!(resumed >= 2, "{resumed} resumptions");
    let (got, want) = (tidy_without_wall(&killed), tidy_without_wall(&whole));
    assert_eq!(
        got.len(),
        want.len(),
        "rows after the kills against an uninterrupted run"
    );
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g, w, "a row after the kills differs from the uninterrupted run's");
    }
    // A malformed kill point is refused, not ignored.
    let o = run(&killed, Some("progress.json:zero:before"));
    assert!(!o.status.success());
}

/// `--plan --resume` for the capacity sweep and the pilot: what the output folder holds
/// finished is left out of the submission (only the closing merge or report when all is done),
/// a damaged or removed result is planned again, and `--resume` without a scheduler's plan
/// is refused.
#[test]
fn capacity_and_pilot_plans_resume_with_what_is_left() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let scene = root.join("sphere_16").to_string_lossy().into_owned();
    assert!(exp(&["scene", "sphere", "--size", "16", "--out", &scene])
        .status
        .success());
    let out = root.join("cap").to_string_lossy().into_owned();
    let cap = [
        "capacity",
        "--scenes",
        &scene,
        "--preset",
        "smoke",
        "--steps",
        "20",
        "--eval-views",
        "1",
        "--grid",
        "2x8-8+8,2x16-8+8",
        "--out",
        &out,
    ];
    let plan = |base: &[&str]| {
        let mut a = base.to_vec();
        a.extend(["--plan", "--scheduler", "slurm", "--task-threads", "1", "--resume"]);
        exp(&a)
    };
    let cells_in = |o: &Output| {
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        text.lines().filter(|l| l.contains("--cell ")).count()
    };
    let o = plan(&cap);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("2 of 2 cells left"));
    let mut whole = vec!["--threads", "1"];
    whole.extend(cap);
    let o = exp(&whole);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = plan(&cap);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("0 of 2 cells left"),
        "{o:?}"
    );
    assert_eq!(cells_in(&o), 0, "{}", String::from_utf8_lossy(&o.stdout));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("--retime"),
        "the closing run is always planned"
    );
    let cells = Path::new(&out).join("cells");
    let one = std::fs::read_dir(&cells)
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| e.path().extension().is_some_and(|x| x == "json"))
        .unwrap()
        .path();
    std::fs::write(&one, b"{ damaged").unwrap();
    let o = plan(&cap);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("1 of 2 cells left"),
        "{o:?}"
    );
    fails_with(&exp(&[&cap[..], &["--resume"]].concat()), "--resume");

    let pout = root.join("pilot").to_string_lossy().into_owned();
    let data_root = root.to_string_lossy().into_owned();
    let pil = [
        "pilot",
        "--data-root",
        &data_root,
        "--candidate",
        "sphere_16:2x16:8+8:64:16",
        "--seeds",
        "0,1",
        "--out",
        &pout,
    ];
    let o = plan(&pil);
    assert!(String::from_utf8_lossy(&o.stderr).contains("2 of 2 runs left"), "{o:?}");
    let mut whole = vec!["--threads", "1"];
    whole.extend(pil);
    whole.extend(["--jobs", "1"]);
    let o = exp(&whole);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(Path::new(&pout).join("runs/sphere_16-2x16-8+8-r64-16-seed1/result.json")).unwrap();
    let o = plan(&pil);
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 of 2 runs left"), "{o:?}");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("--seeds 1 --jobs 1") && !text.contains("--seeds 0 --jobs 1"),
        "{text}"
    );
    fails_with(&exp(&[&pil[..], &["--resume"]].concat()), "--resume");
}

/// A plan of the opt-in tables (R, M) writes `run-cell` commands that run: `run-cell` finds
/// every cell a plan can name, whatever `--only` the plan had.
#[test]
fn run_cell_runs_the_opt_in_tables_cells_a_plan_names() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let lego = lego();
    let o = exp(&[
        "plan", "--preset", "smoke", "--data", &lego, "--out", &out, "--only", "R,M",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let ids: Vec<&str> = text
        .lines()
        .filter_map(|l| l.split("run-cell ").nth(1))
        .filter_map(|rest| rest.split_whitespace().next())
        .collect();
    assert_eq!(ids.len(), 2 * 2 * 6, "{text}");
    for id in [ids[0], ids[ids.len() - 1]] {
        assert!(id.starts_with('R') || id.starts_with('M'), "{id}");
        let o = exp(&[
            "--threads",
            "1",
            "run-cell",
            id,
            "--preset",
            "smoke",
            "--data",
            &lego,
            "--out",
            &out,
        ]);
        assert!(
            o.status.success(),
            "run-cell {id}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(dir.path().join(format!("cells/{id}.json")).is_file(), "{id}");
    }
}
