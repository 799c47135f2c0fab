//! The pilot on a generated scene: a stopped run resumes to the uninterrupted one's curve and
//! controls, and the report names every run with its criteria.

use experiments::pilot::{report, run, Candidate};
use experiments::runtime::stop::Stop;

#[test]
fn a_stopped_pilot_run_resumes_to_the_uninterrupted_run_and_the_report_judges_it() {
    let data = tempfile::tempdir().unwrap();
    experiments::commands::scene::generate("sphere", 32, &data.path().join("sphere_32")).unwrap();
    let c = Candidate::parse("sphere_32:2x16:8+8:64:32").unwrap();
    let quiet = |_: &str| {};
    let whole_dir = tempfile::tempdir().unwrap();
    let whole = run::run(&c, 0, data.path(), whole_dir.path(), &Stop::default(), &quiet).unwrap();
    assert_eq!(whole.points.len(), 16);
    assert_eq!(whole.points.last().unwrap().step, 32);
    assert!(whole.controls.is_some());

    let cut_dir = tempfile::tempdir().unwrap();
    let stopped = run::run(&c, 0, data.path(), cut_dir.path(), &Stop::after(5), &quiet);
    assert!(stopped.is_err(), "the stop was heard");
    let partial = run::run_dir(cut_dir.path(), &c, 0).join("curve.json");
    assert!(partial.is_file());
    let resumed = run::run(&c, 0, data.path(), cut_dir.path(), &Stop::default(), &quiet).unwrap();
    let psnrs = |r: &experiments::pilot::PilotRun| r.points.iter().map(|p| (p.step, p.val_db)).collect::<Vec<_>>();
    assert_eq!(psnrs(&resumed), psnrs(&whole));
    assert_eq!(resumed.controls, whole.controls);
    // Training seconds only grow along the curve, across the interruption too.
    assert!(resumed.points.windows(2).all(|w| w[1].train_s >= w[0].train_s));

    // A finished run is loaded, not trained again.
    let again = run::run(&c, 0, data.path(), cut_dir.path(), &Stop::after(0), &quiet).unwrap();
    assert_eq!(again, resumed);

    let md = report::write(cut_dir.path(), &[resumed]).unwrap();
    assert!(md.contains(&c.id()), "{md}");
    // A 2x16 field leaves under one weight per row at 95%: never testable.
    assert!(md.contains("0 of 1 runs meet every criterion"), "{md}");
    for f in ["pilot.csv", "pilot.md", "curves.csv", "plots/pilot_curves.svg"] {
        assert!(cut_dir.path().join(f).is_file(), "{f}");
    }
    let curves = std::fs::read_to_string(cut_dir.path().join("curves.csv")).unwrap();
    assert_eq!(curves.lines().count(), 1 + 16);
}

/// Two processes given one run: while one holds its lock the other is refused with a line
/// naming the holder and trains nothing; once it is released the run goes ahead.
#[test]
fn a_pilot_run_held_by_a_live_process_is_refused() {
    let data = tempfile::tempdir().unwrap();
    experiments::commands::scene::generate("sphere", 16, &data.path().join("sphere_16")).unwrap();
    let c = Candidate::parse("sphere_16:2x16:8+8:64:16").unwrap();
    let out = tempfile::tempdir().unwrap();
    let quiet = |_: &str| {};
    let held = experiments::runtime::lock::acquire(&run::lock_file(out.path(), &c, 0), "the test").unwrap();
    let e = run::run(&c, 0, data.path(), out.path(), &Stop::default(), &quiet).unwrap_err();
    assert!(e.is::<experiments::runtime::lock::Held>(), "{e:#}");
    assert!(format!("{e:#}").contains("is being run by"), "{e:#}");
    let dir = run::run_dir(out.path(), &c, 0);
    assert!(!dir.join("curve.json").exists() && !dir.join("result.json").exists());
    drop(held);
    let r = run::run(&c, 0, data.path(), out.path(), &Stop::default(), &quiet).unwrap();
    assert_eq!(r.points.last().unwrap().step, 16);
    assert!(
        !run::lock_file(out.path(), &c, 0).exists(),
        "the lock is removed with its run"
    );
}
