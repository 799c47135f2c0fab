//! `experiments scales`: replays read back from their folders and set beside the paper.

use experiments::analysis::scales::{markdown, Scale};
use experiments::replay::preset::ReplayConfig;

#[test]
fn a_replay_folder_is_read_back_and_judged_beside_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let e = Scale::load(dir.path()).err().expect("an empty folder is no replay");
    assert!(e.to_string().contains("has no config.json"), "{e}");

    let cfg = ReplayConfig::for_preset(nerf::Preset::Smoke);
    std::fs::write(dir.path().join("config.json"), serde_json::to_string(&cfg).unwrap()).unwrap();
    // The paper's own numbers stand in for a replay's cells.
    let rows = experiments::replay::paper::paper_as_rows();
    experiments::analysis::tables::write_tidy(&dir.path().join("tidy.csv"), &rows).unwrap();
    // Controls as older records keep them (one object): guidance worth 0.2 dB.
    std::fs::write(
        dir.path().join("controls.json"),
        r#"{"views": 3, "model_db": 30.0, "even_db": 29.8, "untrained_coarse_db": 29.9, "white_db": 9.6}"#,
    )
    .unwrap();
    std::fs::write(
        dir.path().join("pretrain_summary.json"),
        r#"[{"test_mean_psnr": 30.5}]"#,
    )
    .unwrap();
    let s = Scale::load(dir.path()).unwrap();
    assert_eq!(s.dense_db, vec![30.5]);
    let md = markdown(&[s]);
    assert!(md.contains("| coarse guidance removed costs (dB) | — | 0.20 |"), "{md}");
    assert!(md.contains("| untrained coarse guide costs (dB) | — | 0.10 |"), "{md}");
    assert!(md.contains("| dense test PSNR (dB) | 37.02 | 30.50 |"), "{md}");
    // Removing the coarse network's guidance costs < 1 dB there: claim a is NO DATA for the replay, PASS for
    // the paper's tables, as read and with the convergence rule held to them (3 of its 8
    // comparisons lose a still-rising cell, and 5 of 8 is still a majority).
    let a = md.lines().find(|l| l.starts_with("| **a** |")).unwrap();
    assert!(
        a.contains("| PASS | PASS (5 of 8; 3 unconverged seed-comparisons) | NO DATA (no: the coarse network does not matter here"),
        "{a}"
    );

    std::fs::write(dir.path().join("controls.json"), "[{").unwrap();
    let e = Scale::load(dir.path()).err().expect("malformed controls");
    assert!(
        e.to_string().contains("malformed") && e.to_string().contains("controls.json"),
        "{e}"
    );
}
