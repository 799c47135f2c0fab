//! The paper's claims, in its words, judged PASS / FAIL / NO DATA from measured data.
//!
//! Each claim is a conjunction of comparisons, each judged seed by seed (`paired`): a
//! comparison is testable only on seeds where no compared value has collapsed or is still
//! rising, and then holds or fails by a paired rule. A claim fails as soon as one testable
//! comparison fails; it has no data when a comparison's cells are missing or when no
//! comparison is testable, or when no more than half of its comparisons are
//! ([`TESTABLE_SHARE`]); otherwise it passes on the comparisons that were testable, and says
//! how many of them there were and how many rest on one seed. Every threshold is derived from the paper's own
//! numbers, and the paper's own tables pass every rule (`experiments/tests/claims.rs`).

mod curve;
mod paired;
mod specs;
mod stability;
mod summary;

pub use crate::replay::convergence::{Noise, Rule, Trend, MATERIAL_DB, SIGNIFICANCE};
pub use curve::{curves, percent, select, CellKey, Curve, CurvePoint, Protocol, SPARSITY_TOL};
pub use paired::{judge, Converge, Criteria, Excluded, Judged, Outcome, Test};
pub use stability::{per_seed_values, spread, stability, Spread, Stability};
pub use summary::{DenseSource, Side, Summary};

use std::collections::BTreeMap;

use crate::replay::record::{Method, Network};

/// Sparsities (%) from which the coarse network should be the more tolerant (claim a).
pub const TOLERANCE_LEVELS: [u32; 4] = [70, 80, 90, 95];
/// Sparsities (%) at which iterative should beat one-shot (claim b).
pub const HIGH_LEVELS: [u32; 2] = [90, 95];
/// Claim b-low: at 50%, iterative gains at most this over one-shot (the paper's largest gain
/// at 50% is 0.26 dB, coarse; on the fine network it loses 0.80).
pub const LOW_GAIN_DB: f64 = 0.3;
/// All the paper's sparsities (%), for the step-0 drops (claim c).
pub const ALL_LEVELS: [u32; 6] = [50, 60, 70, 80, 90, 95];
/// Claim c: the fine network's step-0 drop must exceed this multiple of the coarse one's
/// (the paper's smallest ratio is 3.0, at 90% and 95%).
pub const DROP_RATIO: f64 = 2.0;
/// Claim d: coarse at 95% iterative stays within this share of what one-shot 95% cost it
/// before retraining (the paper: 37.02 - 34.29 = 2.73 dB of a 10.33 dB drop, 0.26).
pub const COARSE95_GAP_RATIO: f64 = 0.3;
/// Claims d and e say nothing where pruning the coarse network cost it less than this before
/// retraining (the paper's drops: 10.33 dB at 95%, 9.92 at 90%): no loss to hold a share of.
pub const COARSE_DROP_MIN_DB: f64 = 1.0;
/// Claim knee: the fine network's loss at 80% exceeds this multiple of its loss at 60%
/// (the paper: 4.4 one-shot, 3.3 iterative).
pub const KNEE_RATIO: f64 = 3.0;
/// Claim recovery: the first 5k steps of retraining recover at least this fraction of what
/// the whole retraining recovers, at 50% and 60% (the paper's smallest: 0.82, coarse 50%).
pub const RECOVERY_FRACTION: f64 = 0.75;
/// Claim recovery says nothing about a cell that lost less than this at pruning (the paper's
/// smallest loss among these cells: 2.31 dB, coarse 50%).
pub const RECOVERY_MIN_DB: f64 = 1.0;
/// Claim converge ("typically"): the share of one-shot cells still rising over the last half
/// of retraining must stay under this.
pub const CONVERGED_SHARE: f64 = 0.5;
/// Claim e: coarse 90% on top of fine 50% (CFP, iterative) costs at most this share of what
/// one-shot 90% cost the coarse network before retraining. The paper shows CFP's images only
/// ("nearly identical"); coarse 90% iterative alone keeps 1.77 dB of a 9.92 dB drop (0.18).
pub const CFP_COST_RATIO: f64 = 0.2;
/// CFP's targets (coarse %, fine %).
pub const CFP_PCT: (u32, u32) = (90, 50);
/// Claims about the coarse network's tolerance: vacuous when the coarse network does not
/// matter (removing its guidance costs less than [`COARSE_MATTERS_DB`]).
pub const COARSE_CLAIMS: [&str; 5] = ["a", "b-coarse", "c", "d", "e"];
/// The coarse network matters when removing its guidance costs at least this (dB).
pub const COARSE_MATTERS_DB: f64 = 1.0;

/// Outcome of a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Pass,
    Fail,
    /// A comparison the claim needs has no data, or none is testable, and none testable fails.
    NoData,
}

impl Verdict {
    /// `PASS`, `FAIL` or `NO DATA`, as in `report.md`.
    pub fn label(self) -> &'static str {
        match self {
            Self::Pass => "PASS",
            Self::Fail => "FAIL",
            Self::NoData => "NO DATA",
        }
    }
}

/// One claim of the paper and how the data judges it.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    /// `a`, `b-coarse`, `b-fine`, `b-low`, `c`, `d`, `knee`, `recovery`, `converge`, `e`.
    pub id: &'static str,
    /// Where the paper says it.
    pub section: &'static str,
    /// The paper's words.
    pub quote: &'static str,
    /// The exact rule the data is held to.
    pub statement: String,
    pub verdict: Verdict,
    /// Comparisons that were testable (held or failed), of `total`.
    pub tested: usize,
    pub total: usize,
    /// Why comparisons were not testable, in short (empty when all were).
    pub why: String,
    /// The comparison that decides the verdict: the first that fails, else the testable one
    /// with the smallest mean margin, else the first untestable one.
    pub deciding: String,
    /// The protocol, then every comparison with its numbers (dB, 2 decimals).
    pub evidence: String,
    /// How it was judged (protocol, dense reference, seeds, criteria).
    pub head: String,
    /// Every comparison, one line each.
    pub checks: Vec<String>,
}

/// A claim's text and comparisons, before judging.
struct Spec {
    id: &'static str,
    section: &'static str,
    quote: &'static str,
    statement: String,
    tests: Vec<Test>,
}

/// A claim passes only when more than this share of the comparisons that apply were testable
/// (and all of those hold): one testable comparison of eight is not the claim.
pub const TESTABLE_SHARE: f64 = 0.5;

fn tested_of(judged: &[Judged]) -> usize {
    judged
        .iter()
        .filter(|j| matches!(j.outcome, Outcome::Holds | Outcome::Fails))
        .count()
}

/// A comparison the claim's own statement leaves out on every seed (recovery where pruning
/// cost under 1 dB): untestable only because its rule says nothing there, so it is not
/// counted against the claim's share of testable comparisons.
fn out_of_scope(j: &Judged) -> bool {
    j.outcome == Outcome::Untestable
        && j.excluded.vacuous > 0
        && j.excluded.collapsed + j.excluded.unconverged + j.excluded.failed == 0
        && !j.disagree
}

/// The comparisons a claim's share of testable ones is counted over.
fn in_scope(judged: &[Judged]) -> usize {
    judged.iter().filter(|j| !out_of_scope(j)).count()
}

fn verdict_of(judged: &[Judged]) -> Verdict {
    let any = |o: Outcome| judged.iter().any(|j| j.outcome == o);
    if any(Outcome::Fails) {
        Verdict::Fail
    } else if any(Outcome::Missing)
        || !any(Outcome::Holds)
        || (tested_of(judged) as f64) <= TESTABLE_SHARE * in_scope(judged) as f64
    {
        Verdict::NoData
    } else {
        Verdict::Pass
    }
}

fn why_of(judged: &[Judged]) -> String {
    let mut ex = Excluded::default();
    let (mut disagree, mut missing) = (0, 0);
    for j in judged
        .iter()
        .filter(|j| matches!(j.outcome, Outcome::Untestable | Outcome::Missing))
    {
        ex.collapsed += j.excluded.collapsed;
        ex.unconverged += j.excluded.unconverged;
        ex.vacuous += j.excluded.vacuous;
        ex.failed += j.excluded.failed;
        disagree += usize::from(j.disagree);
        missing += usize::from(j.outcome == Outcome::Missing);
    }
    let mut w = Vec::new();
    if missing > 0 {
        w.push(format!("{missing} missing"));
    }
    if ex.collapsed > 0 {
        w.push(format!("{} collapsed seed-comparisons", ex.collapsed));
    }
    if ex.unconverged > 0 {
        w.push(format!("{} unconverged seed-comparisons", ex.unconverged));
    }
    if ex.failed > 0 {
        w.push(format!("{} seed-comparisons lost to a failed cell", ex.failed));
    }
    if ex.vacuous > 0 {
        w.push(format!("{} seed-comparisons where the rule says nothing", ex.vacuous));
    }
    let outside = judged.iter().filter(|j| out_of_scope(j)).count();
    if outside > 0 {
        w.push(format!(
            "{outside} comparison(s) outside the rule's scope on every seed, not counted against the share testable"
        ));
    }
    if disagree > 0 {
        w.push(format!("{disagree} where seeds disagree"));
    }
    w.join(", ")
}

fn evaluate(spec: Spec, head: String, seeds: &BTreeMap<u64, Summary>, criteria: &Criteria) -> Claim {
    let judged: Vec<Judged> = spec.tests.iter().map(|t| judge(t, seeds, criteria)).collect();
    let tested = tested_of(&judged);
    let verdict = verdict_of(&judged);
    let mut why = why_of(&judged);
    let mut add = |w: String| {
        if !why.is_empty() {
            why.push_str(", ");
        }
        why.push_str(&w);
    };
    if verdict == Verdict::NoData && tested > 0 && !judged.iter().any(|j| j.outcome == Outcome::Missing) {
        add(format!(
            "{tested} of {} testable: more than {:.0}% needed",
            in_scope(&judged),
            TESTABLE_SHARE * 100.0
        ));
    }
    let on_one = judged
        .iter()
        .filter(|j| matches!(j.outcome, Outcome::Holds | Outcome::Fails) && j.seeds == 1)
        .count();
    if seeds.len() > 1 && on_one > 0 {
        add(format!("{on_one} judged on one seed of {}", seeds.len()));
    }
    let body: Vec<&str> = judged.iter().map(|j| j.text.as_str()).collect();
    let mean = |j: &Judged| j.margins.iter().sum::<f64>() / j.margins.len().max(1) as f64;
    let deciding = judged
        .iter()
        .find(|j| j.outcome == Outcome::Fails)
        .or_else(|| {
            judged
                .iter()
                .filter(|j| j.outcome == Outcome::Holds)
                .min_by(|a, b| mean(a).total_cmp(&mean(b)))
        })
        .or_else(|| judged.iter().find(|j| j.outcome != Outcome::Holds))
        .map_or(String::new(), |j| j.text.clone());
    Claim {
        id: spec.id,
        section: spec.section,
        quote: spec.quote,
        statement: spec.statement,
        verdict,
        tested,
        total: judged.len(),
        why,
        deciding,
        evidence: format!("{head}; {}", body.join("; ")),
        checks: body.iter().map(|s| s.to_string()).collect(),
        head,
    }
}

/// Every claim judged on per-seed summaries (all under one protocol) with `criteria`.
///
/// Dense reference: each seed's dense control cell under the protocol when there is one, else
/// its pretrained model's step-0 PSNR (the evidence says which).
pub fn judge_claims(seeds: &BTreeMap<u64, Summary>, criteria: &Criteria) -> Vec<Claim> {
    let (protocol, dense) = match seeds.values().next() {
        Some(s) => (
            s.protocol.name(),
            match s.dense() {
                Some((_, DenseSource::Control)) => "dense reference: the dense control",
                Some((_, DenseSource::Pretrained)) => "dense reference: the pretrained model at step 0",
                None => "no dense reference",
            },
        ),
        None => ("none", "no rows"),
    };
    let mut head = format!("protocol {protocol}; {dense}; seeds {}", seeds.len());
    if let Some(w) = criteria.white_db {
        head += &format!(
            "; collapsed below {:.2} dB (white {w:.2} + {})",
            w + criteria.collapse_margin_db,
            criteria.collapse_margin_db
        );
    }
    if let Some(r) = criteria.rule(seeds) {
        head += &format!(
            "; unconverged where the last half's trend gains more than {} dB and {SIGNIFICANCE} standard errors at the checkpoint noise {:.3} dB",
            r.material_db, r.noise_sd_db
        );
    }
    specs::specs()
        .into_iter()
        .map(|s| evaluate(s, head.clone(), seeds, criteria))
        .collect()
}

/// Convergence over a set of per-seed summaries: the checkpoint noise measured on them, the
/// rule it gives, and the retrained values still rising by it.
#[derive(Clone, Debug, PartialEq)]
pub struct Census {
    pub noise: Option<Noise>,
    pub rule: Rule,
    /// Retrained values with a trend (cells, CFP, the dense control), over all seeds.
    pub judged: usize,
    /// Those still rising: (seed, value, its trend).
    pub rising: Vec<(u64, Side, Trend)>,
}

/// The convergence census of `seeds` under the measured rule.
pub fn census(seeds: &BTreeMap<u64, Summary>) -> Census {
    let noise = Summary::noise(seeds.values());
    let rule = Rule::at(noise.map_or(0.0, |n| n.sd_db));
    let mut rising = Vec::new();
    let mut judged = 0;
    for (&seed, s) in seeds {
        for (&side, t) in &s.trends {
            judged += 1;
            if rule.rising(t) {
                rising.push((seed, side, *t));
            }
        }
    }
    Census {
        noise,
        rule,
        judged,
        rising,
    }
}

/// Every claim on the rows of all seeds, under `protocol`, judged with `criteria`.
pub fn claims_of_rows(rows: &[crate::replay::record::Row], protocol: Protocol, criteria: &Criteria) -> Vec<Claim> {
    judge_claims(&Summary::per_seed(rows, protocol), criteria)
}

/// Every claim judged on one summary (one seed, or seeds already averaged), nothing excluded:
/// the verdicts of the tables as they are.
pub fn all_claims(s: &Summary) -> Vec<Claim> {
    judge_claims(&BTreeMap::from([(0, s.clone())]), &Criteria::none())
}
