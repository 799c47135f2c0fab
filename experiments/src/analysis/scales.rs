//! Replays at several scales side by side with the paper (`experiments scales`): per scale its
//! setup (field, samples, schedule), what makes claims testable there (dense PSNR above white,
//! what the coarse network is worth, weights per row at 95%), and every claim's verdict with
//! its testability, so a reader sees what changed between scales.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};
use serde::Deserialize;

use crate::analysis::claims::{
    all_claims, census, claims_of_rows, judge_claims, Census, Claim, Criteria, Protocol, Summary, MATERIAL_DB,
    SIGNIFICANCE,
};
use crate::analysis::verdicts::{self, Context};
use crate::replay::controls::Controls;
use crate::replay::preset::ReplayConfig;
use crate::replay::record::Row;

/// One replay's record, as `merge` leaves it in its folder.
pub struct Scale {
    pub dir: PathBuf,
    pub cfg: ReplayConfig,
    pub rows: Vec<Row>,
    pub ctx: Context,
    /// The pretrained dense model's test PSNR per seed (from `pretrain_summary.json`).
    pub dense_db: Vec<f64>,
}

/// `controls.json`: one object (seed 0, as older records keep it) or one per seed.
#[derive(Deserialize)]
#[serde(untagged)]
enum ControlsFile {
    PerSeed(Vec<SeedControls>),
    One(Controls),
}

#[derive(Deserialize)]
struct SeedControls {
    seed: u64,
    controls: Controls,
}

/// `pretrain_summary.json`: one summary or one per seed.
#[derive(Deserialize)]
#[serde(untagged)]
enum SummaryFile {
    PerSeed(Vec<PretrainSummary>),
    One(PretrainSummary),
}

#[derive(Deserialize)]
struct PretrainSummary {
    test_mean_psnr: f64,
}

fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(
            serde_json::from_str(&text).with_context(|| format!("malformed {}", path.display()))?,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

impl Scale {
    /// Loads a replay's folder: `config.json` and `tidy.csv` (required), `controls.json` and
    /// `pretrain_summary.json` (where `merge` wrote them).
    ///
    /// # Errors
    /// A required file is missing or malformed.
    pub fn load(dir: &Path) -> Result<Self> {
        let cfg: ReplayConfig = read(&dir.join("config.json"))?.with_context(|| {
            format!(
                "{} has no config.json: is it a replay's folder (after merge)?",
                dir.display()
            )
        })?;
        let rows = crate::analysis::tables::read_tidy(&dir.join("tidy.csv"))?;
        let controls: Vec<(u64, Controls)> = match read::<ControlsFile>(&dir.join("controls.json"))? {
            None => Vec::new(),
            Some(ControlsFile::One(c)) => vec![(0, c)],
            Some(ControlsFile::PerSeed(v)) => v.into_iter().map(|s| (s.seed, s.controls)).collect(),
        };
        let ctx = Context {
            white_db: controls.first().map(|(_, c)| c.white_db),
            controls,
        };
        let dense_db = match read::<SummaryFile>(&dir.join("pretrain_summary.json"))? {
            None => Vec::new(),
            Some(SummaryFile::One(s)) => vec![s.test_mean_psnr],
            Some(SummaryFile::PerSeed(v)) => v.into_iter().map(|s| s.test_mean_psnr).collect(),
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            cfg,
            rows,
            ctx,
            dense_db,
        })
    }

    fn claims(&self) -> Vec<Claim> {
        claims_of_rows(&self.rows, Protocol::MaxOverCheckpoints, &self.ctx.criteria())
    }

    fn seeds(&self) -> usize {
        let mut s: Vec<u64> = self.rows.iter().map(|r| r.seed).collect();
        s.sort_unstable();
        s.dedup();
        s.len()
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn db(v: Option<f64>) -> String {
    v.map_or("—".into(), |v| format!("{v:.2}"))
}

/// The side-by-side report of `scales` (the paper first, then each scale in order).
pub fn markdown(scales: &[Scale]) -> String {
    let mut o = String::from("# The paper's claims at each scale\n\n");
    let _ = writeln!(
        o,
        "Each column is one replay, judged by this build's rules (protocol: max over checkpoints; per-seed testability, paired seeds, coarse-network controls; see a replay's own `report.md` for the evidence). The paper's column judges its tables as printed (one run each, no val split): seeds and collapse cannot be checked there; *paper, converged* judges them again with the convergence rule at the checkpoint noise their own curves show (see Convergence below).\n"
    );
    let names: Vec<String> = scales
        .iter()
        .map(|s| format!("`{}` ({})", s.cfg.preset.name(), s.dir.display()))
        .collect();
    let _ = writeln!(o, "## Setup\n");
    let _ = writeln!(o, "| | paper | {} |", names.join(" | "));
    let _ = writeln!(o, "|---|---|{}", "---|".repeat(scales.len()));
    let paper = nerf::Preset::Paper.config();
    let line = |o: &mut String, what: &str, paper: String, f: &dyn Fn(&Scale) -> String| {
        let cols: Vec<String> = scales.iter().map(f).collect();
        let _ = writeln!(o, "| {what} | {paper} | {} |", cols.join(" | "));
    };
    line(&mut o, "field", paper.field.describe(), &|s| {
        s.cfg.nerf.field.describe()
    });
    line(
        &mut o,
        "samples (coarse + fine)",
        format!("{} + {}", paper.render.n_coarse, paper.render.n_fine),
        &|s| format!("{} + {}", s.cfg.nerf.render.n_coarse, s.cfg.nerf.render.n_fine),
    );
    line(&mut o, "rays per step", paper.train.rays_per_step.to_string(), &|s| {
        s.cfg.nerf.train.rays_per_step.to_string()
    });
    line(&mut o, "pretraining steps", paper.train.steps.to_string(), &|s| {
        s.cfg.nerf.train.steps.to_string()
    });
    line(
        &mut o,
        "retraining steps (one-shot / iterative)",
        format!(
            "{} / {}",
            crate::replay::paper::PAPER_ONE_SHOT_STEPS,
            crate::replay::paper::PAPER_ITERATIVE_STEPS
        ),
        &|s| {
            format!(
                "{} / {}",
                s.cfg.scaled(crate::replay::paper::PAPER_ONE_SHOT_STEPS),
                s.cfg.scaled(crate::replay::paper::PAPER_ITERATIVE_STEPS)
            )
        },
    );
    line(&mut o, "seeds", "1".into(), &|s| s.seeds().to_string());
    line(&mut o, "dense test PSNR (dB)", "37.02".into(), &|s| {
        db(mean(&s.dense_db))
    });
    line(&mut o, "all-white PSNR on the scored views (dB)", "—".into(), &|s| {
        db(s.ctx.white_db)
    });
    line(&mut o, "coarse guidance removed costs (dB)", "—".into(), &|s| {
        db(s.ctx.guidance_removed_db())
    });
    line(&mut o, "untrained coarse guide costs (dB)", "—".into(), &|s| {
        db(s.ctx.untrained_coarse_cost_db())
    });
    let rows95 = |f: &nerf::FieldConfig| format!("{:.1}", crate::bridge::pruning::row_weights(f, 0.95).0);
    line(&mut o, "weights per output row at 95%", rows95(&paper.field), &|s| {
        rows95(&s.cfg.nerf.field)
    });
    o.push('\n');

    let _ = writeln!(o, "## Verdicts\n");
    let _ = writeln!(
        o,
        "Each cell: the verdict as stated (a coarse-network claim is NO DATA where removing the coarse network's guidance costs < 1 dB), then how many of its comparisons were testable and why not.\n"
    );
    // The paper's tables as printed (one run, no val split, no white floor): judged as the
    // tables are, as `report.md`'s last column judges a replay's.
    let paper_claims = all_claims(&Summary::from_rows(
        &crate::replay::paper::paper_as_rows(),
        Protocol::MaxOverCheckpoints,
    ));
    let paper_seeds = std::collections::BTreeMap::from([(
        0,
        Summary::from_rows(&crate::replay::paper::paper_as_rows(), Protocol::MaxOverCheckpoints),
    )]);
    let paper_converged = judge_claims(&paper_seeds, &Criteria::converge_only());
    let per_scale: Vec<Vec<Claim>> = scales.iter().map(Scale::claims).collect();
    let _ = writeln!(
        o,
        "| claim | the paper's words | paper | paper, converged | {} |",
        names.join(" | ")
    );
    let _ = writeln!(o, "|---|---|---|---|{}", "---|".repeat(scales.len()));
    for (i, pc) in paper_claims.iter().enumerate() {
        let cols: Vec<String> = scales
            .iter()
            .zip(&per_scale)
            .map(|(s, cs)| {
                let c = &cs[i];
                format!(
                    "{} ({})",
                    verdicts::stated(c, &s.ctx).label(),
                    verdicts::testable(c, &s.ctx).replace('|', "/")
                )
            })
            .collect();
        let pcc = &paper_converged[i];
        let _ = writeln!(
            o,
            "| **{}** | {} ({}) | {} | {} ({} of {}{}) | {} |",
            pc.id,
            pc.quote,
            pc.section,
            pc.verdict.label(),
            pcc.verdict.label(),
            pcc.tested,
            pcc.total,
            if pcc.why.is_empty() {
                String::new()
            } else {
                format!("; {}", pcc.why)
            },
            cols.join(" | ")
        );
    }
    o.push('\n');
    o.push_str(&convergence_section(&paper_seeds, scales));
    o
}

/// The convergence rule at each scale and on the paper's tables: the checkpoint noise, the
/// bar it sets, how many retrained values it calls still rising, and the paper's by name.
fn convergence_section(paper: &std::collections::BTreeMap<u64, Summary>, scales: &[Scale]) -> String {
    let mut o = String::from(
        "## Convergence

",
    );
    let _ = writeln!(
        o,
        "A retrained value is still rising when the least-squares line through its checkpoints in the last half of retraining gains more than {MATERIAL_DB} dB across the half and more than {SIGNIFICANCE} standard errors at the checkpoint noise, the pooled residual of those lines (per seed; the bar below is for three evenly spaced checkpoints).\n"
    );
    let _ = writeln!(
        o,
        "| | checkpoint noise (dB) | curves pooled | bar at three checkpoints (dB) | retrained values | still rising |\n|---|---|---|---|---|---|"
    );
    let mut line = |name: String, c: &Census| {
        let bar = c.rule.bar(&crate::analysis::claims::Trend::gaining(0.0));
        let _ = writeln!(
            o,
            "| {name} | {} | {} | {bar:.2} | {} | {} |",
            c.noise.map_or("—".into(), |n| format!("{:.3}", n.sd_db)),
            c.noise.map_or(0, |n| n.curves),
            c.judged,
            c.rising.len()
        );
    };
    let pc = census(paper);
    line("paper (Tables A1-A4)".into(), &pc);
    for s in scales {
        let seeds = Summary::per_seed(&s.rows, Protocol::MaxOverCheckpoints);
        line(
            format!("`{}` ({})", s.cfg.preset.name(), s.dir.display()),
            &census(&seeds),
        );
    }
    if !pc.rising.is_empty() {
        let names: Vec<String> = pc
            .rising
            .iter()
            .map(|(_, side, t)| format!("{} (+{:.2} dB)", side.name(), t.gain_db))
            .collect();
        let _ = writeln!(
            o,
            "\nThe paper's values still rising by the rule: {}.",
            names.join(", ")
        );
    }
    o
}
