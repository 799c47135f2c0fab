//! The report's verdicts: the one-screen table that opens `report.md` (one row per claim: the
//! paper's words, the verdict under each protocol, testable or not and why, the deciding
//! numbers), the coarse-network controls, and each claim's full evidence per protocol.

use std::fmt::Write;

use crate::analysis::claims::{
    all_claims, claims_of_rows, Claim, Criteria, Protocol, Summary, Verdict, COARSE_CLAIMS, COARSE_MATTERS_DB,
    MATERIAL_DB, SIGNIFICANCE,
};
use crate::replay::controls::Controls;
use crate::replay::record::Row;

/// What the verdicts need besides the rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Context {
    /// PSNR of the all-white image on the evaluated test views (the collapse floor).
    pub white_db: Option<f64>,
    /// The coarse-network controls of each seed's pretrained model, where they were run.
    pub controls: Vec<(u64, Controls)>,
}

impl Context {
    /// The context of a replay scored on the first `views` views of `test`: its all-white
    /// floor, no controls yet.
    pub fn for_views(test: &nerf::Scene, views: usize) -> Self {
        Self {
            white_db: Some(crate::replay::controls::white_psnr(test, views)),
            controls: Vec::new(),
        }
    }

    /// The criteria every verdict of the report is judged with.
    pub fn criteria(&self) -> Criteria {
        Criteria::strict(self.white_db)
    }

    /// The mean over seeds of one control's cost (dB), if the controls were run.
    fn mean_control(&self, f: impl Fn(&Controls) -> f64) -> Option<f64> {
        (!self.controls.is_empty())
            .then(|| self.controls.iter().map(|(_, c)| f(c)).sum::<f64>() / self.controls.len() as f64)
    }

    /// The mean over seeds of what removing the coarse network's guidance costs (dB): the
    /// fine network on evenly spaced samples against the model. `None` when not run.
    pub fn guidance_removed_db(&self) -> Option<f64> {
        self.mean_control(Controls::guidance_removed_db)
    }

    /// The mean over seeds of what an untrained coarse network as the guide costs (dB).
    pub fn untrained_coarse_cost_db(&self) -> Option<f64> {
        self.mean_control(Controls::untrained_coarse_cost_db)
    }

    /// Whether the coarse network's tolerance can be tested: removing its guidance costs at
    /// least [`COARSE_MATTERS_DB`] (a wrong guide costing more says the fine network needs
    /// *a* guide, not that it needs this one). `None` when the controls were not run.
    pub fn coarse_matters(&self) -> Option<bool> {
        self.guidance_removed_db().map(|c| c >= COARSE_MATTERS_DB)
    }
}

/// A claim's verdict as the report states it: NO DATA for a coarse-tolerance claim when the
/// coarse network was shown not to matter.
pub fn stated(c: &Claim, ctx: &Context) -> Verdict {
    if ctx.coarse_matters() == Some(false) && COARSE_CLAIMS.contains(&c.id) {
        Verdict::NoData
    } else {
        c.verdict
    }
}

/// How many of a claim's comparisons were testable, and why the others were not.
pub fn testable(c: &Claim, ctx: &Context) -> String {
    if ctx.coarse_matters() == Some(false) && COARSE_CLAIMS.contains(&c.id) {
        return format!(
            "no: the coarse network does not matter here (removing its guidance costs < {COARSE_MATTERS_DB} dB)"
        );
    }
    let mut t = format!("{} of {}", c.tested, c.total);
    if !c.why.is_empty() {
        t += &format!(" ({})", c.why);
    }
    t
}

/// The controls' lines: per seed, the model against its two controls and the white floor.
pub fn controls_section(ctx: &Context) -> String {
    let mut o = String::new();
    if ctx.controls.is_empty() {
        let _ = writeln!(
            o,
            "Coarse-network controls: not run (no pretrained checkpoint beside the cells), so whether the coarse network matters here is unknown.\n"
        );
        return o;
    }
    let _ = writeln!(
        o,
        "Does the coarse network matter? Each seed's pretrained model, no training: the fine network on evenly spaced samples (the coarse network's guidance removed), and guided by an untrained coarse network.\n"
    );
    let _ = writeln!(
        o,
        "| seed | views | model | even samples | untrained coarse | all-white |\n|---|---|---|---|---|---|"
    );
    for (seed, c) in &ctx.controls {
        let _ = writeln!(
            o,
            "| {seed} | {} | {:.2} | {:.2} ({:+.2}) | {:.2} ({:+.2}) | {:.2} |",
            c.views,
            c.model_db,
            c.even_db,
            c.even_db - c.model_db,
            c.untrained_coarse_db,
            c.untrained_coarse_db - c.model_db,
            c.white_db
        );
    }
    if let (Some(cost), Some(wrong)) = (ctx.guidance_removed_db(), ctx.untrained_coarse_cost_db()) {
        let verdict = if cost >= COARSE_MATTERS_DB {
            "the coarse network matters: its tolerance claims are testable"
        } else {
            "the coarse network's guidance is worth less than 1 dB here: the claims about its tolerance (a, b-coarse, c, d, e) are untestable at this scale"
        };
        let _ = writeln!(
            o,
            "\nRemoving the coarse network's guidance (evenly spaced samples) costs {cost:.2} dB, an untrained coarse network as the guide {wrong:.2} dB; the first is the gate: {verdict}.\n"
        );
    }
    o
}

/// How convergence is judged on `rows`, with the checkpoint noise measured on them.
pub fn convergence_line(rows: &[Row]) -> String {
    let seeds = Summary::per_seed(rows, Protocol::Final);
    let noise = Summary::noise(seeds.values());
    let measured = match noise {
        Some(n) => format!(
            "the checkpoint noise, the pooled residual of those lines over {} retrained curves ({} degrees of freedom), is **{:.3} dB**",
            n.curves, n.dof, n.sd_db
        ),
        None => "the checkpoint noise could not be measured (no curve has three checkpoints in its last half), so the material bar alone applies".into(),
    };
    format!(
        "a retrained value has not converged when the least-squares line through its checkpoints in the last half of retraining gains more than {MATERIAL_DB} dB across that half and more than {SIGNIFICANCE} standard errors of that gain at the checkpoint noise; {measured}."
    )
}

/// The one-screen table of every claim under every protocol.
pub fn glance(rows: &[Row], ctx: &Context) -> String {
    let criteria = ctx.criteria();
    let by_protocol: Vec<Vec<Claim>> = Protocol::ALL
        .iter()
        .map(|&p| claims_of_rows(rows, p, &criteria))
        .collect();
    let before = all_claims(&Summary::from_rows(rows, Protocol::MaxOverCheckpoints));
    let mut o = String::from("## Verdicts at a glance\n\n");
    let floor = match ctx.white_db {
        Some(w) => format!(
            "a value below {:.2} dB (the all-white image's {w:.2} dB on the same views, + {}) has collapsed",
            w + criteria.collapse_margin_db,
            criteria.collapse_margin_db
        ),
        None => "collapse not judged (the all-white PSNR is unknown)".into(),
    };
    let _ = writeln!(
        o,
        "A comparison is judged per seed, only where no compared value has collapsed or is still rising: {floor}; {} Seeds are paired (same pretrained model): a comparison holds when its margin has the rule's sign on every seed, or its mean exceeds twice its standard error. A claim fails if one testable comparison fails, and passes when more than half of its comparisons were testable and all of those hold (otherwise NO DATA, with the count); a comparison judged on one seed of several says so. The last column is the verdict on the tables as they are (seeds averaged, nothing excluded) under the paper's protocol.\n",
        convergence_line(rows)
    );
    o.push_str(&controls_section(ctx));
    let _ = writeln!(
        o,
        "| claim | the paper's words | max over checkpoints | final | val-selected | testable (max) | deciding comparison (max) | as the tables are |\n|---|---|---|---|---|---|---|---|"
    );
    for (i, c) in by_protocol[0].iter().enumerate() {
        let v: Vec<&str> = by_protocol.iter().map(|cs| stated(&cs[i], ctx).label()).collect();
        let _ = writeln!(
            o,
            "| **{}** | {} ({}) | {} | {} | {} | {} | {} | {} |",
            c.id,
            c.quote,
            c.section,
            v[0],
            v[1],
            v[2],
            testable(c, ctx),
            c.deciding.replace('|', "/"),
            before[i].verdict.label()
        );
    }
    o.push('\n');
    o
}

/// Every claim's rule and evidence, per protocol.
pub fn details(rows: &[Row], ctx: &Context) -> String {
    let mut o = String::new();
    for p in Protocol::ALL {
        let _ = writeln!(o, "## The paper's claims, protocol `{}`\n", p.name());
        for c in claims_of_rows(rows, p, &ctx.criteria()) {
            let _ = writeln!(
                o,
                "- **{}** ({}, {}) \"{}\" — rule: {}\n  - {}\n  - {}",
                stated(&c, ctx).label(),
                c.id,
                c.section,
                c.quote,
                c.statement,
                c.head,
                c.checks.join("\n  - ")
            );
        }
        o.push('\n');
    }
    o
}
