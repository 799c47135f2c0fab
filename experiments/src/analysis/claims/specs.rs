//! The paper's claims in its words, each a list of comparisons with thresholds derived from
//! the paper's own numbers (see the constants in the parent module).

use super::*;

/// (a) The coarse network is more tolerant than the fine: at every sparsity from 70% up, for
/// both methods, PSNR(coarse) > PSNR(fine).
fn coarse_more_tolerant() -> Spec {
    let mut tests = Vec::new();
    for m in [Method::OneShot, Method::Iterative] {
        for &p in &TOLERANCE_LEVELS {
            tests.push(Test::new(
                format!("{} {p}%", m.name()),
                vec![Side::Cell(m, Network::Coarse, p), Side::Cell(m, Network::Fine, p)],
                |v| v[0] - v[1],
            ));
        }
    }
    Spec {
        id: "a",
        section: "§4.3",
        quote: "NeRF's coarse network is much more tolerant to pruning than its fine counterpart",
        statement: "PSNR(coarse) > PSNR(fine) at 70, 80, 90 and 95%, for one-shot and for iterative".into(),
        tests,
    }
}

/// (b) Iterative beats one-shot on `network` at 90% and 95%.
fn iterative_beats_one_shot(network: Network) -> Spec {
    let tests = HIGH_LEVELS
        .iter()
        .map(|&p| {
            Test::new(
                format!("{p}%"),
                vec![
                    Side::Cell(Method::Iterative, network, p),
                    Side::Cell(Method::OneShot, network, p),
                ],
                |v| v[0] - v[1],
            )
        })
        .collect();
    let (id, n) = match network {
        Network::Coarse => ("b-coarse", "coarse"),
        _ => ("b-fine", "fine"),
    };
    Spec {
        id,
        section: "§4.4",
        quote: "iterative pruning is typically better than one-shot pruning, particularly when a significant portion of the parameters are pruned, such as 90% or 95%",
        statement: format!("on the {n} network, PSNR(iterative) > PSNR(one-shot) at 90% and at 95%"),
        tests,
    }
}

/// (b-low) At 50% iterative is no better than one-shot, on both networks.
fn iterative_marginal_at_low() -> Spec {
    let tests = [Network::Coarse, Network::Fine]
        .into_iter()
        .map(|n| {
            Test::new(
                format!("{} 50%", n.name()),
                vec![Side::Cell(Method::Iterative, n, 50), Side::Cell(Method::OneShot, n, 50)],
                |v| LOW_GAIN_DB - (v[0] - v[1]),
            )
            .inclusive()
        })
        .collect();
    Spec {
        id: "b-low",
        section: "§4.4",
        quote: "when the sparsity level is low, the difference is marginal, if at all",
        statement: format!("at 50%, PSNR(iterative) - PSNR(one-shot) <= {LOW_GAIN_DB} dB on each network"),
        tests,
    }
}

/// (c) Right after one-shot pruning the fine network loses far more than the coarse.
fn fine_drops_more_at_step0() -> Spec {
    let tests = ALL_LEVELS
        .iter()
        .map(|&p| {
            let fine = Side::Step0(Network::Fine, p);
            Test::new(
                format!("{p}%"),
                vec![Side::Pretrained, fine, Side::Step0(Network::Coarse, p)],
                |v| (v[0] - v[1]) - DROP_RATIO * (v[0] - v[2]),
            )
            .collapse_ok(&[fine])
        })
        .collect();
    Spec {
        id: "c",
        section: "§4.3, Fig. 7",
        quote: "comparing the four images before any retraining clearly demonstrates that the fine network is less tolerant to pruning than its coarse counterpart",
        statement: format!(
            "drop = pretrained PSNR - step-0 PSNR (one-shot, before retraining); drop(fine) > {DROP_RATIO} x drop(coarse) at 50, 60, 70, 80, 90 and 95% (a collapsed fine network at step 0 is the effect, not excluded)"
        ),
        tests,
    }
}

/// `reference - pruned <= ratio x (pretrained - coarse one-shot pct% before retraining)`: what
/// pruning costs once retrained, as a share of what pruning the coarse network cost before;
/// nothing said where that drop is under [`COARSE_DROP_MIN_DB`] (d and e).
fn share_of_coarse_drop(label: &str, reference: Side, pruned: Side, pct: u32, ratio: f64) -> Test {
    let step0 = Side::Step0(Network::Coarse, pct);
    Test::new(label, vec![reference, pruned, Side::Pretrained, step0], move |v| {
        ratio * (v[2] - v[3]) - (v[0] - v[1])
    })
    .inclusive()
    .collapse_ok(&[step0])
    .only_if(
        |v| v[2] - v[3] >= COARSE_DROP_MIN_DB,
        "pruning cost the coarse network under 1 dB",
    )
}

/// (d) Coarse at 95% iterative keeps all but a small share of what pruning cost it before
/// retraining (a share, so the rule scales with how much the coarse network matters).
fn coarse95_near_dense() -> Spec {
    Spec {
        id: "d",
        section: "§4.3",
        quote: "Even when 95% of the parameters are pruned, the iterative pruning method still yields a maximum PSNR value of above 34",
        statement: format!(
            "dense - PSNR(coarse, 95%, iterative) <= {COARSE95_GAP_RATIO} x (pretrained - coarse one-shot 95% before retraining), where that drop is at least {COARSE_DROP_MIN_DB} dB (the paper: 2.73 <= 0.3 x 10.33)"
        ),
        tests: vec![share_of_coarse_drop(
            "iterative coarse 95%",
            Side::Dense,
            Side::Cell(Method::Iterative, Network::Coarse, 95),
            95,
            COARSE95_GAP_RATIO,
        )],
    }
}

/// (knee) The fine network holds up to 60% and falls far from 80%.
fn fine_knee() -> Spec {
    let tests = [Method::OneShot, Method::Iterative]
        .into_iter()
        .map(|m| {
            Test::new(
                m.name(),
                vec![
                    Side::Dense,
                    Side::Cell(m, Network::Fine, 60),
                    Side::Cell(m, Network::Fine, 80),
                ],
                |v| (v[0] - v[2]) - KNEE_RATIO * (v[0] - v[1]),
            )
        })
        .collect();
    Spec {
        id: "knee",
        section: "§4.3",
        quote: "for the fine network, the generation quality is good only when 60% or less of the parameters are pruned [...] When more parameters are pruned, the maximum PSNR value quickly decreases",
        statement: format!(
            "loss = dense - PSNR(fine); loss at 80% > {KNEE_RATIO} x loss at 60%, for each method"
        ),
        tests,
    }
}

/// (recovery) Most of what retraining recovers comes in its first 5k steps.
fn early_recovery() -> Spec {
    let mut tests = Vec::new();
    for n in [Network::Coarse, Network::Fine] {
        for p in [50, 60] {
            let (s0, at5) = (
                Side::Step0(n, p),
                Side::At(Method::OneShot, n, p, crate::replay::paper::PAPER_CHECKPOINT_EVERY),
            );
            tests.push(
                Test::new(
                    format!("{} {p}%", n.name()),
                    vec![s0, at5, Side::Cell(Method::OneShot, n, p)],
                    |v| (v[1] - v[0]) - RECOVERY_FRACTION * (v[2] - v[0]),
                )
                .inclusive()
                .collapse_ok(&[s0, at5])
                .only_if(|v| v[2] - v[0] >= RECOVERY_MIN_DB, "less than 1 dB to recover"),
            );
        }
    }
    Spec {
        id: "recovery",
        section: "§4.3",
        quote: "it increases significantly to 33.79 after only 5,000 steps of retraining",
        statement: format!(
            "one-shot at 50% and 60%, each network, where pruning cost at least {RECOVERY_MIN_DB} dB: PSNR(5k) - PSNR(0) >= {RECOVERY_FRACTION} x (PSNR - PSNR(0))"
        ),
        tests,
    }
}

/// (converge) One-shot cells have converged 10k steps before the end of retraining: most of
/// them are not still rising by the convergence rule, whose trend spans the last half of
/// retraining (the paper's last 10k of 20k steps).
fn converged_by_10k() -> Spec {
    let sides: Vec<Side> = [Network::Coarse, Network::Fine]
        .into_iter()
        .flat_map(|n| ALL_LEVELS.iter().map(move |&p| Side::Last(Method::OneShot, n, p)))
        .collect();
    let all = sides.clone();
    let test = Test::new("one-shot cells still rising (share)", sides, |v| {
        CONVERGED_SHARE - v.iter().sum::<f64>() / v.len() as f64
    })
    .reads_rising()
    .collapse_ok(&all);
    Spec {
        id: "converge",
        section: "Appendix",
        quote: "the network typically converges 10,000 steps before the end of retraining",
        statement: format!(
            "of the 12 one-shot cells, fewer than {:.0}% are still rising by the convergence rule over the last half of retraining (the paper's 10k to 20k steps)",
            100.0 * CONVERGED_SHARE
        ),
        tests: vec![test],
    }
}

/// (e) CFP: coarse 90% on top of fine 50% costs (almost) nothing.
fn cfp_near_fine50() -> Spec {
    let (c, f) = CFP_PCT;
    Spec {
        id: "e",
        section: "§4.5",
        quote: "the images before and after pruning are nearly identical",
        statement: format!(
            "PSNR(fine {f}%, iterative) - PSNR(CFP {c}/{f}, iterative) <= {CFP_COST_RATIO} x (pretrained - coarse one-shot {c}% before retraining), where that drop is at least {COARSE_DROP_MIN_DB} dB: pruning the coarse network {c}% on top costs at most that share of what pruning it costs untrained (the paper prints no CFP PSNR; coarse {c}% iterative alone keeps 0.18 of it)"
        ),
        tests: vec![share_of_coarse_drop(
            "CFP against fine alone",
            Side::Cell(Method::Iterative, Network::Fine, f),
            Side::Cfp(c, f),
            c,
            CFP_COST_RATIO,
        )],
    }
}

/// The paper's claims, in the order the report lists them.
pub(super) fn specs() -> Vec<Spec> {
    vec![
        coarse_more_tolerant(),
        iterative_beats_one_shot(Network::Coarse),
        iterative_beats_one_shot(Network::Fine),
        iterative_marginal_at_low(),
        fine_drops_more_at_step0(),
        coarse95_near_dense(),
        fine_knee(),
        early_recovery(),
        converged_by_10k(),
        cfp_near_fine50(),
    ]
}
