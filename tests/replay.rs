//! The replay at the smoke preset: end to end with snapshotted tables, resume, and merge of
//! separately run cells.

mod common;

use experiments::replay::preset::ReplayConfig;
use experiments::replay::record::{Method, Network, Row, Table};
use experiments::replay::runner::{load_cells, load_scenes, run_cells, Layout};
use experiments::replay::study::replay_cells;
use experiments::runtime::stop::Stop;
use nerf::Preset;

/// A study folder in a fresh temporary directory, removed when dropped.
struct TempLayout {
    layout: Layout,
    _dir: tempfile::TempDir,
}

impl std::ops::Deref for TempLayout {
    type Target = Layout;
    fn deref(&self) -> &Layout {
        &self.layout
    }
}

fn temp_layout() -> TempLayout {
    let dir = tempfile::tempdir().unwrap();
    TempLayout {
        layout: Layout {
            root: dir.path().to_path_buf(),
        },
        _dir: dir,
    }
}

fn rows_without_time(layout: &Layout, cfg: &ReplayConfig) -> Vec<Row> {
    let mut rows: Vec<Row> = load_cells(layout, cfg)
        .unwrap()
        .into_iter()
        .flat_map(|c| c.rows)
        .collect();
    rows.iter_mut().for_each(|r| r.wall_s = 0.0);
    rows
}

/// The sparsity measured on every row of the single-network tables: one-shot cells at their
/// target from the first checkpoint, iterative ones rising to it by the last, the other
/// network untouched. Pruning that prunes nothing, or masks not held through retraining,
/// fail here whatever the PSNRs.
fn check_sparsity_on_every_row(rows: &[Row]) {
    let one = |r: &Row| {
        if r.network == Network::Coarse {
            (r.sparsity_coarse, r.sparsity_fine, r.target_coarse)
        } else {
            (r.sparsity_fine, r.sparsity_coarse, r.target_fine)
        }
    };
    let mut last: std::collections::BTreeMap<&str, (usize, f64)> = Default::default();
    for r in rows.iter().filter(|r| r.table.is_single()) {
        let (pruned, other, target) = one(r);
        assert_eq!(other, 0.0, "the other network was pruned: {r:?}");
        if r.method == Method::OneShot {
            assert!((pruned - target).abs() < 1e-3, "one-shot off target: {r:?}");
        } else {
            assert!(pruned <= target + 1e-3, "iterative past its target: {r:?}");
            let prev = last.insert(&r.cell, (r.step, pruned));
            if let Some((step, s)) = prev {
                assert!(r.step > step && pruned >= s - 1e-9, "iterative sparsity fell: {r:?}");
            }
        }
    }
    for r in rows
        .iter()
        .filter(|r| r.method == Method::Iterative && r.paper_step == 30_000 && r.table.is_single())
    {
        assert!(
            (one(r).0 - one(r).2).abs() < 1e-3,
            "iterative short of its target at the end: {r:?}"
        );
    }
    assert!(rows.iter().filter(|r| r.table.is_single()).count() >= 4 * 6 * 5);
}

/// What the smoke scene learns well enough to show (dense about 10 dB above white): the
/// fine network's PSNR falls with sparsity under both methods, and pruning costs the fine
/// network more than the coarse one at step 0 at every sparsity. Margins are wide (0.2 dB
/// and more) so CPUs that round differently agree.
fn check_the_papers_orderings(rows: &[Row]) {
    let at = |table: Table, pct: u32, paper_step: usize| -> f64 {
        let r = rows
            .iter()
            .find(|r| {
                r.table == table
                    && r.paper_step == paper_step
                    && ((r.target_coarse.max(r.target_fine)) * 100.0).round() as u32 == pct
            })
            .unwrap_or_else(|| panic!("no row {table} {pct}% at {paper_step}"));
        r.psnr_test
    };
    let dense = rows
        .iter()
        .filter(|r| r.table == Table::Dense)
        .map(|r| r.psnr_test)
        .fold(f64::NAN, f64::max);
    assert!(
        dense > 9.5 + 8.0,
        "the smoke dense model is {dense:.2} dB, not well above white (9.5)"
    );
    let pcts = [50, 60, 70, 80, 90, 95];
    for (table, end) in [(Table::A2, 20_000), (Table::A4, 30_000)] {
        for w in pcts.windows(2) {
            let (a, b) = (at(table, w[0], end), at(table, w[1], end));
            assert!(
                a > b + 0.2,
                "{table}: fine {}% {a:.2} dB not above {}% {b:.2} dB",
                w[0],
                w[1]
            );
        }
    }
    for p in pcts {
        let (coarse, fine) = (at(Table::A1, p, 0), at(Table::A2, p, 0));
        assert!(
            coarse > fine + 0.2,
            "{p}% at step 0: coarse {coarse:.2} dB, fine {fine:.2} dB"
        );
    }
}

#[test]
fn smoke_replay_end_to_end() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    let layout = temp_layout();
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let cells = replay_cells(&cfg, &[0], None).unwrap();
    // dense control + 4 tables x 6 sparsities + CFP + 2 structured cells.
    assert_eq!(cells.len(), 28);
    run_cells(&cfg, &layout, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    experiments::analysis::merge::merge(&cfg, &layout, &common::lego()).unwrap();
    // The checks that name what broke come first, the snapshots (which catch any change) last.
    let rows = rows_without_time(&layout, &cfg);
    check_sparsity_on_every_row(&rows);
    check_the_papers_orderings(&rows);
    let read = |f: &str| std::fs::read_to_string(layout.root.join(f)).unwrap();
    // Off the recorded arithmetic: the coarse tables moved by up to 0.10 dB and the fine
    // ones (and Table 1, which holds fine cells) by up to 1.03 dB between the avx2 and the
    // portable kernel (one thread, `replay --preset smoke`, 2026-12-22); twice that, rounded.
    for (t, tol) in [
        ("table1", 2.0),
        ("tableA1", 0.3),
        ("tableA2", 2.0),
        ("tableA3", 0.3),
        ("tableA4", 2.0),
    ] {
        common::golden_psnr(&format!("smoke_{t}"), &read(&format!("{t}.csv")), tol);
    }
    let cfp = rows
        .iter()
        .filter(|r| r.table == Table::Cfp)
        .max_by_key(|r| r.step)
        .unwrap();
    assert!((cfp.sparsity_coarse - 0.9).abs() < 1e-3 && (cfp.sparsity_fine - 0.5).abs() < 1e-3);
    // Removing a fraction s of the neurons removes between s (layers reading the unpruned
    // encodings) and 1 - (1 - s)^2 (hidden-to-hidden layers) of the weights.
    for r in rows.iter().filter(|r| r.table == Table::Structured) {
        let s = r.target_coarse;
        assert!(r.removed_frac > s && r.removed_frac < 1.0 - (1.0 - s).powi(2), "{r:?}");
    }
    // 90% of one network and 50% of the other remove 70% of all weights, not 90%.
    assert!((cfp.removed_frac - 0.7).abs() < 0.01, "removed {}", cfp.removed_frac);
    let report = read("report.md");
    assert!(report.contains("## Table S") && report.contains("| S-both-one-shot-50-50-s0 | 50% |"));
    // The report opens with the verdicts: one row per claim, the coarse-network controls run
    // on the cached pretrained model (and kept beside it), the collapse floor stated.
    let glance = report.find("## Verdicts at a glance").expect("verdicts first");
    assert!(glance < report.find("## Table 1").unwrap());
    for id in [
        "a", "b-coarse", "b-fine", "b-low", "c", "d", "knee", "recovery", "converge", "e",
    ] {
        assert!(
            report.contains(&format!("| **{id}** |")),
            "claim {id} missing from the table"
        );
    }
    assert!(report.contains("| seed | views | model | even samples | untrained coarse | all-white |"));
    assert!(report.contains("has collapsed"));
    let controls: Vec<_> = common::files_under(&layout.root.join("pretrain"))
        .into_iter()
        .filter(|p| p.ends_with("controls.json"))
        .collect();
    assert_eq!(controls.len(), 1, "one seed's controls cached");
    // Figs. 7-9 as labelled images: Fig. 7 has four rows (coarse and fine, 60% and 95%) of
    // three checkpoints and the ground truth, each tile enlarged to at least 192 px.
    let fig7 = image::open(layout.root.join("figures/fig7.png")).unwrap();
    assert!(
        fig7.width() >= 4 * 192 && fig7.height() >= 4 * 192,
        "{:?}",
        (fig7.width(), fig7.height())
    );
    for f in ["fig8", "fig9"] {
        image::open(layout.root.join(format!("figures/{f}.png"))).unwrap();
    }
    for f in [
        "tidy.csv",
        "summary.csv",
        "config.json",
        "manifest.json",
        "table1_final.csv",
        "table1_val_selected.csv",
    ] {
        assert!(layout.root.join(f).is_file(), "{f} missing");
    }

    // A cell that ended diverged enters no table: its file marked so, merge leaves its value
    // out of Table 1, keeps its rows in tidy.csv with their status, and the report counts it.
    let id = "A2-fine-one-shot-50-s0";
    let path = layout.cell_file(id);
    let mut cell: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    cell["status"] = "diverged".into();
    cell["message"] = "non-finite loss at step 3 (marked by the test)".into();
    std::fs::write(&path, serde_json::to_string(&cell).unwrap()).unwrap();
    experiments::analysis::merge::merge(&cfg, &layout, &common::lego()).unwrap();
    let t1 = read("table1.csv");
    let line = t1.lines().find(|l| l.starts_with("50,")).unwrap();
    let fine = line.split(',').nth(2).unwrap();
    assert!(fine.is_empty() || fine.eq_ignore_ascii_case("nan"), "{line}");
    let tidy = experiments::analysis::tables::read_tidy(&layout.root.join("tidy.csv")).unwrap();
    assert!(tidy
        .iter()
        .filter(|r| r.cell == id)
        .all(|r| r.status == experiments::replay::record::Status::Diverged));
    let report = read("report.md");
    assert!(report.contains("**Failed cells**: 1"), "{report}");
    assert!(report.contains(&format!("- `{id}`: Diverged: non-finite loss at step 3")));
}

#[test]
fn random_pruning_cells_mirror_the_magnitude_ones_and_lose_to_them() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    // Table R runs only when named.
    assert!(replay_cells(&cfg, &[0], None)
        .unwrap()
        .iter()
        .all(|c| c.table != Table::Random));
    let only = vec!["A2".to_string(), "R".to_string()];
    let cells = replay_cells(&cfg, &[0], Some(&only)).unwrap();
    assert_eq!(cells.len(), 6 + 2 * 6);
    let layout = temp_layout();
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    run_cells(&cfg, &layout, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    experiments::analysis::merge::merge(&cfg, &layout, &common::lego()).unwrap();
    let rows = rows_without_time(&layout, &cfg);
    // The same counts as magnitude: each R cell's network at its target on every row, the
    // other network untouched.
    for r in rows.iter().filter(|r| r.table == Table::Random) {
        let (pruned, other, target) = match r.network {
            Network::Coarse => (r.sparsity_coarse, r.sparsity_fine, r.target_coarse),
            _ => (r.sparsity_fine, r.sparsity_coarse, r.target_fine),
        };
        assert!((pruned - target).abs() < 1e-3 && other == 0.0, "{r:?}");
    }
    // Paired with A2 only (A1 not run): one line per fine sparsity. Chance costs the fine
    // network far more than magnitude right after pruning at 50% (about 7 dB at smoke); a
    // random criterion that fell back to magnitude would show no gap.
    let table = std::fs::read_to_string(layout.root.join("tableR.csv")).unwrap();
    let lines: Vec<&str> = table.lines().skip(1).collect();
    assert_eq!(lines.len(), 6, "{table}");
    assert!(lines.iter().all(|l| l.starts_with("fine,")), "{table}");
    let fields: Vec<f64> = lines[0].split(',').skip(3).map(|x| x.parse().unwrap()).collect();
    let (magnitude_step0, random_step0) = (fields[0], fields[1]);
    assert!(magnitude_step0 > random_step0 + 2.0, "{table}");
    let report = std::fs::read_to_string(layout.root.join("report.md")).unwrap();
    assert!(report.contains("## Table R (beyond the paper)"), "{report}");
}

/// Table G's cells prune each network to its target as a whole (one threshold over its
/// layers), retrained as their A1/A2 twins, and are paired with them in `tableG.csv` and the
/// report; their choice is not the per-layer one (the step-0 scores differ).
#[test]
fn global_pruning_cells_reach_their_target_and_differ_from_per_layer() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    assert!(replay_cells(&cfg, &[0], None)
        .unwrap()
        .iter()
        .all(|c| c.table != Table::Global));
    let only = vec!["A2".to_string(), "G".to_string()];
    let cells: Vec<_> = replay_cells(&cfg, &[0], Some(&only))
        .unwrap()
        .into_iter()
        .filter(|c| c.network == Network::Fine && (c.fine - 0.7).abs() < 1e-9)
        .collect();
    assert_eq!(
        cells.iter().map(|c| c.table).collect::<Vec<_>>(),
        [Table::A2, Table::Global]
    );
    let layout = temp_layout();
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    run_cells(&cfg, &layout, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    experiments::analysis::merge::merge(&cfg, &layout, &common::lego()).unwrap();
    let rows = rows_without_time(&layout, &cfg);
    for r in rows.iter().filter(|r| r.table == Table::Global) {
        assert!(
            (r.sparsity_fine - 0.7).abs() < 1e-3 && r.sparsity_coarse == 0.0,
            "{r:?}"
        );
    }
    let table = std::fs::read_to_string(layout.root.join("tableG.csv")).unwrap();
    let lines: Vec<&str> = table.lines().skip(1).collect();
    assert_eq!(lines.len(), 1, "{table}");
    let fields: Vec<f64> = lines[0].split(',').skip(3).map(|x| x.parse().unwrap()).collect();
    assert!(
        (fields[0] - fields[1]).abs() > 0.01,
        "global scored as per-layer at step 0: {table}"
    );
    let report = std::fs::read_to_string(layout.root.join("report.md")).unwrap();
    assert!(
        report.contains("## Table G (beyond the paper): global magnitude pruning"),
        "{report}"
    );
}

/// Table M's cells prune by movement scores accumulated through retraining: stopped mid-cell
/// and resumed, they carry their scores through the save and end with an uninterrupted run's
/// rows; and their choice is not magnitude's (the twin A4 cell scores otherwise once pruned).
#[test]
fn movement_cells_resume_with_their_scores_and_are_not_magnitude() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let only = vec!["A4".to_string(), "M".to_string()];
    let cells: Vec<_> = replay_cells(&cfg, &[0], Some(&only))
        .unwrap()
        .into_iter()
        .filter(|c| c.network == Network::Fine && (c.fine - 0.5).abs() < 1e-9)
        .collect();
    assert_eq!(
        cells.iter().map(|c| c.table).collect::<Vec<_>>(),
        [Table::A4, Table::Movement]
    );
    let whole = temp_layout();
    run_cells(&cfg, &whole, &scenes, &cells, false, 1, &Stop::default()).unwrap();
    let stopped = temp_layout();
    experiments::replay::runner::pretrain(&cfg, &stopped, &scenes, 0, false, &Stop::default()).unwrap();
    // One lane: the A4 cell runs first, the movement cell is stopped between its pruning rounds.
    let e = run_cells(&cfg, &stopped, &scenes, &cells, false, 1, &Stop::after(140)).unwrap_err();
    assert!(e.is::<experiments::runtime::stop::Stopped>(), "{e:#}");
    let saved = stopped.partial_dir(&cells[1].id);
    assert!(
        experiments::replay::partial::exists(&saved),
        "the movement cell saved no progress"
    );
    assert!(
        std::fs::read_dir(&saved)
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().starts_with("movement-")),
        "its save holds no movement scores"
    );
    let progress: serde_json::Value =
        serde_json::from_slice(&std::fs::read(saved.join("progress.json")).unwrap()).unwrap();
    let step = progress["progress"]["step"].as_u64().unwrap() as usize;
    let (first, last) = (cfg.scaled(1_000), cfg.scaled(10_000));
    assert!(
        first < step && step < last,
        "stopped at step {step}, not between rounds {first} and {last}"
    );
    run_cells(&cfg, &stopped, &scenes, &cells, false, 1, &Stop::default()).unwrap();
    let rows = rows_without_time(&whole, &cfg);
    assert_eq!(rows_without_time(&stopped, &cfg), rows);
    let at = |t: Table, paper_step: usize| {
        rows.iter()
            .find(|r| r.table == t && r.paper_step == paper_step)
            .map(|r| (r.sparsity_fine, r.psnr_test))
            .unwrap()
    };
    let (m, a) = (at(Table::Movement, 10_000), at(Table::A4, 10_000));
    assert!((m.0 - 0.5).abs() < 1e-3 && (a.0 - 0.5).abs() < 1e-3, "{m:?} {a:?}");
    assert!(
        (m.1 - a.1).abs() > 0.05,
        "movement chose what magnitude chose: {m:?} {a:?}"
    );
}

#[test]
fn resumed_and_separately_run_cells_equal_one_run() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let only = vec!["A2".to_string(), "CFP".to_string()];
    let cells = replay_cells(&cfg, &[0], Some(&only)).unwrap();
    assert_eq!(cells.len(), 7);

    let whole = temp_layout();
    run_cells(&cfg, &whole, &scenes, &cells, false, 2, &Stop::default()).unwrap();

    // Interrupted after three cells (a fourth left half-written), then rerun.
    let resumed = temp_layout();
    run_cells(&cfg, &resumed, &scenes, &cells[..3], false, 2, &Stop::default()).unwrap();
    std::fs::write(resumed.cells().join(format!("{}.json.tmp", cells[3].id)), b"{ half").unwrap();
    let before = std::fs::metadata(resumed.cell_file(&cells[0].id))
        .unwrap()
        .modified()
        .unwrap();
    run_cells(&cfg, &resumed, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let after = std::fs::metadata(resumed.cell_file(&cells[0].id))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after, "a finished cell was redone");
    assert_eq!(rows_without_time(&resumed, &cfg), rows_without_time(&whole, &cfg));

    // Stopped mid-cell (as by SIGTERM): the running cells save and the run says Stopped; the
    // rerun resumes them from their saves, to the same rows.
    let stopped = temp_layout();
    experiments::replay::runner::pretrain(&cfg, &stopped, &scenes, 0, false, &Stop::default()).unwrap();
    let e = run_cells(&cfg, &stopped, &scenes, &cells, false, 2, &Stop::after(40)).unwrap_err();
    assert!(e.is::<experiments::runtime::stop::Stopped>(), "{e:#}");
    let saved: Vec<_> = cells
        .iter()
        .filter(|c| experiments::replay::partial::exists(&stopped.partial_dir(&c.id)))
        .collect();
    assert!(!saved.is_empty(), "no cell saved its progress on the stop");
    assert!(saved.iter().all(|c| !stopped.cell_file(&c.id).exists()));
    run_cells(&cfg, &stopped, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    assert_eq!(rows_without_time(&stopped, &cfg), rows_without_time(&whole, &cfg));
    for c in &cells {
        assert!(!stopped.partial_dir(&c.id).exists() && !stopped.lock_file(&c.id).exists());
    }

    // A cell whose lock a live process holds is not run here, and is not a failure: it is
    // left to its holder, named, and the run does not count itself finished.
    let locked = temp_layout();
    let guard = experiments::runtime::lock::acquire(&locked.lock_file(&cells[0].id), "a test").unwrap();
    let e = run_cells(&cfg, &locked, &scenes, &cells[..1], false, 2, &Stop::default()).unwrap_err();
    assert!(e.is::<experiments::replay::runner::LeftToOthers>(), "{e:#}");
    let text = format!("{e:#}");
    assert!(
        text.contains("1 cell(s) left to the process(es) running them") && text.contains(&cells[0].id),
        "{text}"
    );
    assert!(!text.contains("failed"), "{text}");
    assert!(!locked.cell_file(&cells[0].id).exists());
    drop(guard);
    // A held cell its holder finishes before this run ends is done: the run ends well (and
    // its caller merges). The "holder" here finishes the first cell (its file copied from
    // the whole run) once this run has moved on to the second. The folder is the one above,
    // pretrained and with neither cell finished.
    let guard = experiments::runtime::lock::acquire(&locked.lock_file(&cells[0].id), "a test").unwrap();
    std::thread::scope(|s| {
        let run = s.spawn(|| run_cells(&cfg, &locked, &scenes, &cells[..2], false, 1, &Stop::default()));
        let started = std::time::Instant::now();
        while !locked.lock_file(&cells[1].id).exists() {
            assert!(started.elapsed().as_secs() < 600, "the second cell never started");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        std::fs::copy(whole.cell_file(&cells[0].id), locked.cell_file(&cells[0].id)).unwrap();
        drop(guard);
        run.join().unwrap().unwrap();
    });
    assert!(locked.cell_file(&cells[1].id).exists());

    // Each cell run on its own (as `run-cell` from a job array), then merged.
    let sep = temp_layout();
    for c in cells.iter().rev() {
        run_cells(&cfg, &sep, &scenes, std::slice::from_ref(c), false, 2, &Stop::default()).unwrap();
    }
    assert_eq!(rows_without_time(&sep, &cfg), rows_without_time(&whole, &cfg));
    experiments::analysis::merge::merge(&cfg, &sep, &common::lego()).unwrap();
    experiments::analysis::merge::merge(&cfg, &whole, &common::lego()).unwrap();
    for f in ["tableA2.csv", "table1.csv", "summary.csv"] {
        let a = std::fs::read_to_string(sep.root.join(f)).unwrap();
        let b = std::fs::read_to_string(whole.root.join(f)).unwrap();
        assert_eq!(a, b, "{f} differs");
    }
}

#[test]
fn an_erring_cell_is_reported_not_saved_and_the_others_finish() {
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let layout = temp_layout();
    use experiments::replay::record::{Method, Network};
    use experiments::replay::study::cell;
    // A sparsity of 1.5 makes pruning fail: a bug of the caller, not a property of the model.
    let bad = cell(Table::A2, Network::Fine, Method::OneShot, 0.0, 1.5, 0);
    let good = cell(Table::A2, Network::Fine, Method::OneShot, 0.0, 0.5, 0);
    let err = run_cells(
        &cfg,
        &layout,
        &scenes,
        &[bad.clone(), good.clone()],
        false,
        2,
        &Stop::default(),
    )
    .unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("not saved") && msg.contains(&bad.id) && msg.contains("pruning"),
        "{msg}"
    );
    assert!(!layout.cell_file(&bad.id).exists(), "an error was saved as a result");
    assert!(layout.cell_file(&good.id).is_file(), "the other cell did not finish");
    // A rerun retries the erring cell (and fails again), and leaves the finished one alone.
    let err = run_cells(&cfg, &layout, &scenes, &[bad.clone(), good], false, 2, &Stop::default()).unwrap_err();
    assert!(format!("{err:#}").contains(&bad.id));
    assert!(!layout.cell_file(&bad.id).exists());
}

#[test]
fn cells_retrained_until_converged_keep_the_papers_checkpoints_and_stop_by_the_rule() {
    use experiments::replay::cell::{still_rising, within_paper, CHECKPOINT_EVERY};
    use experiments::replay::preset::UntilConverged;
    let plain = ReplayConfig::for_preset(Preset::Smoke);
    let mut cfg = plain.clone();
    let until = UntilConverged::new(2.0, 0.0).unwrap();
    cfg.until_converged = Some(until);
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let only = vec!["A1".to_string(), "A3".to_string()];
    let cells: Vec<_> = replay_cells(&cfg, &[0], Some(&only)).unwrap();
    // The sparsest one-shot and iterative coarse cells: the likeliest to go on rising.
    let cells = vec![cells[5].clone(), cells[11].clone()];
    let (la, lb) = (temp_layout(), temp_layout());
    run_cells(&plain, &la, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    run_cells(&cfg, &lb, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let (short, long) = (rows_without_time(&la, &plain), rows_without_time(&lb, &cfg));
    // Up to the paper's length the two runs are the same cells.
    let within: Vec<Row> = long.iter().filter(|r| within_paper(r)).cloned().collect();
    assert_eq!(within, short);
    let mut extended = 0;
    for c in &cells {
        let rows: Vec<Row> = long.iter().filter(|r| r.cell == c.id).cloned().collect();
        let end = rows.iter().filter(|r| within_paper(r)).count();
        // Every checkpoint past the paper's came after one at which the cell was still rising.
        for k in end..rows.len() {
            assert!(
                still_rising(&rows[..k], until.rule()),
                "{} went on at {}",
                c.id,
                rows[k].paper_step
            );
            assert_eq!(rows[k].paper_step, rows[k - 1].paper_step + CHECKPOINT_EVERY);
            extended += 1;
        }
        // It stopped converged or at its cap (twice the paper's length).
        let last = rows.last().unwrap();
        let cap = 2 * rows[end - 1].paper_step;
        assert!(last.paper_step <= cap);
        assert!(
            !still_rising(&rows, until.rule()) || last.paper_step + CHECKPOINT_EVERY > cap,
            "{}",
            c.id
        );
    }
    eprintln!("{extended} checkpoints past the paper's length");
    experiments::analysis::merge::merge(&cfg, &lb, &common::lego()).unwrap();
    let conv = std::fs::read_to_string(lb.root.join("converged.csv")).unwrap();
    assert_eq!(conv.lines().count(), 1 + cells.len(), "{conv}");
    let report = std::fs::read_to_string(lb.root.join("report.md")).unwrap();
    assert!(report.contains("## Retrained until converged"), "{report}");
    // The paper's tables keep the paper's checkpoints only.
    experiments::analysis::merge::merge(&plain, &la, &common::lego()).unwrap();
    for t in ["tableA1.csv", "tableA3.csv"] {
        let (x, y) = (
            std::fs::read_to_string(la.root.join(t)).unwrap(),
            std::fs::read_to_string(lb.root.join(t)).unwrap(),
        );
        assert_eq!(x, y, "{t}");
    }
}

/// Every cell of `before` (rows as stored) kept its rows, wall times included, in `layout`:
/// continued, not redone.
fn assert_kept(before: &[Vec<Row>], layout: &Layout, ids: &[String], what: &str) {
    for (b, a) in before.iter().zip(stored_rows(layout, ids)) {
        assert_eq!(b[..], a[..b.len()], "{what}");
    }
}

/// The cell files' rows of `layout` as they are on disk (every row, wall times kept).
fn stored_rows(layout: &Layout, ids: &[String]) -> Vec<Vec<Row>> {
    ids.iter()
        .map(|id| {
            let text = std::fs::read_to_string(layout.cell_file(id)).unwrap();
            serde_json::from_str::<experiments::replay::record::CellResult>(&text)
                .unwrap()
                .rows
        })
        .collect()
}

#[test]
fn a_longer_cap_continues_finished_cells_and_a_shorter_one_reads_them_cut_short() {
    use experiments::replay::preset::UntilConverged;
    // Retrained briefly, the sparsest fine cells go on rising past the paper's length.
    let plain = ReplayConfig::for_preset(Preset::Smoke).with_retrain_steps(20).unwrap();
    let at = |cap: f64| {
        let mut c = plain.clone();
        c.until_converged = Some(UntilConverged::new(cap, 0.0).unwrap());
        c
    };
    let (short_cap, long_cap) = (at(1.25), at(2.0));
    let scenes = load_scenes(&common::lego(), &plain).unwrap();
    let only = vec!["A2".to_string(), "A4".to_string()];
    let all = replay_cells(&plain, &[0], Some(&only)).unwrap();
    let cells = vec![all[5].clone(), all[11].clone()];
    let ids: Vec<String> = cells.iter().map(|c| c.id.clone()).collect();
    // Straight to twice the paper's length (`three`), and to 1.25 times (`two`).
    let direct = temp_layout();
    run_cells(&long_cap, &direct, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let long = rows_without_time(&direct, &long_cap);
    let shorter = temp_layout();
    run_cells(&short_cap, &shorter, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let short = rows_without_time(&shorter, &short_cap);
    let steps = |rows: &[Row]| rows.iter().map(|r| r.paper_step).collect::<Vec<_>>();
    eprintln!("direct: {:?}; short: {:?}", steps(&long), steps(&short));
    assert!(
        long.len() > short.len(),
        "nothing went on past 1.25 times the length: the test shows nothing"
    );
    // The long cells read under the shorter cap are the short run's, row for row.
    assert_eq!(rows_without_time(&direct, &short_cap), short);
    assert_eq!(rows_without_time(&direct, &plain), rows_without_time(&shorter, &plain));

    // The paper's length, then 1.25 times, then twice: continued, not redone (the first
    // rows keep their wall times), to the direct run's rows.
    let staged = temp_layout();
    run_cells(&plain, &staged, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let first = stored_rows(&staged, &ids);
    run_cells(&short_cap, &staged, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    assert_eq!(rows_without_time(&staged, &short_cap), short);
    run_cells(&long_cap, &staged, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    assert_eq!(rows_without_time(&staged, &long_cap), long);
    assert_kept(&first, &staged, &ids, "a finished cell was redone");

    // A cell finished before masks were kept, under a hash with its stop setting in: its
    // masks come back from the model's zeros, and it goes on to the same rows.
    let legacy = temp_layout();
    run_cells(&short_cap, &legacy, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let mut old = plain.clone();
    old.until_converged = Some(UntilConverged::new(1.5, UntilConverged::DEFAULT_NOISE_DB).unwrap());
    let old_hash = experiments::runtime::hash::fnv(&serde_json::to_string(&old).unwrap());
    for id in &ids {
        for m in experiments::replay::extend::MASK_FILES {
            std::fs::remove_file(legacy.renders(id).join(m)).unwrap();
        }
        let p = legacy.cell_file(id);
        let mut r: experiments::replay::record::CellResult =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        r.config_hash.clone_from(&old_hash);
        std::fs::write(&p, serde_json::to_string(&r).unwrap()).unwrap();
    }
    let first = stored_rows(&legacy, &ids);
    run_cells(&long_cap, &legacy, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    assert_eq!(rows_without_time(&legacy, &long_cap), long);
    assert_kept(&first, &legacy, &ids, "a legacy cell was redone");

    // Damaged masks beside a finished cell are not trusted: it starts again (its first row
    // is timed anew), with no error, to the same rows.
    let damaged = temp_layout();
    run_cells(&short_cap, &damaged, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    let first = stored_rows(&damaged, &ids);
    std::fs::write(
        damaged
            .renders(&ids[1])
            .join(experiments::replay::extend::MASK_FILES[1]),
        b"not masks",
    )
    .unwrap();
    run_cells(&long_cap, &damaged, &scenes, &cells, false, 2, &Stop::default()).unwrap();
    assert_eq!(rows_without_time(&damaged, &long_cap), long);
    let after = stored_rows(&damaged, &ids);
    assert_eq!(first[0][..], after[0][..first[0].len()]);
    assert_ne!(
        first[1][0].wall_s, after[1][0].wall_s,
        "a cell with damaged masks was continued"
    );
}

#[test]
fn a_damaged_pretrained_cache_is_set_aside_and_redone() {
    use experiments::replay::runner::pretrain;
    let cfg = ReplayConfig::for_preset(Preset::Smoke);
    let layout = temp_layout();
    let scenes = load_scenes(&common::lego(), &cfg).unwrap();
    let first = pretrain(&cfg, &layout, &scenes, 0, false, &Stop::default()).unwrap();
    let pdir = layout.pretrain_dir(&cfg, 0);
    let (ck, summary) = (pdir.join("checkpoint.safetensors"), pdir.join("summary.json"));
    // A summary lost after the checkpoint was written: evaluated again, nothing retrained.
    std::fs::remove_file(&summary).unwrap();
    assert_eq!(
        pretrain(&cfg, &layout, &scenes, 0, false, &Stop::default()).unwrap(),
        first
    );
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["trained_steps_this_run"], 0, "{s}");
    // A truncated checkpoint is set aside and the model trained again, to the same weights.
    let bytes = std::fs::read(&ck).unwrap();
    std::fs::write(&ck, &bytes[..bytes.len() - 100]).unwrap();
    assert_eq!(
        pretrain(&cfg, &layout, &scenes, 0, false, &Stop::default()).unwrap(),
        first
    );
    assert!(experiments::runtime::damaged::set_aside_path(&ck).is_file());
}
