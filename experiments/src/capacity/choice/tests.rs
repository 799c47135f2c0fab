//! Tests of `choice.rs`.

use super::*;
use crate::capacity::report::report;

pub(crate) fn row(scene: &str, cell: &str, macs: u64, psnr: f64) -> CapacityRow {
    CapacityRow {
        scene: scene.into(),
        cell: cell.into(),
        width: 0,
        depth: 0,
        n_coarse: 0,
        n_fine: 0,
        seed: 0,
        steps: 0,
        rays_per_step: 0,
        kind: Kind::Dense,
        from: String::new(),
        target_sparsity: 0.0,
        params: macs as usize,
        nonzero_params: macs as usize,
        macs_per_image: macs,
        nonzero_macs_per_image: macs,
        psnr_test: psnr,
        ssim_test: 0.0,
        train_s: 0.0,
        train_macs: 0,
        render_ms: 0.0,
        threads: 1,
        render_threads: 1,
        status: crate::capacity::Outcome::Ok,
        work_budget: None,
    }
}

pub(crate) fn collapsed(mut r: CapacityRow) -> CapacityRow {
    r.status = crate::capacity::Outcome::Stopped("training collapsed".into());
    r
}

#[test]
fn chooses_the_cheapest_within_tolerance_per_scene() {
    let mut rows = vec![
        row("a", "big", 1000, 30.0),
        row("a", "mid", 100, 29.6),
        row("a", "small", 10, 29.0),
        row("b", "big", 1000, 20.0),
        row("b", "small", 10, 19.9),
    ];
    // A failed run is ignored even when its (stale) PSNR would win.
    rows.push(collapsed(row("a", "broken", 1, 31.0)));
    rows.push(row("a", "nan", 2, f64::NAN));
    let c = choose(&rows, 0.5);
    assert_eq!(c.len(), 2);
    assert_eq!((c[0].chosen.as_str(), c[0].best.as_str()), ("mid", "big"));
    assert!((c[0].macs_vs_best - 0.1).abs() < 1e-12);
    assert_eq!(c[1].chosen, "small");
    // At 1 dB the smallest of scene a qualifies; at 0 dB only the best does.
    assert_eq!(choose(&rows, 1.0)[0].chosen, "small");
    assert_eq!(choose(&rows, 0.0)[0].chosen, "big");
    // A scene whose runs all failed gets no choice.
    assert!(choose(&rows[5..6], 0.5).is_empty());
}

#[test]
fn a_choice_of_the_largest_model_is_flagged_unsaturated() {
    let rows = vec![row("a", "big", 1000, 30.0), row("a", "small", 10, 25.0)];
    let c = &choose(&rows, 0.5)[0];
    assert_eq!(c.chosen, "big");
    assert!(unsaturated(&rows, c).unwrap().contains("not saturated"));
    // With a flat curve the small one is chosen, and nothing is flagged.
    let flat = vec![row("a", "big", 1000, 30.0), row("a", "small", 10, 29.8)];
    let c = &choose(&flat, 0.5)[0];
    assert_eq!(c.chosen, "small");
    assert!(unsaturated(&flat, c).is_none());
    // The best is the smallest (a work budget favours small fields): the grid's lower
    // edge is flagged, and with one size alone nothing is.
    let mut edge = vec![row("a", "big", 1000, 20.0), row("a", "small", 10, 25.0)];
    let c = &choose(&edge, 0.5)[0];
    assert!(unsaturated(&edge, c).unwrap().contains("grid's edge"));
    // With the sizes known, it names the next ones down from the best that were not
    // trained (here "big" has one of their shapes, so it is left out).
    (edge[1].width, edge[1].depth, edge[1].n_coarse, edge[1].n_fine) = (8, 4, 16, 32);
    (edge[0].width, edge[0].depth, edge[0].n_coarse, edge[0].n_fine) = (4, 4, 16, 32);
    let flag = unsaturated(&edge, c).unwrap();
    assert!(
        flag.ends_with("to look below it: --descend 1, or --grid 2x8-16+32,4x8-8+16"),
        "{flag}"
    );
    let one = vec![row("a", "only", 10, 25.0)];
    assert!(unsaturated(&one, &choose(&one, 0.5)[0]).is_none());
}

#[test]
fn a_fixed_target_picks_the_cheapest_model_at_or_above_it() {
    let mut rows = vec![
        row("a", "big", 1000, 35.0),
        row("a", "mid", 100, 32.0),
        row("a", "small", 10, 27.0),
        row("b", "big", 1000, 21.0),
    ];
    rows.push(collapsed(row("a", "broken", 1, 40.0)));
    let r = reach(&rows, 30.0);
    assert_eq!(r.len(), 2);
    // Scene a: mid is the cheapest at or above 30 dB (the relative rule at 35 - 30 dB agrees).
    let c = r[0].chosen.as_ref().unwrap();
    assert_eq!((c.chosen.as_str(), r[0].best.as_str()), ("mid", "big"));
    assert_eq!(c.tolerance_db, 5.0);
    assert_eq!(choose(&rows, 5.0)[0].chosen, "mid");
    // A model exactly at the target reaches it.
    assert_eq!(reach(&rows, 27.0)[0].chosen.as_ref().unwrap().chosen, "small");
    // Scene b never got there: no choice, its best named.
    assert!(r[1].chosen.is_none());
    assert!(
        r[1].summary()
            .contains("no model of the sweep reached it (best big at 21.00 dB)"),
        "{}",
        r[1].summary()
    );
    assert!(
        r[0].summary().starts_with("a (at least 30.0 dB): mid at 32.00 dB"),
        "{}",
        r[0].summary()
    );
    let md = report(&rows, &[], &r);
    assert!(md.contains("- b (at least 30.0 dB): no model"), "{md}");
}

#[test]
fn the_recommendation_follows_its_rule_and_refuses_an_unreached_target() {
    let rows = vec![
        row("a", "big", 1000, 35.0),
        row("a", "mid", 100, 32.0),
        row("a", "small", 10, 27.0),
    ];
    let within = recommendation(&rows, Rule::Within(0.5)).unwrap();
    assert!(
        within.contains("within 0.5 dB of the best") && within.contains("warning: not saturated"),
        "{within}"
    );
    let at = recommendation(&rows, Rule::AtLeast(25.0)).unwrap();
    assert!(
        at.contains("(27.00 dB, at least 25.0 dB; the best, big, has 35.00 dB; 1% of its multiply-adds)"),
        "{at}"
    );
    assert!(!at.contains("warning"), "{at}");
    let err = recommendation(&rows, Rule::AtLeast(36.0)).unwrap_err().to_string();
    assert!(
        err.contains("no model of the sweep reached 36.0 dB (best big at 35.00 dB)"),
        "{err}"
    );
    assert!(recommendation(&[], Rule::AtLeast(20.0)).is_err());
    assert!(check_target(f64::NAN).is_err() && check_target(101.0).is_err() && check_target(30.0).is_ok());
}

#[test]
fn ties_in_cost_go_to_fewer_parameters() {
    let mut a = row("s", "wide", 100, 25.0);
    a.params = 50;
    let mut b = row("s", "deep", 100, 25.0);
    b.params = 40;
    assert_eq!(choose(&[a, b], 0.5)[0].chosen, "deep");
}
