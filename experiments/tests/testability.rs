//! When a comparison can be judged: collapsed and unconverged seeds left out, seeds paired,
//! and claims that pass only on what was testable.

use std::collections::BTreeMap;

use experiments::analysis::claims::{
    judge, judge_claims, stability, Criteria, Outcome, Protocol, Side, Summary, Test, Trend, Verdict,
};
use experiments::replay::record::{Method, Network};

const WHITE: f64 = 9.5;

fn empty() -> Summary {
    Summary {
        protocol: Protocol::Final,
        cells: BTreeMap::new(),
        step0: BTreeMap::new(),
        cfp: BTreeMap::new(),
        dense_control: None,
        pretrained: Some(20.0),
        at: BTreeMap::new(),
        last: BTreeMap::new(),
        trends: BTreeMap::new(),
        failed: Default::default(),
    }
}

const IT: Side = Side::Cell(Method::Iterative, Network::Fine, 95);
const OS: Side = Side::Cell(Method::OneShot, Network::Fine, 95);

/// Seeds whose fine 95% cells have these (iterative, one-shot) PSNRs, each converged (a
/// noiseless last-half trend of 0.05 dB) unless `gain` says otherwise.
fn seeds(pairs: &[(f64, f64)], gain: f64) -> BTreeMap<u64, Summary> {
    pairs
        .iter()
        .enumerate()
        .map(|(i, &(it, os))| {
            let mut s = empty();
            s.cells.insert((Method::Iterative, Network::Fine, 95), it);
            s.cells.insert((Method::OneShot, Network::Fine, 95), os);
            s.trends.insert(IT, Trend::gaining(gain));
            s.trends.insert(OS, Trend::gaining(0.05));
            (i as u64, s)
        })
        .collect()
}

fn it_beats_os() -> Test {
    Test::new("95%", vec![IT, OS], |v| v[0] - v[1])
}

#[test]
fn two_collapsed_networks_are_not_compared() {
    // The replay's b-fine at 95%: 7.9161 against 7.9170 dB, both below the all-white 9.5.
    let s = seeds(&[(7.9161, 7.9170)], 0.05);
    let strict = judge(&it_beats_os(), &s, &Criteria::strict(Some(WHITE)));
    assert_eq!(strict.outcome, Outcome::Untestable);
    assert_eq!(strict.excluded.collapsed, 1);
    assert!(strict.text.contains("collapsed"), "{}", strict.text);
    // Without the criterion the same numbers "fail" by 0.0009 dB: the verdict the issue named.
    assert_eq!(judge(&it_beats_os(), &s, &Criteria::none()).outcome, Outcome::Fails);
    // Within 2 dB above white is still collapsed; just above that floor is judged.
    let near = seeds(&[(11.4, 11.0)], 0.05);
    assert_eq!(
        judge(&it_beats_os(), &near, &Criteria::strict(Some(WHITE))).outcome,
        Outcome::Untestable
    );
    let live = seeds(&[(11.6, 11.55)], 0.05);
    assert_eq!(
        judge(&it_beats_os(), &live, &Criteria::strict(Some(WHITE))).outcome,
        Outcome::Holds
    );
}

#[test]
fn collapsed_seeds_are_counted_apart_not_averaged() {
    // Seed 1 collapsed; seeds 0 and 2 live, iterative ahead on both.
    let s = seeds(&[(12.5, 12.0), (8.0, 9.0), (12.8, 12.1)], 0.05);
    let j = judge(&it_beats_os(), &s, &Criteria::strict(Some(WHITE)));
    assert_eq!((j.outcome, j.seeds, j.excluded.collapsed), (Outcome::Holds, 2, 1));
    assert!(
        (j.means[0] - 12.65).abs() < 1e-12,
        "means over the live seeds only: {:?}",
        j.means
    );
}

#[test]
fn an_unconverged_side_takes_no_part() {
    let s = seeds(&[(12.5, 12.0)], 0.3);
    let j = judge(&it_beats_os(), &s, &Criteria::strict(Some(WHITE)));
    assert_eq!((j.outcome, j.excluded.unconverged), (Outcome::Untestable, 1));
    // Noiseless trends: the material bar decides. A gain of exactly the bar is converged;
    // 0.3 above it is not.
    let at = judge(
        &it_beats_os(),
        &seeds(&[(12.5, 12.0)], experiments::analysis::claims::MATERIAL_DB),
        &Criteria::strict(Some(WHITE)),
    );
    assert_eq!(at.outcome, Outcome::Holds);
    // A trained cell without two checkpoints cannot show it converged.
    let mut s = seeds(&[(12.5, 12.0)], 0.05);
    s.get_mut(&0).unwrap().trends.remove(&IT);
    assert_eq!(
        judge(&it_beats_os(), &s, &Criteria::strict(Some(WHITE))).outcome,
        Outcome::Untestable
    );
    // The pretrained model is not a retrained cell: no convergence asked of it.
    let t = Test::new("pre", vec![Side::Pretrained, OS], |v| v[0] - v[1]);
    assert_eq!(
        judge(&t, &seeds(&[(12.5, 12.0)], 0.05), &Criteria::strict(Some(WHITE))).outcome,
        Outcome::Holds
    );
}

#[test]
fn a_consistent_paired_effect_holds_where_the_unpaired_rule_saw_noise() {
    // The fine 70% case: iterative - one-shot = +0.11, +0.23, +0.22 on three seeds,
    // while the seeds themselves spread by about a dB.
    let pairs = [(18.11, 18.0), (19.23, 19.0), (17.72, 17.5)];
    let j = judge(&it_beats_os(), &seeds(&pairs, 0.05), &Criteria::strict(Some(WHITE)));
    assert_eq!((j.outcome, j.seeds), (Outcome::Holds, 3));
    let (a, b): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    assert!(
        !stability(&a, &b).unwrap().beyond_spread,
        "the unpaired rule calls it noise"
    );
}

#[test]
fn seeds_that_disagree_give_no_verdict_unless_the_mean_is_clear() {
    let j = judge(
        &it_beats_os(),
        &seeds(&[(13.5, 13.0), (13.0, 13.4), (13.1, 13.0)], 0.05),
        &Criteria::strict(Some(WHITE)),
    );
    assert_eq!(j.outcome, Outcome::Untestable);
    assert!(j.disagree && j.text.contains("seeds disagree"), "{}", j.text);
    // Margins 1.0, 1.1, 0.9, 1.2, -0.1: mean 0.82 > 2 x its standard error 0.24.
    let pairs = [(14.0, 13.0), (14.1, 13.0), (13.9, 13.0), (14.2, 13.0), (12.9, 13.0)];
    let j = judge(&it_beats_os(), &seeds(&pairs, 0.05), &Criteria::strict(Some(WHITE)));
    assert_eq!(j.outcome, Outcome::Holds);
    // And the mirror: one-shot clearly ahead fails.
    let pairs: Vec<(f64, f64)> = pairs.iter().map(|&(a, b)| (b, a)).collect();
    let j = judge(&it_beats_os(), &seeds(&pairs, 0.05), &Criteria::strict(Some(WHITE)));
    assert_eq!(j.outcome, Outcome::Fails);
}

#[test]
fn a_step0_collapse_is_the_effect_measured_and_not_excluded() {
    // Claim c at 95%: the fine network destroyed at step 0 (6.5 dB, below white), the coarse
    // one barely touched. Drops 13.5 vs 0.13: the comparison is testable and holds.
    let mut s = empty();
    s.step0.insert((Network::Fine, 95), 6.5);
    s.step0.insert((Network::Coarse, 95), 19.87);
    let seeds = BTreeMap::from([(0, s)]);
    let c = judge_claims(&seeds, &Criteria::strict(Some(WHITE)))
        .into_iter()
        .find(|c| c.id == "c")
        .unwrap();
    assert!(
        c.evidence
            .contains("95%: pretrained 20.00, fine one-shot 95% step 0 6.50"),
        "{}",
        c.evidence
    );
    assert!(c.evidence.contains("(ok)"), "{}", c.evidence);
    // The other five levels are missing, so the claim as a whole has no data.
    assert_eq!((c.verdict, c.tested, c.total), (Verdict::NoData, 1, 6));
}

#[test]
fn a_claim_passes_on_its_testable_comparisons_and_says_how_many() {
    // b-fine: 90% live and ahead, 95% both collapsed.
    let mut s = empty();
    s.cells.insert((Method::Iterative, Network::Fine, 90), 13.0);
    s.cells.insert((Method::OneShot, Network::Fine, 90), 12.0);
    s.cells.insert((Method::Iterative, Network::Fine, 95), 8.0);
    s.cells.insert((Method::OneShot, Network::Fine, 95), 8.1);
    for k in s.cells.keys().copied().collect::<Vec<_>>() {
        s.trends.insert(Side::Cell(k.0, k.1, k.2), Trend::gaining(0.0));
    }
    let claims = judge_claims(&BTreeMap::from([(0, s.clone())]), &Criteria::strict(Some(WHITE)));
    let b = claims.iter().find(|c| c.id == "b-fine").unwrap();
    // One of two is no majority: the comparison that holds is shown, the claim is not passed.
    assert_eq!((b.verdict, b.tested, b.total), (Verdict::NoData, 1, 2));
    assert!(b.why.contains("1 collapsed"), "{}", b.why);
    assert!(b.why.contains("1 of 2 testable: more than 50% needed"), "{}", b.why);
    // 95% live and ahead too: both testable, both hold, PASS.
    let mut live = s.clone();
    live.cells.insert((Method::Iterative, Network::Fine, 95), 12.9);
    live.cells.insert((Method::OneShot, Network::Fine, 95), 12.0);
    let claims = judge_claims(&BTreeMap::from([(0, live)]), &Criteria::strict(Some(WHITE)));
    let b = claims.iter().find(|c| c.id == "b-fine").unwrap();
    assert_eq!((b.verdict, b.tested, b.total), (Verdict::Pass, 2, 2), "{}", b.why);
    // With 90% collapsed too, nothing is testable: NO DATA, not PASS.
    s.cells.insert((Method::Iterative, Network::Fine, 90), 9.0);
    let claims = judge_claims(&BTreeMap::from([(0, s)]), &Criteria::strict(Some(WHITE)));
    let b = claims.iter().find(|c| c.id == "b-fine").unwrap();
    assert_eq!((b.verdict, b.tested), (Verdict::NoData, 0));
}

#[test]
fn recovery_says_nothing_where_pruning_cost_nothing() {
    // The reduced replay's coarse 50%: step 0 20.20, 5k 20.20, final 20.24. Nothing was lost,
    // so "most of the recovery comes by 5k" can neither hold nor fail on it.
    let mut s = empty();
    let (n, m) = (Network::Coarse, Method::OneShot);
    s.step0.insert((n, 50), 20.20);
    s.at.insert((m, n, 50, 5000), 20.20);
    s.cells.insert((m, n, 50), 20.24);
    s.trends.insert(Side::Cell(m, n, 50), Trend::gaining(0.01));
    let claims = judge_claims(&BTreeMap::from([(0, s)]), &Criteria::strict(Some(WHITE)));
    let r = claims.iter().find(|c| c.id == "recovery").unwrap();
    assert!(
        r.evidence.contains("coarse 50%") && r.evidence.contains("less than 1 dB to recover"),
        "{}",
        r.evidence
    );
    assert_ne!(r.verdict, Verdict::Fail);
}
