//! The paper's numbers as data, the selection protocols, and the claim checks on hand-made
//! tables that pass and fail each claim.

use experiments::analysis::claims::{
    all_claims, curves, per_seed_values, spread, stability, DenseSource, Protocol, Summary, Verdict,
};
use experiments::replay::paper::{
    derived_table1, paper_as_rows, paper_rows, paper_table, paper_table1, PAPER_DENSE_PSNR,
};
use experiments::replay::record::{Method, Network, Row, Status, Table};

/// A row of a hand-made cell; fields the claims do not read are zero.
#[allow(clippy::too_many_arguments)]
fn row(
    table: &str,
    network: Network,
    method: Method,
    targets: (f64, f64),
    seed: u64,
    step: usize,
    sparsity: (f64, f64),
    test: f64,
    val: f64,
) -> Row {
    Row {
        cell: format!(
            "{table}-{}-{}-{}-{}-s{seed}",
            network.name(),
            method.name(),
            targets.0,
            targets.1
        ),
        table: table.parse().unwrap(),
        network,
        method,
        target_coarse: targets.0,
        target_fine: targets.1,
        seed,
        step,
        paper_step: step,
        sparsity_coarse: sparsity.0,
        sparsity_fine: sparsity.1,
        nonzero_params: 0,
        removed_frac: (sparsity.0 + sparsity.1) / 2.0,
        nonzero_macs_per_ray: 0,
        psnr_test: test,
        psnr_val: val,
        ssim_test: 0.0,
        wall_s: 0.0,
        status: Default::default(),
    }
}

const DENSE: f64 = 37.0;

/// A single-network cell at checkpoints 0, 5k, 10k. One-shot: pruned throughout, PSNR
/// `step0` then `fin` at 5k and 10k. Iterative: dense 37 at step 0, half pruned at 5k with
/// 37.5 (above `fin`, so a protocol counting it would be caught), `fin` at 10k.
fn cell(network: Network, method: Method, pct: u32, step0: f64, fin: f64) -> Vec<Row> {
    let s = pct as f64 / 100.0;
    let t = |x: f64| {
        if network == Network::Coarse {
            (x, 0.0)
        } else {
            (0.0, x)
        }
    };
    let table = experiments::replay::paper::appendix_table(method, network).unwrap();
    let r = |step, sp, v| row(table, network, method, t(s), 0, step, t(sp), v, v);
    match method {
        Method::OneShot => vec![r(0, s, step0), r(5000, s, fin), r(10000, s, fin)],
        Method::Iterative => vec![r(0, 0.0, DENSE), r(5000, s / 2.0, 37.5), r(10000, s, fin)],
    }
}

/// The values a world is built from: per (method, network), PSNR at every level.
struct World {
    one_shot_coarse: [f64; 6],
    one_shot_fine: [f64; 6],
    iterative_coarse: [f64; 6],
    iterative_fine: [f64; 6],
    step0_coarse: [f64; 6],
    step0_fine: [f64; 6],
    cfp: f64,
}

const LEVELS: [u32; 6] = [50, 60, 70, 80, 90, 95];

/// A world where every claim holds: coarse 36 > fine (35, 35, 32, 30, 30, 30: a knee between
/// 60% and 80%), iterative +0.5 over one-shot from 60% (+0.2 and +0.25 at 50%: marginal),
/// step-0 drops 2 (coarse) vs 8 (fine) from 37 (below the final fine PSNRs, so the one-shot
/// fine max is its final), coarse 95% iterative 36.5 (gap 0.5 <= 0.3 x 2), CFP 36.8 (above
/// fine-50% iterative 35.25).
fn passing() -> World {
    World {
        one_shot_coarse: [36.0; 6],
        one_shot_fine: [35.0, 35.0, 32.0, 30.0, 30.0, 30.0],
        iterative_coarse: [36.2, 36.5, 36.5, 36.5, 36.5, 36.5],
        iterative_fine: [35.25, 35.5, 32.5, 30.5, 30.5, 30.5],
        step0_coarse: [35.0; 6],
        step0_fine: [29.0; 6],
        cfp: 36.8,
    }
}

fn rows_of(w: &World) -> Vec<Row> {
    let mut rows = Vec::new();
    for (i, &p) in LEVELS.iter().enumerate() {
        rows.extend(cell(
            Network::Coarse,
            Method::OneShot,
            p,
            w.step0_coarse[i],
            w.one_shot_coarse[i],
        ));
        rows.extend(cell(
            Network::Fine,
            Method::OneShot,
            p,
            w.step0_fine[i],
            w.one_shot_fine[i],
        ));
        rows.extend(cell(Network::Coarse, Method::Iterative, p, 0.0, w.iterative_coarse[i]));
        rows.extend(cell(Network::Fine, Method::Iterative, p, 0.0, w.iterative_fine[i]));
    }
    let both = |table: &str, tg: (f64, f64), step, sp: f64, v| {
        row(
            table,
            Network::Both,
            Method::Iterative,
            tg,
            0,
            step,
            (tg.0 * sp, tg.1 * sp),
            v,
            v,
        )
    };
    for (step, sp) in [(0, 0.0), (5000, 0.5), (10000, 1.0)] {
        rows.push(both("dense", (0.0, 0.0), step, sp, DENSE));
        rows.push(both("CFP", (0.9, 0.5), step, sp, if step == 0 { DENSE } else { w.cfp }));
    }
    rows
}

fn verdicts(rows: &[Row], protocol: Protocol) -> Vec<(&'static str, Verdict)> {
    all_claims(&Summary::from_rows(rows, protocol))
        .into_iter()
        .map(|c| (c.id, c.verdict))
        .collect()
}

/// The verdicts when exactly the claims in `failing` fail.
fn expect_failing(failing: &[&str]) -> Vec<(&'static str, Verdict)> {
    [
        "a", "b-coarse", "b-fine", "b-low", "c", "d", "knee", "recovery", "converge", "e",
    ]
    .into_iter()
    .map(|id| {
        (
            id,
            if failing.contains(&id) {
                Verdict::Fail
            } else {
                Verdict::Pass
            },
        )
    })
    .collect()
}

#[test]
fn paper_csv_holds_every_printed_cell() {
    // 1 dense + 24 (Table 1) + 2 x 6 x 5 (A1, A2) + 2 x 6 x 7 (A3, A4) = 169.
    assert_eq!(paper_rows().len(), 169);
    for (t, n) in [("dense", 1), ("1", 24), ("A1", 30), ("A2", 30), ("A3", 42), ("A4", 42)] {
        assert_eq!(paper_table(t).len(), n, "table {t}");
    }
    // Spot checks against the paper's text: Table A2 95% at step 0 is 5.53; A1 90% at 15k is 34.79.
    let find = |t: &str, s: f64, step| {
        paper_table(t)
            .into_iter()
            .find(|r| (r.sparsity - s).abs() < 1e-9 && r.step == Some(step))
            .unwrap()
            .psnr
    };
    assert_eq!(find("A2", 0.95, 0), 5.53);
    assert_eq!(find("A1", 0.9, 15000), 34.79);
}

#[test]
fn iterative_tables_start_at_the_dense_psnr() {
    // Appendix: "step 0 always has the same PSNR value, 37.02".
    let step0: Vec<f64> = ["A3", "A4"]
        .iter()
        .flat_map(|t| paper_table(t))
        .filter(|r| r.step == Some(0))
        .map(|r| r.psnr)
        .collect();
    assert_eq!(step0.len(), 12);
    assert!(step0.iter().all(|&v| v == PAPER_DENSE_PSNR));
    assert_eq!(paper_table("dense")[0].psnr, PAPER_DENSE_PSNR);
}

#[test]
fn table1_is_the_max_after_pruning_of_tables_a1_to_a4_but_one_typo() {
    let (printed, derived) = (paper_table1(), derived_table1());
    let mut differ = Vec::new();
    for ((s, p), (s2, d)) in printed.iter().zip(&derived) {
        assert_eq!(s, s2);
        for j in 0..4 {
            assert!(p[j].is_finite() && d[j].is_finite());
            if p[j] != d[j] {
                differ.push((*s, j, p[j], d[j]));
            }
        }
    }
    // The one inconsistency of the paper: Table 1 iterative fine 70% prints 32.32, Table A4's
    // row after pruning (10k..30k: 24.19 32.01 31.87 32.00 33.32) peaks at 33.32.
    assert_eq!(differ, vec![(0.7, 3, 32.32, 33.32)]);
}

#[test]
fn summary_of_the_paper_rows_reproduces_table1() {
    let s = Summary::from_rows(&paper_as_rows(), Protocol::MaxOverCheckpoints);
    let ours = s.table1();
    for ((_, o), (_, d)) in ours.iter().zip(derived_table1()) {
        for j in 0..4 {
            assert_eq!(o[j], Some(d[j]));
        }
    }
    assert_eq!(s.pretrained, Some(PAPER_DENSE_PSNR));
    assert_eq!(s.dense(), Some((PAPER_DENSE_PSNR, DenseSource::Pretrained)));
    // Final = the last column of each table: A3 50% ends at 36.57, A2 95% at 19.05.
    let f = Summary::from_rows(&paper_as_rows(), Protocol::Final);
    assert_eq!(f.psnr(Method::Iterative, Network::Coarse, 50), Some(36.57));
    assert_eq!(f.psnr(Method::OneShot, Network::Fine, 95), Some(19.05));
}

#[test]
fn the_paper_passes_its_own_claims_a_to_d_and_states_no_cfp_psnr() {
    let got = verdicts(&paper_as_rows(), Protocol::MaxOverCheckpoints);
    let mut want = expect_failing(&[]);
    want[9].1 = Verdict::NoData;
    assert_eq!(got, want);
    // The paper has no val numbers: only the step-0 claim (c) and the convergence claim (on
    // checkpoints, not on a protocol's pick) can be judged.
    let val = verdicts(&paper_as_rows(), Protocol::ValSelected);
    let judged: Vec<_> = val.iter().filter(|(_, v)| *v != Verdict::NoData).collect();
    assert_eq!(judged, vec![&("c", Verdict::Pass), &("converge", Verdict::Pass)]);
}

#[test]
fn protocols_on_a_hand_made_cell() {
    // (step, test, val): 0 (30, 31), 5k (34, 33), 10k (33, 35), 15k (35, 32), 20k (32, 34).
    let pts = [
        (0, 30.0, 31.0),
        (5000, 34.0, 33.0),
        (10000, 33.0, 35.0),
        (15000, 35.0, 32.0),
        (20000, 32.0, 34.0),
    ];
    let rows: Vec<Row> = pts
        .iter()
        .map(|&(st, t, v)| {
            row(
                "A1",
                Network::Coarse,
                Method::OneShot,
                (0.5, 0.0),
                0,
                st,
                (0.5, 0.0),
                t,
                v,
            )
        })
        .collect();
    let get = |p| Summary::from_rows(&rows, p).psnr(Method::OneShot, Network::Coarse, 50);
    assert_eq!(get(Protocol::MaxOverCheckpoints), Some(35.0)); // test max, at 15k
    assert_eq!(get(Protocol::Final), Some(32.0)); // test at 20k
    assert_eq!(get(Protocol::ValSelected), Some(33.0)); // val max 35 at 10k, test there 33
                                                        // Step 0 of a one-shot cell is its just-pruned PSNR.
    assert_eq!(
        Summary::from_rows(&rows, Protocol::Final)
            .step0
            .get(&(Network::Coarse, 50)),
        Some(&30.0)
    );
}

#[test]
fn protocols_skip_checkpoints_before_iterative_pruning_completes() {
    // Dense 37 at step 0 and 37.5 at 5k (half pruned) must not count: max over 10k is 33.
    let rows = cell(Network::Fine, Method::Iterative, 90, 0.0, 33.0);
    for p in Protocol::ALL {
        assert_eq!(
            Summary::from_rows(&rows, p).psnr(Method::Iterative, Network::Fine, 90),
            Some(33.0),
            "{p:?}"
        );
    }
    // ...but step 0 is the pretrained reference.
    assert_eq!(Summary::from_rows(&rows, Protocol::Final).pretrained, Some(DENSE));
}

#[test]
fn seeds_are_averaged_per_step_before_the_protocol() {
    // seed 0: 30 at 5k, 34 at 10k; seed 1: 36, 32. Means 33, 33 -> max 33 (the mean of the
    // per-seed maxima would be 35).
    let r = |seed, step, v| {
        row(
            "A2",
            Network::Fine,
            Method::OneShot,
            (0.0, 0.7),
            seed,
            step,
            (0.0, 0.7),
            v,
            v,
        )
    };
    let rows = vec![r(0, 5000, 30.0), r(0, 10000, 34.0), r(1, 5000, 36.0), r(1, 10000, 32.0)];
    let c = curves(&rows);
    assert_eq!(c.len(), 1);
    assert_eq!(
        c[0].points.iter().map(|p| (p.psnr_test, p.seeds)).collect::<Vec<_>>(),
        vec![(33.0, 2), (33.0, 2)]
    );
    let s = Summary::from_rows(&rows, Protocol::MaxOverCheckpoints);
    assert_eq!(s.psnr(Method::OneShot, Network::Fine, 70), Some(33.0));
    let per = Summary::per_seed(&rows, Protocol::MaxOverCheckpoints);
    assert_eq!(
        per_seed_values(&per, |s| s.psnr(Method::OneShot, Network::Fine, 70)),
        vec![34.0, 36.0]
    );
}

#[test]
fn a_world_built_to_pass_passes_every_claim() {
    let rows = rows_of(&passing());
    assert_eq!(verdicts(&rows, Protocol::MaxOverCheckpoints), expect_failing(&[]));
    assert_eq!(verdicts(&rows, Protocol::Final), expect_failing(&[]));
}

#[test]
fn each_claim_fails_on_its_own_counterexample() {
    let mut w = passing();
    w.one_shot_fine[2] = 36.2; // fine 36.2 > coarse 36 at 70% one-shot
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["a"]));

    let mut w = passing();
    w.one_shot_coarse[5] = 36.6; // 95% coarse: iterative 36.5 < one-shot 36.6 (gap to dense 0.5 <= 0.6)
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["b-coarse"]));

    let mut w = passing();
    w.iterative_fine[4] = 29.5; // 90% fine: iterative 29.5 < one-shot 30
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["b-fine"]));

    let mut w = passing();
    w.step0_coarse[5] = 32.0; // 95%: fine drop 8 < 2 x coarse drop 5
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["c"]));

    let mut w = passing();
    w.iterative_coarse[5] = 36.3; // gap 37 - 36.3 = 0.7 > 0.3 x the 2 dB step-0 drop
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["d"]));

    let mut w = passing();
    w.cfp = 34.7; // 0.55 below fine-50% iterative 35.25 > 0.2 x the 2 dB step-0 drop at 90%
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["e"]));

    let mut w = passing();
    w.iterative_fine[0] = 35.5; // 50% fine: iterative +0.5 over one-shot, not marginal
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["b-low"]));

    let mut w = passing();
    (w.one_shot_fine[3], w.iterative_fine[3]) = (31.0, 31.5); // 80% loss 6 < 3 x 2 (one-shot)
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&["knee"]));
}

/// The one-shot cells of `rows` with the PSNR at paper step 5k (or 10k) replaced.
fn set_at(rows: &mut [Row], paper_step: usize, f: impl Fn(&Row) -> Option<f64>) {
    for r in rows
        .iter_mut()
        .filter(|r| r.method == Method::OneShot && r.paper_step == paper_step)
    {
        if let Some(v) = f(r) {
            r.psnr_test = v;
            r.psnr_val = v;
        }
    }
}

#[test]
fn slow_recovery_and_late_gains_fail_their_claims() {
    // Fine 60%: final 35; make step 0 at 20 and 5k at 22: 2 of 15 dB recovered by 5k.
    let mut rows = rows_of(&passing());
    for r in rows
        .iter_mut()
        .filter(|r| r.table == Table::A2 && r.target_fine == 0.6 && r.step == 0)
    {
        r.psnr_test = 20.0;
    }
    set_at(&mut rows, 5000, |r| {
        (r.table == Table::A2 && r.target_fine == 0.6).then_some(22.0)
    });
    assert_eq!(verdicts(&rows, Protocol::Final), expect_failing(&["recovery"]));
    // Every one-shot cell 1 dB lower at 10k than at its end: not converged by 10k.
    let mut rows = rows_of(&passing());
    rows.retain(|r| !(r.method == Method::OneShot && r.paper_step == 10000));
    let mut late: Vec<Row> = rows
        .iter()
        .filter(|r| r.method == Method::OneShot && r.paper_step == 5000)
        .cloned()
        .collect();
    for r in &mut late {
        (r.step, r.paper_step) = (10000, 10000);
        r.psnr_test -= 1.0;
        r.psnr_val -= 1.0;
    }
    for r in rows
        .iter()
        .filter(|r| r.method == Method::OneShot && r.paper_step == 5000)
    {
        let mut end = r.clone();
        (end.step, end.paper_step) = (15000, 15000);
        late.push(end);
    }
    rows.extend(late);
    assert_eq!(verdicts(&rows, Protocol::Final), expect_failing(&["converge"]));
}

#[test]
fn margins_are_inclusive() {
    let mut w = passing();
    // d: 37 - 34 = 3 = 0.3 x (37 - 27); e: 35.25 - 34.75 = 0.5 = 0.2 x (37 - 34.5); both exact
    // in binary: "within" holds at the margin. (Fine 95% drops 21 at step 0, so c still holds.)
    (w.iterative_coarse[5], w.one_shot_coarse[5], w.cfp) = (34.0, 33.5, 34.75);
    (w.step0_coarse[5], w.step0_fine[5], w.step0_coarse[4]) = (27.0, 16.0, 34.5);
    assert_eq!(verdicts(&rows_of(&w), Protocol::Final), expect_failing(&[]));
}

#[test]
fn the_dense_control_is_the_reference_when_present() {
    let mut rows = rows_of(&passing());
    // A dense control at 39.6 after retraining: coarse 95% iterative 36.5 is now 3.1 below it.
    for r in rows.iter_mut().filter(|r| r.table == Table::Dense && r.step > 0) {
        r.psnr_test = 39.6;
    }
    let s = Summary::from_rows(&rows, Protocol::Final);
    assert_eq!(s.dense(), Some((39.6, DenseSource::Control)));
    assert_eq!(s.pretrained, Some(DENSE));
    let d = all_claims(&s).into_iter().find(|c| c.id == "d").unwrap();
    assert_eq!(d.verdict, Verdict::Fail);
    assert!(
        d.evidence.contains("the dense control") && d.evidence.contains("dense 39.60"),
        "{}",
        d.evidence
    );
    // Without the control, the pretrained model is the reference and d passes.
    rows.retain(|r| r.table != Table::Dense);
    let d = all_claims(&Summary::from_rows(&rows, Protocol::Final))
        .into_iter()
        .find(|c| c.id == "d")
        .unwrap();
    assert_eq!(d.verdict, Verdict::Pass);
    assert!(d.evidence.contains("pretrained"), "{}", d.evidence);
}

#[test]
fn missing_cells_give_no_data_unless_another_comparison_fails() {
    assert!(verdicts(&[], Protocol::MaxOverCheckpoints)
        .iter()
        .all(|(_, v)| *v == Verdict::NoData));
    let full = rows_of(&passing());
    // Drop the iterative fine 95% cell: a and b-fine lose a comparison, the rest still pass.
    let rows: Vec<Row> = full
        .iter()
        .filter(|r| !(r.table == Table::A4 && r.target_fine == 0.95))
        .cloned()
        .collect();
    let got = verdicts(&rows, Protocol::Final);
    let mut want = expect_failing(&[]);
    want[0].1 = Verdict::NoData;
    want[2].1 = Verdict::NoData;
    assert_eq!(got, want);
    let a = all_claims(&Summary::from_rows(&rows, Protocol::Final)).remove(0);
    assert!(a.evidence.contains("iterative 95%: missing"), "{}", a.evidence);
    // A comparison that fails makes the claim fail even with another one missing.
    let mut w = passing();
    w.one_shot_fine[2] = 36.2;
    let rows: Vec<Row> = rows_of(&w)
        .into_iter()
        .filter(|r| !(r.table == Table::A4 && r.target_fine == 0.95))
        .collect();
    assert_eq!(verdicts(&rows, Protocol::Final)[0], ("a", Verdict::Fail));
}

#[test]
fn stability_on_hand_computed_numbers() {
    // [1, 2, 3]: mean 2, sample variance (1 + 0 + 1) / 2 = 1, std 1.
    let a = spread(&[1.0, 2.0, 3.0]).unwrap();
    assert_eq!((a.n, a.mean, a.std), (3, 2.0, 1.0));
    assert!(spread(&[5.0]).is_none());
    // [4, 6]: mean 5, std sqrt(2). |2 - 5| = 3 > 1 + 1.414: beyond the spread, b better.
    let s = stability(&[1.0, 2.0, 3.0], &[4.0, 6.0]).unwrap();
    assert!((s.b.std - 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(s.diff, -3.0);
    assert!(s.beyond_spread && !s.a_beats_b());
    assert!(stability(&[4.0, 6.0], &[1.0, 2.0, 3.0]).unwrap().a_beats_b());
    // [1, 3] vs [2, 4]: |2 - 3| = 1 < sqrt(2) + sqrt(2): within the spread.
    let s = stability(&[1.0, 3.0], &[2.0, 4.0]).unwrap();
    assert!(!s.beyond_spread && !s.a_beats_b());
}

#[test]
fn d_and_e_say_nothing_where_pruning_cost_the_coarse_network_little() {
    // A coarse network that loses 0.5 dB at 90% and 95% before retraining: there is no loss
    // for d's and e's shares to be taken of, so neither can pass on it (nor c's ratio fail).
    let mut w = passing();
    (w.step0_coarse[4], w.step0_coarse[5]) = (36.5, 36.5);
    let rows = rows_of(&w);
    let s = Summary::from_rows(&rows, Protocol::Final);
    for id in ["d", "e"] {
        let c = all_claims(&s).into_iter().find(|c| c.id == id).unwrap();
        assert_eq!(c.verdict, Verdict::NoData, "{id}: {}", c.why);
        assert!(c.why.contains("the rule says nothing"), "{id}: {}", c.why);
    }
}

/// The one-shot cells of the passing world run on to 20k steps: the first `rising` of them
/// gain 0.3 dB a checkpoint over their last half, the others stay flat.
fn one_shot_cells_rising(rising: usize) -> Vec<Row> {
    let mut rows = rows_of(&passing());
    let mut keys: Vec<(Network, u32)> = Vec::new();
    let mut late = Vec::new();
    for r in rows
        .iter()
        .filter(|r| r.method == Method::OneShot && r.paper_step == 10000)
    {
        let key = (r.network, (100.0 * (r.target_coarse + r.target_fine)).round() as u32);
        if !keys.contains(&key) {
            keys.push(key);
        }
        let gain = if keys.iter().position(|k| *k == key).unwrap() < rising {
            0.3
        } else {
            0.0
        };
        for (i, step) in [15000, 20000].into_iter().enumerate() {
            let mut next = r.clone();
            (next.step, next.paper_step) = (step, step);
            next.psnr_test += gain * (i + 1) as f64;
            next.psnr_val += gain * (i + 1) as f64;
            late.push(next);
        }
    }
    assert_eq!(keys.len(), 12, "the world has 12 one-shot cells");
    rows.extend(late);
    rows
}

#[test]
fn converge_counts_the_cells_the_rule_says_are_still_rising() {
    let converge = |rows: &[Row]| {
        verdicts(rows, Protocol::Final)
            .into_iter()
            .find(|(id, _)| *id == "converge")
            .unwrap()
            .1
    };
    // Each rising cell gains 0.6 dB over its last half, above the 0.25 dB materiality, on
    // lines with no residual (noise 0): most cells rising fails "typically converges".
    assert_eq!(converge(&one_shot_cells_rising(0)), Verdict::Pass);
    assert_eq!(converge(&one_shot_cells_rising(5)), Verdict::Pass);
    assert_eq!(converge(&one_shot_cells_rising(6)), Verdict::Fail);
    assert_eq!(converge(&one_shot_cells_rising(7)), Verdict::Fail);
}

#[test]
fn a_failed_cell_enters_no_table_and_its_claims_say_what_they_lost() {
    let mut rows = rows_of(&passing());
    let fine50 = |r: &Row| r.table == Table::A2 && r.target_fine == 0.5;
    for r in rows.iter_mut().filter(|r| fine50(r)) {
        r.status = Status::Diverged;
    }
    let s = Summary::from_rows(&rows, Protocol::Final);
    assert_eq!(s.psnr(Method::OneShot, Network::Fine, 50), None, "no table value");
    assert_eq!(s.step0.get(&(Network::Fine, 50)), None, "no step-0 value");
    let table1 = experiments::analysis::tables::table1(&rows, Protocol::Final);
    assert!(
        table1[0].1[1].is_nan(),
        "Table 1 leaves the failed cell empty: {table1:?}"
    );
    assert!(curves(&rows)
        .iter()
        .all(|c| !(c.key.table == Table::A2 && c.key.fine_pct == 50)));
    // b-low compares fine one-shot 50% with iterative 50%: it lost its seed to the failure.
    let claims = all_claims(&s);
    let b_low = claims.iter().find(|c| c.id == "b-low").unwrap();
    assert_eq!(b_low.verdict, Verdict::NoData, "{b_low:?}");
    assert!(b_low.why.contains("lost to a failed cell"), "{}", b_low.why);
    // A failed dense control is not replaced by the pretrained model.
    let mut rows = rows_of(&passing());
    assert!(
        rows.iter().any(|r| r.table == Table::Dense),
        "the world has a dense control"
    );
    for r in rows.iter_mut().filter(|r| r.table == Table::Dense) {
        r.status = Status::Collapsed;
    }
    let s = Summary::from_rows(&rows, Protocol::Final);
    assert_eq!(s.dense(), None);
    assert!(s.lost(experiments::analysis::claims::Side::Dense));
}
