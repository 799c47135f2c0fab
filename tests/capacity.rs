//! The capacity sweep at the smoke preset on generated scenes: a snapshot of its table, the
//! choice it makes, and resume.

mod common;

use experiments::capacity::{Job, Kind, Outcome, Pruned, Size, Sweep, SweepScene};
use experiments::replay::record::Method;
use experiments::runtime::stop::{Stop, Stopped};

/// The smoke preset trained for `steps`.
fn smoke(steps: usize) -> nerf::Overrides {
    nerf::Overrides {
        steps: Some(steps),
        ..nerf::Overrides::default()
    }
}

fn size(depth: usize, width: usize) -> Size {
    Size {
        width,
        depth,
        n_coarse: 16,
        n_fine: 32,
    }
}

fn dense(depth: usize, width: usize) -> Job {
    Job::Dense(size(depth, width))
}

/// A sweep at the smoke preset for `steps` steps into `root`, scoring one view, no work budget.
fn smoke_sweep(steps: usize, root: &std::path::Path) -> Sweep {
    Sweep {
        preset: nerf::Preset::Smoke,
        base: smoke(steps),
        eval_views: 1,
        root: root.to_path_buf(),
        stop: Stop::default(),
        work_macs: None,
    }
}

/// A generated sphere scene of `px` pixels (loaded at the smoke preset's downscale) in `dir`.
fn sphere(dir: &std::path::Path, px: usize) -> [SweepScene; 1] {
    let dir = dir.join(format!("sphere_{px}"));
    experiments::commands::scene::generate("sphere", px, &dir).unwrap();
    [SweepScene::load(&dir, 2).unwrap()]
}

/// Trains `job`'s size `steps` steps and leaves that as the cell's partial checkpoint, with
/// 1000 s of training and `threads` recorded beside it; returns its two files.
fn leave_partial(
    sweep: &Sweep,
    scene: &SweepScene,
    (depth, width): (usize, usize),
    steps: usize,
    threads: usize,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let cfg = sweep.config(&size(depth, width)).unwrap();
    let mut t = nerf::Trainer::new(cfg, &scene.scenes.train).unwrap();
    for _ in 0..steps {
        t.step(&mut nerf::NoHook).unwrap();
    }
    let (ck, secs) = sweep.partial_files(&Sweep::cell_id(&scene.name, &dense(depth, width)));
    t.checkpoint().save(&ck).unwrap();
    let p = experiments::capacity::Partial {
        step: steps,
        train_s: 1000.0,
        threads,
    };
    std::fs::write(&secs, serde_json::to_string(&p).unwrap()).unwrap();
    (ck, secs)
}

/// Cell `b` of sweep `b_in` ended exactly where `a` of `a_in` did: the same PSNR to the bit
/// and the same model bytes.
fn assert_same_cell(
    a: &experiments::capacity::CapacityRow,
    a_in: &Sweep,
    b: &experiments::capacity::CapacityRow,
    b_in: &Sweep,
) {
    assert_eq!(
        b.psnr_test.to_bits(),
        a.psnr_test.to_bits(),
        "{} vs {}",
        b.psnr_test,
        a.psnr_test
    );
    let model = |s: &Sweep| std::fs::read(s.root.join("models").join(format!("{}.safetensors", a.cell))).unwrap();
    assert_eq!(model(a_in), model(b_in));
}

#[test]
fn smoke_capacity_sweep_snapshot_and_resume() {
    let data = tempfile::tempdir().unwrap();
    let scenes: Vec<SweepScene> = ["sphere", "checker"]
        .iter()
        .map(|n| {
            let dir = data.path().join(format!("{n}_32"));
            experiments::commands::scene::generate(n, 32, &dir).unwrap();
            // The smoke preset halves images: 16 x 16 pixels.
            SweepScene::load(&dir, 2).unwrap()
        })
        .collect();
    let out = tempfile::tempdir().unwrap();
    let sweep = Sweep {
        preset: nerf::Preset::Smoke,
        base: smoke(150),
        eval_views: 2,
        root: out.path().to_path_buf(),
        stop: Stop::default(),
        work_macs: None,
    };
    // Three dense sizes, and the widest pruned one-shot to 75% (a large-sparse model).
    let pruned = Job::Pruned(Pruned {
        from: size(4, 32),
        method: Method::OneShot,
        sparsity: 0.75,
    });
    let work = [dense(2, 16), dense(2, 32), dense(4, 32), pruned];
    let rows = sweep.run(&scenes, &work, 2, false).unwrap();
    assert_eq!(rows.len(), 8);
    let (dense_rows, pruned_rows): (Vec<_>, Vec<_>) = rows.iter().cloned().partition(|r| r.kind == Kind::Dense);
    for p in &pruned_rows {
        assert_eq!(p.from, format!("{}-4x32-16+32", p.scene));
        let from = dense_rows.iter().find(|d| d.cell == p.from).unwrap();
        assert_eq!(p.params, from.params);
        // 75% of every weight matrix is zero; biases are kept.
        let removed = 1.0 - p.nonzero_macs_per_image as f64 / p.macs_per_image as f64;
        assert!((removed - 0.75).abs() < 0.01, "{removed}");
    }
    let rows = dense_rows;
    // Multiply-adds: every weight once per sample, the coarse field at 16 samples and the fine
    // one at 16 + 32, on 16 x 16 pixels; both fields hold the same weights.
    for r in &rows {
        assert_eq!(r.macs_per_image % (256 * 64), 0, "{}", r.cell);
        // Training: 3x the forward's multiply-adds per ray, for every ray of every step.
        assert_eq!(
            r.train_macs,
            3 * (r.steps * r.rays_per_step) as u64 * (r.macs_per_image / 256),
            "{}",
            r.cell
        );
        let weights = r.macs_per_image / (256 * 64);
        assert!(
            weights < r.params as u64 / 2 && 2 * weights > r.params as u64 * 9 / 10,
            "{}",
            r.cell
        );
    }
    assert!(rows[0].params < rows[1].params && rows[1].params < rows[2].params);
    let all = sweep.rows(scenes.iter(), &work).unwrap();
    let (choices, reaches) = experiments::capacity::report::write_outputs(out.path(), &all, &[5.0, 99.0]).unwrap();
    for c in &choices {
        assert!(c.psnr_test >= c.best_psnr_test - c.tolerance_db - 1e-9, "{c:?}");
    }
    // 5 dB is below the all-white image: every scene's smallest model reaches it; 99 dB none.
    assert_eq!(reaches.len(), 4);
    for r in &reaches[..2] {
        assert_eq!(r.chosen.as_ref().map(|c| c.width), Some(16), "{r:?}");
    }
    assert!(reaches[2..].iter().all(|r| r.chosen.is_none()));
    // A target inside a scene's range: the choice is the cheapest model meeting it, while the
    // cheapest of all misses it (so neither "the smallest" nor "the best" passes this).
    let mut inside = 0;
    for scene in ["sphere_32", "checker_32"] {
        let mut dense: Vec<_> = all
            .iter()
            .filter(|r| r.scene == scene && r.kind == Kind::Dense && r.status.is_ok() && r.psnr_test.is_finite())
            .collect();
        dense.sort_by_key(|r| (r.macs_per_image, r.params));
        let best = dense.iter().map(|r| r.psnr_test).fold(f64::MIN, f64::max);
        if dense.len() < 2 || dense[0].psnr_test >= best - 0.1 {
            continue;
        }
        let target = (dense[0].psnr_test + best) / 2.0;
        let want = dense.iter().find(|r| r.psnr_test >= target).unwrap();
        let got = experiments::capacity::choice::reach(&all, target);
        let got = got.iter().find(|r| r.scene == scene).unwrap();
        assert_eq!(
            got.chosen.as_ref().map(|c| c.chosen.as_str()),
            Some(want.cell.as_str()),
            "{scene} at {target:.2} dB"
        );
        assert!(dense[0].psnr_test < target);
        inside += 1;
    }
    assert!(inside >= 1, "no scene's sweep spans a range to choose inside");
    let md = std::fs::read_to_string(out.path().join("capacity.md")).unwrap();
    assert!(
        md.contains("(at least 99.0 dB): no model of the sweep reached it"),
        "{md}"
    );
    assert!(md.contains("## Small dense against large sparse") && md.contains("sphere_32-4x32-16+32-one-shot-75"));
    for f in [
        "capacity.csv",
        "capacity_choice.csv",
        "capacity.md",
        "plots/capacity_sphere_32.svg",
        "plots/large_vs_small_checker_32.svg",
        "plots/large_vs_small_ms_checker_32.png",
    ] {
        assert!(out.path().join(f).is_file(), "{f} missing");
    }
    // Every model learns something of every scene: above the all-white image.
    for (r, s) in rows.iter().zip(scenes.iter().flat_map(|s| std::iter::repeat_n(s, 3))) {
        assert_eq!(r.status, Outcome::Ok);
        assert!(
            r.psnr_test > s.scenes.test.white_psnr() as f64,
            "{} {:.2} dB",
            r.cell,
            r.psnr_test
        );
    }
    let table: Vec<String> = std::iter::once("cell,params,macs_per_image,psnr_test".to_string())
        .chain(
            rows.iter()
                .map(|r| format!("{},{},{},{:.2}", r.cell, r.params, r.macs_per_image, r.psnr_test)),
        )
        .collect();
    // Parameters and multiply-adds are integers: any change is off by 1 or more. The PSNRs'
    // spread across kernels is not measured here; 0.5 dB is what the rounding allowed before.
    common::golden_psnr("smoke_capacity", &table.join("\n"), 0.5);

    // A rerun finds every cell finished and redoes none.
    let before = std::fs::metadata(out.path().join("cells/sphere_32-2x16-16+32.json"))
        .unwrap()
        .modified()
        .unwrap();
    let again: Vec<_> = sweep
        .run(&scenes, &work, 2, false)
        .unwrap()
        .into_iter()
        .filter(|r| r.kind == Kind::Dense)
        .collect();
    let after = std::fs::metadata(out.path().join("cells/sphere_32-2x16-16+32.json"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after);
    assert_eq!(again, rows);

    // --retime renders every kept model (the pruned one's too) again on this pool's
    // threads, scores it the same, and leaves the cell finished.
    for s in &scenes {
        for job in &work {
            let r = sweep.retime(s, job).unwrap().expect("finished, with its model kept");
            let was = sweep.rows(std::iter::once(s), &[*job]).unwrap();
            assert_eq!(r.render_threads, rayon::current_num_threads());
            assert_eq!(was[0].psnr_test, r.psnr_test, "{}", r.cell);
            // A time was measured (whatever its value): a failed render leaves NaN.
            assert!(r.render_ms.is_finite() && r.render_ms >= 0.0, "{}", r.render_ms);
        }
    }
    assert!(sweep.finished(&scenes[0], &pruned).unwrap().is_some());
}

/// A dense cell interrupted after its partial checkpoint resumes from it and ends exactly where
/// an uninterrupted run ends, counting the seconds spent before the interruption.
#[test]
fn an_interrupted_dense_cell_resumes_from_its_partial_checkpoint() {
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 32);
    let sweep_in = |root: &std::path::Path| Sweep {
        preset: nerf::Preset::Smoke,
        base: smoke(60),
        eval_views: 1,
        root: root.to_path_buf(),
        stop: Stop::default(),
        work_macs: None,
    };
    let work = [dense(2, 16)];
    let whole_dir = tempfile::tempdir().unwrap();
    let whole = sweep_in(whole_dir.path());
    let a = whole.run(&scenes, &work, 1, false).unwrap().remove(0);

    let cut_dir = tempfile::tempdir().unwrap();
    let cut = sweep_in(cut_dir.path());
    // The smoke preset checkpoints every 400 of 800 steps: every 30 at 60 steps.
    assert_eq!(cut.config(&size(2, 16)).unwrap().train.checkpoint_every, 30);
    let (ck, secs) = leave_partial(&cut, &scenes[0], (2, 16), 30, rayon::current_num_threads());

    // It resumed at step 30: asked once before the cell and once after each of steps 31..59,
    // it finishes under a stop that a run from step 0 (59 more questions) would hear.
    let b = Sweep {
        stop: Stop::after(30),
        ..sweep_in(cut_dir.path())
    }
    .run(&scenes, &work, 1, false)
    .expect("resumed at step 30: 30 questions, not stopped")
    .remove(0);
    assert_same_cell(&a, &whole, &b, &cut);
    // The 1000 s recorded beside the partial are counted (whatever this run took).
    assert!(b.train_s >= 1000.0, "{}", b.train_s);
    assert!(
        !ck.exists() && !secs.exists(),
        "the partial files are removed once the cell is done"
    );

    // Another scene in a folder of the same name: the cell is not finished for it.
    assert!(cut.finished(&scenes[0], &work[0]).unwrap().is_some());
    let other = data.path().join("elsewhere").join("sphere_32");
    experiments::commands::scene::generate("checker", 32, &other).unwrap();
    let other = SweepScene::load(&other, 2).unwrap();
    assert_eq!(other.name, scenes[0].name);
    assert!(cut.finished(&other, &work[0]).unwrap().is_none());
}

/// A partial checkpoint of another thread count is not resumed (the numbers depend on it).
#[test]
fn a_partial_checkpoint_resumes_only_on_its_thread_count() {
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 16);
    let out = tempfile::tempdir().unwrap();
    let sweep = smoke_sweep(20, out.path());
    let all = rayon::current_num_threads();
    let (ck, _) = leave_partial(&sweep, &scenes[0], (2, 16), 10, all + 1);
    // Its weights moved off the path of training, so that a resume from it would end
    // elsewhere than a run from the start.
    let mut bent = nerf::Checkpoint::load(&ck).unwrap();
    bent.model.coarse.params.params[0]
        .data
        .iter_mut()
        .for_each(|w| *w += 0.25);
    bent.save(&ck).unwrap();
    let rows = sweep.run(&scenes, &[dense(2, 16)], 1, false).unwrap();
    assert_eq!(rows[0].threads, all);
    let fresh_dir = tempfile::tempdir().unwrap();
    let fresh = Sweep {
        root: fresh_dir.path().to_path_buf(),
        ..sweep.clone()
    };
    let from_start = fresh.run(&scenes, &[dense(2, 16)], 1, false).unwrap();
    // Not resumed: the same cell as a run from step 0.
    assert_same_cell(&from_start[0], &fresh, &rows[0], &sweep);

    // A cell file from before `train_macs` (`capacity --report` fills it from the kept model).
    let want = rows[0].train_macs;
    assert!(want > 0);
    let path = out.path().join("cells").join(format!("{}.json", rows[0].cell));
    let text = std::fs::read_to_string(&path).unwrap();
    let old = text.replace(&format!("\"train_macs\": {want}"), "\"train_macs\": 0");
    assert_ne!(old, text);
    std::fs::write(&path, old).unwrap();
    let job = dense(2, 16);
    assert_eq!(sweep.finished(&scenes[0], &job).unwrap().unwrap().train_macs, 0);
    assert_eq!(
        sweep.fill_train_macs(&scenes[0], &job).unwrap().unwrap().train_macs,
        want
    );
    assert_eq!(
        sweep.finished(&scenes[0], &job).unwrap().unwrap().train_macs,
        want,
        "not written back"
    );
}

/// A sweep stopped in the middle of a cell (as Ctrl-C does) saves a partial checkpoint at the
/// step it reached and leaves no cell file; the next run resumes there and ends exactly where
/// an uninterrupted run ends.
#[test]
fn a_stopped_sweep_saves_its_step_and_resumes_to_the_same_model() {
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 16);
    let sweep_in = |root: &std::path::Path, stop: Stop| Sweep {
        preset: nerf::Preset::Smoke,
        base: smoke(40),
        eval_views: 1,
        root: root.to_path_buf(),
        stop,
        work_macs: None,
    };
    let work = [dense(2, 16)];
    let whole_dir = tempfile::tempdir().unwrap();
    let whole = sweep_in(whole_dir.path(), Stop::default());
    let a = whole.run(&scenes, &work, 1, false).unwrap().remove(0);

    let cut_dir = tempfile::tempdir().unwrap();
    // One query before the cell, then one after each step: stopped after step 13, between
    // the smoke preset's checkpoints (every 20 of 40 steps).
    let e = sweep_in(cut_dir.path(), Stop::after(13))
        .run(&scenes, &work, 1, false)
        .unwrap_err();
    assert!(e.downcast_ref::<Stopped>().is_some(), "{e}");
    let cut = sweep_in(cut_dir.path(), Stop::default());
    assert!(cut.finished(&scenes[0], &work[0]).unwrap().is_none());
    let (ck, secs) = cut.partial_files(&a.cell);
    assert_eq!(nerf::Checkpoint::load(&ck).unwrap().step, 13);
    let p: experiments::capacity::Partial = serde_json::from_str(&std::fs::read_to_string(&secs).unwrap()).unwrap();
    assert_eq!(p.step, 13);

    let b = cut.run(&scenes, &work, 1, false).unwrap().remove(0);
    assert_same_cell(&a, &whole, &b, &cut);

    // A stop asked for before any cell starts trains nothing.
    let idle = tempfile::tempdir().unwrap();
    let e = sweep_in(idle.path(), Stop::after(0))
        .run(&scenes, &work, 1, false)
        .unwrap_err();
    assert!(e.downcast_ref::<Stopped>().is_some(), "{e}");
    assert!(
        !idle.path().join("models").exists() || std::fs::read_dir(idle.path().join("models")).unwrap().next().is_none()
    );
}

#[test]
fn under_a_work_budget_every_size_and_every_large_sparse_model_trains_the_same_work() {
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 32);
    let out = tempfile::tempdir().unwrap();
    let work_macs = 3e10;
    let sweep = Sweep {
        preset: nerf::Preset::Smoke,
        base: smoke(150),
        eval_views: 1,
        root: out.path().to_path_buf(),
        stop: Stop::default(),
        work_macs: Some(work_macs),
    };
    let from = size(2, 32);
    let pruned = |method| {
        Job::Pruned(Pruned {
            from,
            method,
            sparsity: 0.75,
        })
    };
    let work = [
        dense(2, 16),
        dense(2, 32),
        Job::Pretrain(from),
        pruned(Method::OneShot),
        pruned(Method::Iterative),
    ];
    let rows = sweep.run(&scenes, &work, 2, false).unwrap();
    // The pretraining makes a model, not a row.
    assert_eq!(rows.len(), 4);
    let per_step = |r: &experiments::capacity::CapacityRow| 3 * r.rays_per_step as u64 * (r.macs_per_image / 256);
    for r in &rows {
        assert_eq!(r.work_budget, Some(work_macs), "{}", r.cell);
        // Within two steps of the budget: steps are whole (pretraining and retraining each
        // round once).
        let off = (r.train_macs as f64 - work_macs).abs();
        assert!(
            off <= 2.0 * per_step(r) as f64,
            "{}: {} against {work_macs}",
            r.cell,
            r.train_macs
        );
    }
    let (narrow, wide) = (&rows[0], &rows[1]);
    assert!(
        narrow.steps > 2 * wide.steps,
        "{} vs {} steps",
        narrow.steps,
        wide.steps
    );
    // The large-sparse models were pretrained for less than the dense size of their shape
    // and spent the rest of the budget retraining.
    for p in &rows[2..] {
        assert!(p.from.ends_with("-pretrain"), "{}", p.from);
        assert!(
            p.steps < wide.steps,
            "{} pretrained {} steps, dense {}",
            p.cell,
            p.steps,
            wide.steps
        );
        assert!(p.train_macs > per_step(p) * p.steps as u64);
    }
    // A rerun finds everything finished, the pretraining included.
    assert!(work.iter().all(|j| sweep.is_done(&scenes[0], j).unwrap()));
    // Another budget is another sweep: nothing of this one is finished there.
    let other = Sweep {
        work_macs: Some(2.0 * work_macs),
        ..sweep.clone()
    };
    assert!(work.iter().all(|j| !other.is_done(&scenes[0], j).unwrap()));
}

#[test]
fn descending_trains_the_missing_halvings_of_the_best_and_a_report_finds_them_again() {
    use experiments::capacity::descend::{descend, next_below};
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 16);
    let out = tempfile::tempdir().unwrap();
    let sweep = smoke_sweep(40, out.path());
    let grid = [Job::Dense(Size {
        width: 8,
        depth: 2,
        n_coarse: 8,
        n_fine: 16,
    })];
    let mut rows = sweep.run(&scenes, &grid, 2, false).unwrap();
    assert_eq!(rows.len(), 1);
    let mut trained = Vec::new();
    descend(&sweep, &scenes, &mut rows, 1, |pairs| {
        trained.extend(pairs.iter().map(|(_, j)| *j));
        sweep.run_pairs(&scenes, pairs, 2, false)
    })
    .unwrap();
    // One round: the grid's only size is the best, so its three halvings are trained.
    let ids: Vec<&str> = rows.iter().map(|r| r.cell.as_str()).collect();
    assert_eq!(
        ids,
        [
            "sphere_16-2x8-8+16",
            "sphere_16-2x4-8+16",
            "sphere_16-1x8-8+16",
            "sphere_16-2x8-4+8"
        ]
    );
    assert_eq!(trained.len(), 3);
    assert!(rows.iter().all(|r| r.kind == Kind::Dense));
    // A report of the same sweep (nothing trained) finds the same rows from the cells alone,
    // and stops where the training run stopped: the next round's sizes have no cells.
    let mut again = sweep.rows(scenes.iter(), &grid).unwrap();
    descend(&sweep, &scenes, &mut again, 5, |_| Ok(())).unwrap();
    assert_eq!(again, rows);
    let next = next_below(&rows, "sphere_16");
    assert!(next.iter().all(|s| !rows.iter().any(|r| r.size() == *s)), "{next:?}");
}

/// Two processes given one cell: while one holds its lock the other is refused with a line
/// naming the holder and writes nothing; once the lock is released the cell runs.
#[test]
fn a_cell_held_by_a_live_process_is_refused() {
    let data = tempfile::tempdir().unwrap();
    let scenes = sphere(data.path(), 16);
    let out = tempfile::tempdir().unwrap();
    let sweep = smoke_sweep(10, out.path());
    let job = dense(2, 16);
    let id = Sweep::cell_id(&scenes[0].name, &job);
    let held = experiments::runtime::lock::acquire(&sweep.lock_file(&id), "the test").unwrap();
    let e = sweep.run(&scenes, &[job], 1, false).unwrap_err();
    assert!(e.is::<experiments::runtime::lock::Held>(), "{e:#}");
    assert!(format!("{e:#}").contains("is being run by"), "{e:#}");
    assert!(!out.path().join(format!("cells/{id}.json")).exists());
    drop(held);
    assert_eq!(sweep.run(&scenes, &[job], 1, false).unwrap().len(), 1);
}
