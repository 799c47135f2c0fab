//! `report.md`: the paper's numbers beside ours for every table, and each claim with its
//! verdict as computed from the data. A pure function of the rows.

use std::collections::BTreeMap;
use std::fmt::Write;

use crate::analysis::claims::{curves, stability, Protocol, Summary};
use crate::analysis::tables::{step_table, table1};
use crate::analysis::verdicts::{details, glance, Context};
use crate::replay::paper::{paper_table, paper_table1, PAPER_DENSE_PSNR};
use crate::replay::preset::ReplayConfig;
use crate::replay::record::{CellResult, Network, Row, Status, Table};

fn f(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "–".into()
    }
}

/// The whole report: the verdicts at a glance first, then the tables and the details.
/// `cells` gives the failed cells' messages (the rows alone may come from a tidy CSV). Rows
/// of failed cells enter no table or mean; the verdicts see them only to say what they lost.
pub fn report(cfg: &ReplayConfig, cells: &[CellResult], rows: &[Row], ctx: &Context) -> String {
    let (all, ok) = (rows, crate::analysis::tables::ok_rows(rows));
    let rows = ok.as_slice();
    let mut o = String::new();
    let n = &cfg.nerf;
    let _ = writeln!(
        o,
        "# Replay of *Accelerating Neural Radiance Field by network pruning* — preset `{}`\n",
        cfg.preset.name()
    );
    let _ = writeln!(
        o,
        "Fields {} (coarse and fine), {}+{} samples, {} rays/step, {} pretraining steps; the paper's schedule \
         is scaled by {} (its 20k retraining steps are {} here, its 5k checkpoints {}). {} test and {} val views per checkpoint.\n",
        n.field.describe(),
        n.render.n_coarse,
        n.render.n_fine,
        n.train.rays_per_step,
        n.train.steps,
        cfg.retrain_scale(),
        cfg.scaled(crate::replay::paper::PAPER_ONE_SHOT_STEPS),
        cfg.scaled(crate::replay::paper::PAPER_CHECKPOINT_EVERY),
        views(cfg.eval_views),
        views(cfg.eval_views),
    );
    let _ = writeln!(
        o,
        "Retraining continues the pretrained model's run: its Adam moments and step count, so the learning rate goes on decaying from where pretraining left it (lr 0.1^(step / {}) of {}; the paper's decay is over 1.25x its pretraining). The paper does not say what it continued; this is what fine-tuning from its checkpoint does. Retraining is {} preset steps per paper step{}.\n",
        n.train.lr_decay_steps,
        n.train.lr,
        cfg.retrain_scale(),
        if cfg.retrain_scale.is_some() { " (set apart from pretraining's scale)" } else { ", the pretraining's scale" },
    );
    let seeds: std::collections::BTreeSet<u64> = rows.iter().map(|r| r.seed).collect();
    let mut last_wall: BTreeMap<&str, f64> = BTreeMap::new();
    for r in rows {
        let w = last_wall.entry(r.cell.as_str()).or_insert(0.0);
        *w = w.max(r.wall_s);
    }
    let _ = writeln!(
        o,
        "{} cells, seeds {:?}, {:.0} s of cell time (pretraining not included).\n",
        last_wall.len(),
        seeds,
        last_wall.values().sum::<f64>()
    );
    o.push_str(&glance(all, ctx));
    let mut failed: BTreeMap<&str, &Status> = BTreeMap::new();
    for r in all.iter().filter(|r| r.status != Status::Ok) {
        failed.insert(r.cell.as_str(), &r.status);
    }
    if !failed.is_empty() {
        let _ = writeln!(
            o,
            "**Failed cells**: {} (left out of every table, mean and plot; a verdict that lost a seed to one says so):\n",
            failed.len()
        );
        for (id, status) in failed {
            let message = cells
                .iter()
                .find(|c| c.spec.id == id)
                .map_or("", |c| c.message.as_str());
            let _ = writeln!(
                o,
                "- `{id}`: {status:?}{}{message}",
                if message.is_empty() { "" } else { ": " }
            );
        }
        o.push('\n');
    }

    let max = Summary::from_rows(all, Protocol::MaxOverCheckpoints);
    if let Some((d, src)) = max.dense() {
        let _ = writeln!(
            o,
            "Dense reference: {} dB ({src:?}); pretrained model at step 0: {} dB. Paper: {PAPER_DENSE_PSNR} dB.\n",
            f(d),
            max.pretrained.map_or("–".into(), f)
        );
    }

    let _ = writeln!(
        o,
        "## Table 1: maximum PSNR per cell (ours | paper), and the honest protocols\n"
    );
    let _ = writeln!(o, "The paper takes the maximum test PSNR over checkpoints, which selects on the test set. Beside it: the final checkpoint's PSNR, and the test PSNR of the checkpoint chosen on `val`.\n");
    let ours = [Protocol::MaxOverCheckpoints, Protocol::Final, Protocol::ValSelected].map(|p| table1(rows, p));
    let head =
        "| pruned | one-shot coarse | one-shot fine | iterative coarse | iterative fine |\n|---|---|---|---|---|";
    let _ = writeln!(o, "Max over checkpoints, ours / paper:\n\n{head}");
    for (i, (s, paper)) in paper_table1().iter().enumerate() {
        let v = |c: usize| ours[0].get(i).map_or(f64::NAN, |r| r.1[c]);
        let cells: Vec<String> = (0..4).map(|c| format!("{} / {}", f(v(c)), f(paper[c]))).collect();
        let _ = writeln!(o, "| {:.0}% | {} |", s * 100.0, cells.join(" | "));
    }
    let _ = writeln!(o, "\nOurs, final checkpoint / val-selected checkpoint:\n\n{head}");
    for (i, (s, _)) in paper_table1().iter().enumerate() {
        let v = |t: usize, c: usize| ours[t].get(i).map_or(f64::NAN, |r| r.1[c]);
        let cells: Vec<String> = (0..4).map(|c| format!("{} / {}", f(v(1, c)), f(v(2, c)))).collect();
        let _ = writeln!(o, "| {:.0}% | {} |", s * 100.0, cells.join(" | "));
    }
    o.push('\n');

    for (t, what) in [
        (Table::A1, "one-shot, coarse"),
        (Table::A2, "one-shot, fine"),
        (Table::A3, "iterative, coarse"),
        (Table::A4, "iterative, fine"),
    ] {
        let st = step_table(rows, t);
        let paper = paper_table(t.name());
        let _ = writeln!(
            o,
            "## Table {t} ({what}): test PSNR at each retraining checkpoint, ours / paper\n"
        );
        let mut head = "| pruned |".to_string();
        let mut sep = "|---|".to_string();
        for s in &st.steps {
            let _ = write!(head, " {s} |");
            sep.push_str("---|");
        }
        let _ = writeln!(o, "{head}\n{sep}");
        for (s, vals) in &st.rows {
            let mut line = format!("| {:.0}% |", s * 100.0);
            for (step, v) in st.steps.iter().zip(vals) {
                let p = paper
                    .iter()
                    .find(|r| (r.sparsity - s).abs() < 1e-6 && r.step == Some(*step))
                    .map_or(f64::NAN, |r| r.psnr);
                let _ = write!(line, " {} / {} |", f(*v), f(p));
            }
            let _ = writeln!(o, "{line}");
        }
        o.push('\n');
    }

    let _ = writeln!(o, "## Parameters actually removed\n");
    let cfp: Vec<&Row> = rows.iter().filter(|r| r.table == Table::Cfp).collect();
    if let Some(last) = cfp.iter().max_by_key(|r| r.step) {
        let _ = writeln!(
            o,
            "CFP ({:.0}% coarse + {:.0}% fine) zeroes {:.1}% of all weights of the two networks (measured: coarse {:.1}%, fine {:.1}%), \
             not the 90% the abstract suggests: both networks have the same size, so the total is the mean of the two. \
             Nonzero multiply-adds per ray: {} (the dense model: see the dense row of `tidy.csv`).\n",
            last.target_coarse * 100.0,
            last.target_fine * 100.0,
            last.removed_frac * 100.0,
            last.sparsity_coarse * 100.0,
            last.sparsity_fine * 100.0,
            last.nonzero_macs_per_ray
        );
    }

    o.push_str(&structured_section(rows));
    for (t, ..) in crate::analysis::criteria::CRITERIA {
        o.push_str(&crate::analysis::criteria::section(
            t,
            &crate::analysis::criteria::vs_magnitude(rows, t),
        ));
    }
    o.push_str(&converged_section(cfg, rows));

    o.push_str(&details(all, ctx));

    if seeds.len() > 1 {
        o.push_str(&stability_section(rows));
    }
    o
}

/// Table S: structured (neuron) pruning beside CFP and the dense control, seed 0, final
/// checkpoint: what a smaller dense network keeps.
/// A count of views, "all" for the setting that scores every view.
fn views(n: usize) -> String {
    if n == usize::MAX {
        "all".into()
    } else {
        n.to_string()
    }
}

/// Where cells retrained until converged stopped (nothing for a replay at the paper's length).
fn converged_section(cfg: &ReplayConfig, rows: &[Row]) -> String {
    let Some(u) = cfg.until_converged else {
        return String::new();
    };
    let all = crate::analysis::tables::converged(rows, u.rule());
    let mut o = String::new();
    let at_cap_of = |c: &crate::analysis::tables::Converged| {
        c.last_paper_step + crate::replay::cell::CHECKPOINT_EVERY
            > crate::replay::cell::cap_paper_step(c.paper_end, u.cap)
    };
    let at_cap = all.iter().filter(|c| c.rising && at_cap_of(c)).count();
    let given_up = all.iter().filter(|c| c.rising && !at_cap_of(c)).count();
    let past = all.iter().filter(|c| c.last_paper_step > c.paper_end).count();
    let _ = writeln!(
        o,
        "\n## Retrained until converged\n\nEach cell went on past the paper's length a checkpoint interval at a time while its test or val trend over the last half was still rising (more than {:.2} dB and twice its standard error at {:.2} dB of checkpoint noise), up to {}x the paper's length. Of {} cell-seeds, {} went past the paper's length {} stopped at the cap still rising and {} stopped still rising before it, from twice the paper's length on, where the projection below did not put their convergence within the cap (`converged.csv`). The tables above keep the paper's checkpoints; Table 1 and the claims use every checkpoint. Each half is one doubling of the retraining since the last pruning event, so a curve rising like the log of its steps gains the same across every half and is called converged only once its gain per doubling is under {:.2} dB; for a cell still rising, *projected* is where that would happen if each further doubling gained the last one's share of the one before, for every score still rising (test's trends are shown; val's may project later; an extrapolation for sizing a longer cap, not a result; — where the gains are not shrinking).\n",
        u.rule().material_db,
        u.noise_sd_db,
        u.cap,
        all.len(),
        past,
        at_cap,
        given_up,
        u.rule().material_db,
    );
    let _ = writeln!(
        o,
        "| cell | seed | paper end | PSNR there | last paper step | PSNR | trend, half before (dB) | trend, last half (dB) | | projected |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|---|");
    for c in all.iter().filter(|c| c.last_paper_step > c.paper_end || c.rising) {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.cell,
            c.seed,
            c.paper_end,
            f(c.paper_end_db),
            c.last_paper_step,
            f(c.last_db),
            c.prev_trend_db.map_or("—".into(), |t| format!("{t:+.2}")),
            c.trend_db.map_or("—".into(), |t| format!("{t:+.2}")),
            if c.rising {
                if at_cap_of(c) {
                    "at the cap, still rising"
                } else {
                    "still rising, not converging within the cap"
                }
            } else {
                "converged"
            },
            match (c.rising, c.projected_paper_step) {
                // Past the largest cap `--until-converged` takes, only that it is beyond.
                (true, Some(s)) if s > 20 * c.paper_end => "beyond 20x".into(),
                (true, Some(s)) => format!("{:.1}x ({s})", s as f64 / c.paper_end as f64),
                (true, None) => "—".into(),
                _ => String::new(),
            }
        );
    }
    o
}

fn structured_section(rows: &[Row]) -> String {
    let last = |table: Table| -> Vec<&Row> {
        let mut cells: Vec<&Row> = Vec::new();
        for r in rows.iter().filter(|r| r.table == table && r.seed == 0) {
            match cells.iter_mut().find(|c| c.cell == r.cell) {
                Some(c) if c.step < r.step => *c = r,
                Some(_) => {}
                None => cells.push(r),
            }
        }
        cells
    };
    let s = last(Table::Structured);
    if s.is_empty() {
        return String::new();
    }
    let mut o = String::from(
        "## Table S (beyond the paper): structured pruning, one-shot, both networks\n\n\
         A fraction of the neurons of every hidden layer is removed by L2 norm and the networks are \
         retrained like the one-shot cells; the result is a smaller dense network (`experiments bench` \
         times it compacted). Final checkpoint, seed 0.\n\n\
         | cell | neurons removed | weights removed | nonzero MACs per ray | PSNR step 0 | PSNR final |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in s.iter().chain(last(Table::Cfp).iter()).chain(last(Table::Dense).iter()) {
        let step0 = rows
            .iter()
            .find(|x| x.cell == r.cell && x.step == 0)
            .map_or(f64::NAN, |x| x.psnr_test);
        let neurons = if r.table == Table::Structured {
            format!("{:.0}%", r.target_coarse * 100.0)
        } else {
            "-".into()
        };
        let _ = writeln!(
            o,
            "| {} | {} | {:.1}% | {} | {} | {} |",
            r.cell,
            neurons,
            r.removed_frac * 100.0,
            r.nonzero_macs_per_ray,
            f(step0),
            f(r.psnr_test)
        );
    }
    o.push('\n');
    o
}

/// Mean and spread over seeds of each protocol, for cells with more than one seed, and
/// whether iterative beats one-shot beyond the spread.
fn stability_section(rows: &[Row]) -> String {
    let mut o = String::from("## Stability across seeds\n\n");
    let _ = writeln!(
        o,
        "Mean ± sample std over seeds of each protocol's test PSNR; only cells run with several seeds.\n"
    );
    let _ = writeln!(
        o,
        "| cell | seeds | max over checkpoints | final | val-selected |\n|---|---|---|---|---|"
    );
    let mut by_seed: BTreeMap<u64, Vec<Row>> = BTreeMap::new();
    for r in rows {
        by_seed.entry(r.seed).or_default().push(r.clone());
    }
    type Key = crate::analysis::claims::CellKey;
    let mut vals: BTreeMap<(Key, Protocol), Vec<f64>> = BTreeMap::new();
    for rs in by_seed.values() {
        for c in curves(rs) {
            for p in Protocol::ALL {
                if let Some(v) = c.psnr(p) {
                    vals.entry((c.key.clone(), p)).or_default().push(v);
                }
            }
        }
    }
    let keys: std::collections::BTreeSet<Key> = vals.keys().map(|k| k.0.clone()).collect();
    for k in &keys {
        let cells: Vec<String> = Protocol::ALL
            .iter()
            .map(|p| {
                match vals
                    .get(&(k.clone(), *p))
                    .and_then(|v| crate::analysis::claims::spread(v))
                {
                    Some(s) => format!("{:.2} ± {:.2}", s.mean, s.std),
                    None => "–".into(),
                }
            })
            .collect();
        let n = vals
            .get(&(k.clone(), Protocol::MaxOverCheckpoints))
            .map_or(0, |v| v.len());
        if n > 1 {
            let _ = writeln!(
                o,
                "| {} {} {} {}/{} | {n} | {} |",
                k.table,
                k.network.name(),
                k.method.name(),
                k.coarse_pct,
                k.fine_pct,
                cells.join(" | ")
            );
        }
    }
    let _ = writeln!(
        o,
        "\nIterative against one-shot on the fine network (rule: |mean difference| > std_iterative + std_one-shot):\n"
    );
    for p in Protocol::ALL {
        for k in keys
            .iter()
            .filter(|k| k.network == Network::Fine && k.method == crate::replay::record::Method::Iterative)
        {
            let one = keys.iter().find(|o| {
                o.network == Network::Fine
                    && o.method == crate::replay::record::Method::OneShot
                    && o.fine_pct == k.fine_pct
            });
            let (Some(a), Some(b)) = (vals.get(&(k.clone(), p)), one.and_then(|o| vals.get(&(o.clone(), p)))) else {
                continue;
            };
            if let Some(st) = stability(a, b) {
                let verdict = if st.beyond_spread && st.a_beats_b() {
                    "iterative better, beyond the spread"
                } else if st.beyond_spread {
                    "one-shot better, beyond the spread"
                } else {
                    "within the seed-to-seed spread"
                };
                let _ = writeln!(
                    o,
                    "- fine {}%, `{}`: iterative {:.2} ± {:.2} vs one-shot {:.2} ± {:.2}: {verdict}",
                    k.fine_pct,
                    p.name(),
                    st.a.mean,
                    st.a.std,
                    st.b.mean,
                    st.b.std
                );
            }
        }
    }
    o.push('\n');
    o
}
