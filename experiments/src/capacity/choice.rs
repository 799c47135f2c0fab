//! The choice of what a scene needs from a capacity sweep's rows: the smallest model within
//! a tolerance of the best, or the smallest at a fixed PSNR, flagged when the largest model was
//! chosen (the curve did not saturate); and `size`'s recommendation.

use crate::capacity::Kind;
use anyhow::{bail, Result};
use serde::Serialize;

use crate::capacity::{CapacityRow, Size};

/// The smallest model of a scene within `tolerance_db` of its best.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Choice {
    pub scene: String,
    pub tolerance_db: f64,
    pub chosen: String,
    pub width: usize,
    pub depth: usize,
    pub n_coarse: usize,
    pub n_fine: usize,
    pub psnr_test: f64,
    pub best: String,
    pub best_psnr_test: f64,
    pub macs_per_image: u64,
    /// The chosen model's multiply-adds as a fraction of the best one's.
    pub macs_vs_best: f64,
    pub render_ms: f64,
    pub params: usize,
    /// How the chosen model was trained: steps of `rays_per_step` rays, in `train_s` seconds
    /// on the sweep's machine (beside the sweep's other lanes).
    pub steps: usize,
    pub rays_per_step: usize,
    pub train_s: f64,
}

impl Choice {
    /// One line: the scene, the chosen model against the best, and what it saves.
    pub fn summary(&self) -> String {
        self.line(&format!("within {:.1} dB", self.tolerance_db))
    }

    /// The summary's line under another rule's name (`at least 30.0 dB`).
    fn line(&self, rule: &str) -> String {
        format!(
            "{} ({rule}): {} at {:.2} dB (best {} at {:.2} dB), {:.3} GMAC/image ({:.0}% of the best's), {:.0} ms/image, {} params; trained {} steps x {} rays in {:.0} s",
            self.scene,
            self.chosen,
            self.psnr_test,
            self.best,
            self.best_psnr_test,
            self.macs_per_image as f64 / 1e9,
            100.0 * self.macs_vs_best,
            self.render_ms,
            self.params,
            self.steps,
            self.rays_per_step,
            self.train_s
        )
    }

    fn new(tolerance_db: f64, chosen: &CapacityRow, best: &CapacityRow) -> Self {
        Choice {
            scene: chosen.scene.clone(),
            tolerance_db,
            chosen: chosen.cell.clone(),
            width: chosen.width,
            depth: chosen.depth,
            n_coarse: chosen.n_coarse,
            n_fine: chosen.n_fine,
            psnr_test: chosen.psnr_test,
            best: best.cell.clone(),
            best_psnr_test: best.psnr_test,
            macs_per_image: chosen.macs_per_image,
            macs_vs_best: chosen.macs_per_image as f64 / best.macs_per_image as f64,
            render_ms: chosen.render_ms,
            params: chosen.params,
            steps: chosen.steps,
            rays_per_step: chosen.rays_per_step,
            train_s: chosen.train_s,
        }
    }
}

/// Per scene (in order of first appearance): its best dense model, and the dense model with
/// the fewest multiply-adds per image (then fewest parameters) whose PSNR is at least
/// `floor(best PSNR)`, if any. Pruned rows, rows whose training failed and non-finite PSNRs
/// are ignored.
fn cheapest_above(rows: &[CapacityRow], floor: impl Fn(f64) -> f64) -> Vec<(&CapacityRow, Option<&CapacityRow>)> {
    crate::analysis::tables::first_seen(rows.iter().map(|r| r.scene.as_str()))
        .into_iter()
        .filter_map(|scene| {
            let ok: Vec<&CapacityRow> = rows
                .iter()
                .filter(|r| r.scene == scene && r.kind == Kind::Dense && r.status.is_ok() && r.psnr_test.is_finite())
                .collect();
            let best = *ok.iter().max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))?;
            let min = floor(best.psnr_test);
            let chosen = ok
                .iter()
                .filter(|r| r.psnr_test >= min)
                .min_by_key(|r| (r.macs_per_image, r.params, r.cell.clone()))
                .copied();
            Some((best, chosen))
        })
        .collect()
}

/// Per scene (in order of first appearance), the dense model with the fewest multiply-adds
/// per image (then fewest parameters) whose PSNR is within `tolerance_db` of the scene's best
/// dense model. Pruned rows, rows whose training failed and non-finite PSNRs are ignored.
pub fn choose(rows: &[CapacityRow], tolerance_db: f64) -> Vec<Choice> {
    cheapest_above(rows, |best| best - tolerance_db)
        .into_iter()
        .filter_map(|(best, chosen)| Some(Choice::new(tolerance_db, chosen?, best)))
        .collect()
}

/// The smallest model of a scene that reaches a fixed PSNR, or the scene's best where none did.
#[derive(Clone, Debug, PartialEq)]
pub struct Reach {
    pub scene: String,
    pub target_db: f64,
    pub best: String,
    pub best_psnr_test: f64,
    /// The cheapest model at or above the target; its `tolerance_db` is the best's PSNR less
    /// the target (the relative rule that would make the same choice).
    pub chosen: Option<Choice>,
}

impl Reach {
    /// One line: the scene, the model that reaches the target (or that none did), the best.
    pub fn summary(&self) -> String {
        match &self.chosen {
            Some(c) => c.line(&format!("at least {:.1} dB", self.target_db)),
            None => format!(
                "{} (at least {:.1} dB): no model of the sweep reached it (best {} at {:.2} dB)",
                self.scene, self.target_db, self.best, self.best_psnr_test
            ),
        }
    }
}

/// Per scene (in order of first appearance), the dense model with the fewest multiply-adds
/// per image (then fewest parameters) whose PSNR is at least `target_db`. A fixed quality
/// answers "how small" where a scene's own best is far above what its user needs: on
/// sphere_64 the relative rule measured how closely a size had learned one silhouette.
pub fn reach(rows: &[CapacityRow], target_db: f64) -> Vec<Reach> {
    cheapest_above(rows, |_| target_db)
        .into_iter()
        .map(|(best, chosen)| Reach {
            scene: best.scene.clone(),
            target_db,
            best: best.cell.clone(),
            best_psnr_test: best.psnr_test,
            chosen: chosen.map(|c| Choice::new(best.psnr_test - target_db, c, best)),
        })
        .collect()
}

/// A target PSNR of `--target-db`, checked: finite and between 0 and 100 dB.
pub fn check_target(target_db: f64) -> Result<f64> {
    if !(0.0..=100.0).contains(&target_db) {
        bail!("--target-db must be a PSNR between 0 and 100 dB (got {target_db})");
    }
    Ok(target_db)
}

/// A warning when a choice says less about the scene than about the grid: the chosen model
/// is the most expensive dense model of its scene that trained, so the curve had not
/// flattened within the sizes tried (more capacity still paid); or the scene's best model is
/// its cheapest, so a model smaller than the grid's may do as well or better (under a work
/// budget, a smaller field trains for more steps).
pub fn unsaturated(rows: &[CapacityRow], c: &Choice) -> Option<String> {
    let trained = || {
        rows.iter()
            .filter(|r| r.scene == c.scene && r.kind == Kind::Dense && r.status.is_ok() && r.psnr_test.is_finite())
    };
    let largest = trained().max_by_key(|r| r.macs_per_image)?;
    let smallest = trained().min_by_key(|r| r.macs_per_image)?;
    if largest.cell == c.chosen && smallest.cell != c.chosen {
        return Some(format!(
            "not saturated: {} is the largest model that trained; the scene may need more, or the budget ({} steps x {} rays) may be too short for smaller models to catch up (a sweep at another --steps/--rays and `experiments budget` set the sizes by training work)",
            c.chosen, largest.steps, largest.rays_per_step
        ));
    }
    (smallest.cell == c.best && largest.cell != smallest.cell).then(|| {
        // The next sizes down that the sweep has not trained.
        let next: Vec<String> = smallest
            .size()
            .below()
            .iter()
            .filter(|s| !trained().any(|r| r.size() == **s))
            .map(Size::id)
            .collect();
        let hint = if next.is_empty() {
            String::new()
        } else {
            format!("; to look below it: --descend 1, or --grid {}", next.join(","))
        };
        format!(
            "at the grid's edge: the best model, {}, is the smallest that trained; a smaller one may do as well or better at this budget (the grid stops there){hint}",
            c.best
        )
    })
}

/// How `size` picks its recommendation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rule {
    /// The smallest model within this many dB of the sweep's best.
    Within(f64),
    /// The smallest model at or above this PSNR.
    AtLeast(f64),
}

/// What `size` prints under its table: the recommended size and why, with a warning when
/// the sweep could not tell (the largest model chosen); an error when nothing qualifies.
pub fn recommendation(rows: &[CapacityRow], rule: Rule) -> Result<String> {
    let (c, why) = match rule {
        Rule::Within(t) => {
            let Some(c) = choose(rows, t).into_iter().next() else {
                bail!("every model of the sweep failed to train; see the table above");
            };
            let why = format!("within {t:.1} dB of the best, {} at {:.2} dB", c.best, c.best_psnr_test);
            (c, why)
        }
        Rule::AtLeast(t) => {
            let Some(r) = reach(rows, t).into_iter().next() else {
                bail!("every model of the sweep failed to train; see the table above");
            };
            let Some(c) = r.chosen else {
                bail!(
                    "no model of the sweep reached {t:.1} dB (best {} at {:.2} dB): lower --target-db, or sweep a larger --grid or budget",
                    r.best,
                    r.best_psnr_test
                );
            };
            let why = format!(
                "at least {t:.1} dB; the best, {}, has {:.2} dB",
                r.best, r.best_psnr_test
            );
            (c, why)
        }
    };
    let mut out = format!(
        "recommended: width {}, depth {}, {} + {} samples ({:.2} dB, {why}; {:.0}% of its multiply-adds)\n\
         train it for {} steps of {} rays ({:.0} s on the sweep's machine); it renders a test view in {:.0} ms",
        c.width,
        c.depth,
        c.n_coarse,
        c.n_fine,
        c.psnr_test,
        100.0 * c.macs_vs_best,
        c.steps,
        c.rays_per_step,
        c.train_s,
        c.render_ms
    );
    if let Some(w) = unsaturated(rows, &c) {
        out += &format!("\nwarning: {w}");
    }
    Ok(out)
}

#[cfg(test)]
pub(crate) mod tests;
