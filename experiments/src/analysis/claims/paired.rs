//! One comparison of a claim, judged seed by seed: is it testable, and does it hold?
//!
//! A comparison reads a few values ([`Side`]s) of the same seed's summary and turns them into
//! a margin (positive, or non-negative for an inclusive rule, when it holds). A seed takes no
//! part when a value is missing, when a compared value has collapsed (within
//! `collapse_margin_db` of the all-white image's PSNR on the same views), or when a retrained
//! value has not converged (its trend over the last half of retraining is still rising by
//! the noise-aware [`Rule`], at the checkpoint noise measured on the seeds judged). The seeds that remain are paired (every value from the same pretrained
//! model): the comparison holds when the margin has the rule's sign on every seed, or its
//! mean exceeds twice its standard error; it fails on the mirror rule; otherwise the seeds
//! disagree and the comparison is not testable.

use std::collections::BTreeMap;

use super::summary::{Side, Summary};
use crate::replay::convergence::Rule;

/// When a value can be judged at all.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Criteria {
    /// PSNR of the all-white image on the evaluated views; `None`: collapse is not judged.
    pub white_db: Option<f64>,
    /// A value below `white_db + collapse_margin_db` has collapsed.
    pub collapse_margin_db: f64,
    /// Whether and how a retrained value must have converged to be judged.
    pub converge: Converge,
}

/// How convergence is judged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Converge {
    /// Not judged.
    Off,
    /// The [`Rule`] at the checkpoint noise pooled over the summaries being judged.
    Measured,
    /// A given rule.
    At(Rule),
}

impl Criteria {
    /// The report's criteria: collapsed within 2 dB of white, unconverged by the noise-aware
    /// rule at the noise measured on the data judged.
    pub fn strict(white_db: Option<f64>) -> Self {
        Self {
            white_db,
            collapse_margin_db: 2.0,
            converge: Converge::Measured,
        }
    }

    /// Nothing excluded: every value with data is judged (the replay's verdicts before
    /// testability, and the paper's own tables as printed).
    pub fn none() -> Self {
        Self {
            white_db: None,
            collapse_margin_db: 2.0,
            converge: Converge::Off,
        }
    }

    /// Convergence judged by the measured rule, collapse not (the paper's own tables, whose
    /// all-white PSNR is not known).
    pub fn converge_only() -> Self {
        Self {
            converge: Converge::Measured,
            ..Self::none()
        }
    }

    /// The rule `seeds` are judged by, if convergence is judged. Measured noise that cannot be
    /// pooled (no curve with three points in its last half) leaves the material bar alone.
    pub fn rule(&self, seeds: &BTreeMap<u64, Summary>) -> Option<Rule> {
        match self.converge {
            Converge::Off => None,
            Converge::At(r) => Some(r),
            Converge::Measured => Some(Rule::at(Summary::noise(seeds.values()).map_or(0.0, |n| n.sd_db))),
        }
    }
}

/// A margin from a comparison's values (positive, or non-negative when inclusive, holds).
pub type Margin = Box<dyn Fn(&[f64]) -> f64>;
/// Whether a comparison's values let its rule say anything.
pub type Applies = Box<dyn Fn(&[f64]) -> bool>;

/// One comparison: which values, and the rule on them.
pub struct Test {
    pub label: String,
    pub sides: Vec<Side>,
    /// Sides whose collapse does not exclude a seed (a step-0 network destroyed by pruning is
    /// the effect a step-0 claim measures).
    pub collapse_ok: Vec<Side>,
    /// Sides not checked for convergence (the convergence claim itself reads unconverged cells).
    pub converge_ok: Vec<Side>,
    /// The margin from the sides' values, in order.
    pub margin: Margin,
    /// A margin of exactly 0 holds (a "within" rule).
    pub inclusive: bool,
    /// Seeds on which the rule can say something at all (e.g. there was something to
    /// recover), with what the others lack; `None`: every seed.
    pub only_if: Option<(Applies, &'static str)>,
    /// The margin reads, for each side, whether the convergence rule says it is still rising
    /// (1) or not (0), not its PSNR; no side is then excluded as unconverged (the
    /// convergence claim counts unconverged cells against itself).
    pub reads_rising: bool,
}

impl Test {
    /// A comparison of `sides` by `margin`, every side checked for collapse and convergence.
    pub fn new(label: impl Into<String>, sides: Vec<Side>, margin: impl Fn(&[f64]) -> f64 + 'static) -> Self {
        Self {
            label: label.into(),
            sides,
            collapse_ok: Vec::new(),
            converge_ok: Vec::new(),
            margin: Box::new(margin),
            inclusive: false,
            only_if: None,
            reads_rising: false,
        }
    }

    /// The margin reads whether each side is still rising by the convergence rule (1 or 0).
    pub fn reads_rising(mut self) -> Self {
        self.reads_rising = true;
        self
    }

    /// The rule says nothing on seeds where `pred` is false (they lack `what`).
    pub fn only_if(mut self, pred: impl Fn(&[f64]) -> bool + 'static, what: &'static str) -> Self {
        self.only_if = Some((Box::new(pred), what));
        self
    }

    /// The same rule, holding at a margin of 0.
    pub fn inclusive(mut self) -> Self {
        self.inclusive = true;
        self
    }

    /// `sides` may have collapsed without excluding the seed.
    pub fn collapse_ok(mut self, sides: &[Side]) -> Self {
        self.collapse_ok.extend_from_slice(sides);
        self
    }

    /// `sides` are not checked for convergence.
    pub fn converge_ok(mut self, sides: &[Side]) -> Self {
        self.converge_ok.extend_from_slice(sides);
        self
    }
}

/// How a comparison came out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Holds,
    Fails,
    /// No seed has every value: the cells were not run.
    Missing,
    /// Values exist but no verdict could be drawn: collapsed, unconverged, or seeds disagree.
    Untestable,
}

/// Seeds left out of a comparison, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Excluded {
    pub missing: usize,
    pub collapsed: usize,
    pub unconverged: usize,
    /// Seeds where the rule says nothing ([`Test::only_if`]).
    pub vacuous: usize,
    /// Seeds that lost a compared value to a cell that collapsed or diverged in training.
    pub failed: usize,
}

/// A judged comparison.
#[derive(Clone, Debug, PartialEq)]
pub struct Judged {
    pub outcome: Outcome,
    /// Seeds that took part.
    pub seeds: usize,
    pub excluded: Excluded,
    /// Seeds took part but their margins disagree in sign within two standard errors.
    pub disagree: bool,
    /// Per-side means over the seeds that took part (or over all seeds with data when none did).
    pub means: Vec<f64>,
    /// Per-seed margins of the seeds that took part.
    pub margins: Vec<f64>,
    /// One line: label, values, margins, outcome and why.
    pub text: String,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The standard error of the mean of `v` (sample std / sqrt(n)); `None` below two values.
fn standard_error(v: &[f64]) -> Option<f64> {
    (v.len() >= 2).then(|| {
        let m = mean(v);
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        (var / v.len() as f64).sqrt()
    })
}

/// Judges `test` on every seed's summary under `criteria`.
pub fn judge(test: &Test, seeds: &BTreeMap<u64, Summary>, criteria: &Criteria) -> Judged {
    let mut ex = Excluded::default();
    let (mut used, mut seen): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (Vec::new(), Vec::new());
    let mut margins = Vec::new();
    let rule = criteria.rule(seeds);
    // A test that reads the rule itself: where the criteria leave convergence unjudged, it
    // is still read at the measured checkpoint noise.
    let rising_rule = test
        .reads_rising
        .then(|| rule.unwrap_or_else(|| Rule::at(Summary::noise(seeds.values()).map_or(0.0, |n| n.sd_db))));
    for s in seeds.values() {
        let Some(vals) = test
            .sides
            .iter()
            .map(|&side| s.value(side))
            .collect::<Option<Vec<f64>>>()
        else {
            if test.sides.iter().any(|&side| s.value(side).is_none() && s.lost(side)) {
                ex.failed += 1;
            } else {
                ex.missing += 1;
            }
            continue;
        };
        seen.push(vals.clone());
        let collapsed = criteria.white_db.is_some_and(|w| {
            test.sides
                .iter()
                .zip(&vals)
                .any(|(side, &v)| !test.collapse_ok.contains(side) && v < w + criteria.collapse_margin_db)
        });
        if collapsed {
            ex.collapsed += 1;
            continue;
        }
        let vals = if let Some(r) = rising_rule {
            // A cell's last checkpoint is read through the cell's trend (it has a value
            // under every protocol, so the claim does not need a protocol's pick).
            let cell = |side: Side| match side {
                Side::Last(m, n, p) => Side::Cell(m, n, p),
                other => other,
            };
            test.sides
                .iter()
                .map(|&side| if s.rising(cell(side), &r) { 1.0 } else { 0.0 })
                .collect()
        } else {
            vals
        };
        let unconverged = !test.reads_rising
            && rule.is_some_and(|r| {
                test.sides
                    .iter()
                    .any(|&side| !test.converge_ok.contains(&side) && s.rising(side, &r))
            });
        if unconverged {
            ex.unconverged += 1;
            continue;
        }
        if test.only_if.as_ref().is_some_and(|(pred, _)| !pred(&vals)) {
            ex.vacuous += 1;
            continue;
        }
        margins.push((test.margin)(&vals));
        used.push(vals);
    }
    let holds = |m: f64| if test.inclusive { m >= 0.0 } else { m > 0.0 };
    let fails = |m: f64| if test.inclusive { m < 0.0 } else { m <= 0.0 };
    let se = standard_error(&margins);
    let m = mean(&margins);
    let (outcome, disagree) = if margins.is_empty() {
        let o = if ex.collapsed + ex.unconverged + ex.vacuous + ex.failed == 0 {
            Outcome::Missing
        } else {
            Outcome::Untestable
        };
        (o, false)
    } else if margins.iter().all(|&x| holds(x)) || se.is_some_and(|se| m > 2.0 * se) {
        (Outcome::Holds, false)
    } else if margins.iter().all(|&x| fails(x)) || se.is_some_and(|se| m < -2.0 * se) {
        (Outcome::Fails, false)
    } else {
        (Outcome::Untestable, true)
    };
    let pick = if used.is_empty() { &seen } else { &used };
    let means: Vec<f64> = (0..test.sides.len())
        .map(|i| mean(&pick.iter().map(|v| v[i]).collect::<Vec<_>>()))
        .collect();
    let text = describe(test, outcome, &means, &margins, pick.len(), &ex, disagree);
    Judged {
        outcome,
        seeds: margins.len(),
        excluded: ex,
        disagree,
        means,
        margins,
        text,
    }
}

fn describe(
    test: &Test,
    outcome: Outcome,
    means: &[f64],
    margins: &[f64],
    n_shown: usize,
    ex: &Excluded,
    disagree: bool,
) -> String {
    if outcome == Outcome::Missing {
        return format!("{}: missing", test.label);
    }
    // Many values (an aggregate over cells) are not listed one by one.
    let values: Vec<String> = if test.sides.len() > 4 {
        vec![format!("{} values", test.sides.len())]
    } else {
        test.sides
            .iter()
            .zip(means)
            .map(|(s, v)| format!("{} {v:.2}", s.name()))
            .collect()
    };
    let over = if n_shown > 1 {
        format!(" (mean of {n_shown} seeds)")
    } else {
        String::new()
    };
    let mut t = format!("{}: {}{over}", test.label, values.join(", "));
    if !margins.is_empty() {
        let per: Vec<String> = margins.iter().map(|m| format!("{m:+.2}")).collect();
        let _ = std::fmt::Write::write_fmt(&mut t, format_args!("; margin {}", per.join(" ")));
    }
    let mut why = Vec::new();
    if ex.collapsed > 0 {
        why.push(format!("{} seed(s) collapsed", ex.collapsed));
    }
    if ex.unconverged > 0 {
        why.push(format!("{} seed(s) unconverged", ex.unconverged));
    }
    if ex.failed > 0 {
        why.push(format!("{} seed(s) lost to a failed cell", ex.failed));
    }
    if ex.vacuous > 0 {
        let what = test.only_if.as_ref().map_or("", |(_, w)| w);
        why.push(format!("{} seed(s) with {what}", ex.vacuous));
    }
    if ex.missing > 0 && outcome != Outcome::Missing {
        why.push(format!("{} seed(s) lack these cells", ex.missing));
    }
    if disagree {
        why.push("seeds disagree".into());
    }
    let verdict = match outcome {
        Outcome::Holds => "ok",
        Outcome::Fails => "FAILS",
        Outcome::Untestable => "not testable",
        Outcome::Missing => "missing",
    };
    if why.is_empty() {
        format!("{t} ({verdict})")
    } else {
        format!("{t} ({verdict}; {})", why.join(", "))
    }
}
