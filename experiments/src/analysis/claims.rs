//! The paper's claims, judged PASS / FAIL / NO DATA from measured data.
//!
//! Each claim is a conjunction of comparisons. It fails as soon as one comparison that has
//! data fails; it passes only if every comparison has data and holds; otherwise it has no
//! data. The evidence lists every comparison with its numbers (dB, 2 decimals).

mod stability;
mod summary;

pub use stability::{per_seed_values, spread, stability, Spread, Stability};
pub use summary::{curves, percent, select, CellKey, Curve, CurvePoint, DenseSource, Protocol, Summary, SPARSITY_TOL};

use crate::replay::record::{Method, Network};

/// Sparsities (%) from which the coarse network should be the more tolerant (claim a).
pub const TOLERANCE_LEVELS: [u32; 4] = [70, 80, 90, 95];
/// Sparsities (%) at which iterative should beat one-shot (claim b).
pub const HIGH_LEVELS: [u32; 2] = [90, 95];
/// All the paper's sparsities (%), for the step-0 drops (claim c).
pub const ALL_LEVELS: [u32; 6] = [50, 60, 70, 80, 90, 95];
/// Claim c: the fine network's step-0 drop must exceed this multiple of the coarse one's.
pub const DROP_RATIO: f64 = 2.0;
/// Claim d: coarse at 95% iterative within this many dB of dense.
pub const COARSE95_MARGIN_DB: f64 = 3.0;
/// Claim e: CFP within this many dB of dense.
pub const CFP_MARGIN_DB: f64 = 0.5;
/// CFP's targets (coarse %, fine %).
pub const CFP_PCT: (u32, u32) = (90, 50);

/// Outcome of a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Pass,
    Fail,
    /// A comparison the claim needs has no data, and none of those with data fails.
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
    /// `a`, `b-coarse`, `b-fine`, `c`, `d`, `e`.
    pub id: &'static str,
    /// The claim with its exact rule.
    pub statement: String,
    pub verdict: Verdict,
    /// The protocol, then every comparison with its numbers.
    pub evidence: String,
}

/// One comparison of a claim: `None` when a value is missing.
struct Check {
    holds: Option<bool>,
    text: String,
}

impl Check {
    fn new(label: String, values: Option<(String, bool)>) -> Self {
        match values {
            Some((text, holds)) => Self {
                holds: Some(holds),
                text: format!("{label}: {text} ({})", if holds { "ok" } else { "FAILS" }),
            },
            None => Self {
                holds: None,
                text: format!("{label}: missing"),
            },
        }
    }
}

fn claim(id: &'static str, statement: String, s: &Summary, checks: Vec<Check>) -> Claim {
    claim_with(id, statement, format!("protocol {}", s.protocol.name()), checks)
}

/// A claim whose evidence starts with `head`, then lists `checks`.
fn claim_with(id: &'static str, statement: String, head: String, checks: Vec<Check>) -> Claim {
    let verdict = if checks.iter().any(|c| c.holds == Some(false)) {
        Verdict::Fail
    } else if !checks.is_empty() && checks.iter().all(|c| c.holds == Some(true)) {
        Verdict::Pass
    } else {
        Verdict::NoData
    };
    let body: Vec<String> = checks.into_iter().map(|c| c.text).collect();
    Claim {
        id,
        statement,
        verdict,
        evidence: format!("{head}; {}", body.join("; ")),
    }
}

fn dense_text(s: &Summary) -> Option<(f64, String)> {
    s.dense().map(|(v, src)| {
        let what = match src {
            DenseSource::Control => "dense control",
            DenseSource::Pretrained => "dense (pretrained, step 0)",
        };
        (v, format!("{what} {v:.2}"))
    })
}

/// (a) The coarse network is more tolerant than the fine: at every sparsity from 70% up, for
/// both methods, PSNR(coarse) > PSNR(fine).
pub fn coarse_more_tolerant(s: &Summary) -> Claim {
    let mut checks = Vec::new();
    for m in [Method::OneShot, Method::Iterative] {
        for &p in &TOLERANCE_LEVELS {
            let v = s.psnr(m, Network::Coarse, p).zip(s.psnr(m, Network::Fine, p));
            let label = format!("{} {p}%", m.name());
            checks.push(Check::new(
                label,
                v.map(|(c, f)| (format!("coarse {c:.2} vs fine {f:.2}"), c > f)),
            ));
        }
    }
    let statement = "the coarse network is more tolerant than the fine: PSNR(coarse) > PSNR(fine) at 70, 80, 90 and 95%, for one-shot and for iterative";
    claim("a", statement.into(), s, checks)
}

/// (b) Iterative beats one-shot on `network` at 90% and 95%: PSNR(iterative) > PSNR(one-shot).
pub fn iterative_beats_one_shot(s: &Summary, network: Network) -> Claim {
    let checks = HIGH_LEVELS
        .iter()
        .map(|&p| {
            let v = s
                .psnr(Method::Iterative, network, p)
                .zip(s.psnr(Method::OneShot, network, p));
            Check::new(
                format!("{p}%"),
                v.map(|(i, o)| (format!("iterative {i:.2} vs one-shot {o:.2}"), i > o)),
            )
        })
        .collect();
    let (id, n) = match network {
        Network::Coarse => ("b-coarse", "coarse"),
        _ => ("b-fine", "fine"),
    };
    let statement =
        format!("iterative beats one-shot on the {n} network: PSNR(iterative) > PSNR(one-shot) at 90% and at 95%");
    claim(id, statement, s, checks)
}

/// (c) Right after one-shot pruning the fine network loses far more than the coarse: at every
/// sparsity, (pretrained - step0(fine)) > 2 x (pretrained - step0(coarse)).
pub fn fine_drops_more_at_step0(s: &Summary) -> Claim {
    let checks = ALL_LEVELS
        .iter()
        .map(|&p| {
            let v = s
                .pretrained
                .zip(s.step0.get(&(Network::Fine, p)))
                .zip(s.step0.get(&(Network::Coarse, p)));
            Check::new(
                format!("{p}%"),
                v.map(|((pre, &f), &c)| {
                    let (df, dc) = (pre - f, pre - c);
                    (
                        format!(
                            "fine drop {df:.2} vs coarse drop {dc:.2} (x{DROP_RATIO} = {:.2})",
                            DROP_RATIO * dc
                        ),
                        df > DROP_RATIO * dc,
                    )
                }),
            )
        })
        .collect();
    let statement = format!(
        "one-shot pruning costs the fine network far more PSNR at step 0 (before retraining) than the coarse: \
         drop = pretrained PSNR - step-0 PSNR, and drop(fine) > {DROP_RATIO} x drop(coarse) at 50, 60, 70, 80, 90 and 95%"
    );
    // Step 0 precedes any checkpoint selection: no protocol applies.
    let head = s
        .pretrained
        .map_or("pretrained missing".into(), |p| format!("pretrained {p:.2}"));
    claim_with("c", statement, head, checks)
}

/// (d) Coarse at 95% iterative stays within 3 dB of dense: dense - PSNR <= 3.
pub fn coarse95_near_dense(s: &Summary) -> Claim {
    let v = dense_text(s).zip(s.psnr(Method::Iterative, Network::Coarse, 95));
    let check = Check::new(
        "iterative coarse 95%".into(),
        v.map(|((d, dt), c)| (format!("{c:.2} vs {dt}, gap {:.2}", d - c), d - c <= COARSE95_MARGIN_DB)),
    );
    let statement = format!(
        "coarse at 95% iterative stays within {COARSE95_MARGIN_DB} dB of dense: dense - PSNR <= {COARSE95_MARGIN_DB}"
    );
    claim("d", statement, s, vec![check])
}

/// (e) CFP (90% coarse + 50% fine, iterative) stays within 0.5 dB of dense: dense - PSNR <= 0.5.
pub fn cfp_near_dense(s: &Summary) -> Claim {
    let v = dense_text(s).zip(s.cfp.get(&CFP_PCT).copied());
    let check = Check::new(
        "CFP 90/50".into(),
        v.map(|((d, dt), c)| (format!("{c:.2} vs {dt}, gap {:.2}", d - c), d - c <= CFP_MARGIN_DB)),
    );
    let statement = format!("CFP (90% coarse + 50% fine, iterative) stays within {CFP_MARGIN_DB} dB of dense: dense - PSNR <= {CFP_MARGIN_DB}");
    claim("e", statement, s, vec![check])
}

/// Every claim, in the order a, b-coarse, b-fine, c, d, e.
///
/// Dense reference of d and e: the dense control cell under the same protocol when there is
/// one, else the pretrained model's step-0 PSNR (the evidence says which).
pub fn all_claims(s: &Summary) -> Vec<Claim> {
    vec![
        coarse_more_tolerant(s),
        iterative_beats_one_shot(s, Network::Coarse),
        iterative_beats_one_shot(s, Network::Fine),
        fine_drops_more_at_step0(s),
        coarse95_near_dense(s),
        cfp_near_dense(s),
    ]
}
