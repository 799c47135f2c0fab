//! Tests of `report.rs`.

use super::*;

fn row(steps: usize, val: f64) -> Row {
    Row {
        candidate: format!("s-4x64-16+32-r512-{steps}"),
        scene: "s".into(),
        depth: 4,
        width: 64,
        n_coarse: 16,
        n_fine: 32,
        rays: 512,
        steps,
        seed: 0,
        ending: "finished".into(),
        threads: 1,
        kernel: "avx2".into(),
        train_tflop: 1.0,
        train_s: steps as f64 * 0.1,
        val_db: Some(val),
        white_db: 9.5,
        above_white_db: Some(val - 9.5),
        plateau_gain_db: Some(0.5),
        even_db: None,
        untrained_coarse_db: None,
        control_cost_db: None,
        row_weights_95: 3.6,
        guidance_cost_db: None,
        coarse95_db: None,
        coarse95_drop_db: None,
        s_per_step: 0.1,
        replay_steps: 0,
        replay_h: 0.0,
        plateau_ok: false,
        above_white_ok: false,
        control_ok: false,
        row_weights_ok: false,
        guidance_ok: false,
        coarse95_ok: false,
        testable_old: false,
        testable: false,
    }
}

#[test]
fn a_replay_costs_its_pretraining_plus_retraining_that_scales_with_it() {
    let at = |steps: usize| {
        let c = Candidate::parse(&format!("lego_100:4x128:16+32:256:{steps}")).unwrap();
        replay_steps(&c) - steps
    };
    let (short, long) = (at(8000), at(16_000));
    // Every cell retrains; at 8k pretraining steps (1/25 of the paper's 200k) the paper's
    // 20k-step one-shot retraining alone is 800 steps per cell, over more than 20 cells.
    assert!(short > 20 * 800, "{short}");
    // Twice the pretraining, twice the retraining (up to each cell's rounding).
    assert!(long.abs_diff(2 * short) <= 100, "{short} {long}");
}

#[test]
fn two_lengths_of_one_configuration_give_the_steps_the_bar_would_need() {
    // 8k -> 32k (two doublings) gains 1 dB: 0.5 per doubling; 24.5 needs 1 dB more after
    // 23.5, two more doublings: 128k steps, 12,800 s at 0.1 s per step.
    let rows = [row(8000, 22.5), row(32_000, 23.5)];
    let e = extrapolations(&rows);
    assert_eq!(e.len(), 1);
    assert!((e[0].gain_per_doubling - 0.5).abs() < 1e-9);
    assert!((e[0].steps_needed.unwrap() - 128_000.0).abs() < 1e-6, "{:?}", e[0]);
    assert!((e[0].seconds_needed.unwrap() - 12_800.0).abs() < 1e-6);
    // One length alone, or no gain: nothing to extrapolate, or never.
    assert!(extrapolations(&rows[..1]).is_empty());
    let flat = extrapolations(&[row(8000, 23.0), row(16_000, 22.9)]);
    assert_eq!(flat[0].steps_needed, None);
    assert!(markdown(&rows).contains("What 15 dB above white would cost"));
}
