//! Sweeps at several training budgets set side by side by the work their training did: which
//! size gives the best PSNR for a given number of training multiply-adds. At equal steps a
//! wider field learns faster, so the capacity sweep's own curve need not saturate; at equal
//! training work a narrower field can take more steps, and this says which wins.

use crate::capacity::Kind;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::capacity::CapacityRow;
use crate::plots::{self, Chart, Series};

/// One dense size trained at one budget: a point of PSNR against training work.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BudgetPoint {
    pub scene: String,
    /// Depth x width and samples, e.g. `4x64 32+64`.
    pub size: String,
    /// What `size` says, to sort by: depth, width, coarse and fine samples.
    #[serde(skip)]
    pub key: (usize, usize, usize, usize),
    pub steps: usize,
    pub rays_per_step: usize,
    /// The sweep's `--work`, when every size of it had the same training work.
    pub work_budget: Option<f64>,
    /// The row's [`CapacityRow::train_macs`].
    pub train_macs: u64,
    pub psnr_test: f64,
    pub train_s: f64,
    pub render_ms: f64,
    /// Whether no other point of the scene reached at least this PSNR with no more work.
    pub frontier: bool,
}

impl BudgetPoint {
    /// The budget: `steps x rays` for a sweep at equal steps, `equal work W TMAC` for one at
    /// equal work (`--work`), whose sizes each trained their own number of steps.
    pub fn budget(&self) -> String {
        match self.work_budget {
            Some(w) => format!("equal work {:.1} TMAC", w / 1e12),
            None => format!("{} x {}", self.steps, self.rays_per_step),
        }
    }
}

/// Work within this factor counts as equal on the frontier: under `--work` each size's
/// steps are rounded, so equal budgets differ in their last digits.
const SAME_WORK: f64 = 1.02;

/// The dense rows that trained, as points, with each scene's Pareto frontier of (training
/// work, PSNR) marked; in scene order, then by size, then by work.
///
/// # Errors
/// A dense row without `train_macs` (written before the field: `capacity --retime` fills it),
/// or the same cell at the same budget twice.
pub fn points(rows: &[CapacityRow]) -> Result<Vec<BudgetPoint>> {
    let mut pts: Vec<BudgetPoint> = Vec::new();
    for r in rows.iter().filter(|r| r.kind == Kind::Dense && r.status.is_ok()) {
        if r.train_macs == 0 {
            bail!(
                "cell {} ({} x {}) has no train_macs: its sweep was written before the field; run the same `experiments capacity` command with --retime on it",
                r.cell,
                r.steps,
                r.rays_per_step
            );
        }
        let size = format!("{}x{} {}+{}", r.depth, r.width, r.n_coarse, r.n_fine);
        if pts.iter().any(|p| {
            p.scene == r.scene
                && p.size == size
                && (p.steps, p.rays_per_step, p.work_budget) == (r.steps, r.rays_per_step, r.work_budget)
        }) {
            bail!(
                "cell {} at {} x {} is given twice (the same sweep passed twice?)",
                r.cell,
                r.steps,
                r.rays_per_step
            );
        }
        pts.push(BudgetPoint {
            scene: r.scene.clone(),
            size,
            key: (r.depth, r.width, r.n_coarse, r.n_fine),
            steps: r.steps,
            rays_per_step: r.rays_per_step,
            work_budget: r.work_budget,
            train_macs: r.train_macs,
            psnr_test: r.psnr_test,
            train_s: r.train_s,
            render_ms: r.render_ms,
            frontier: false,
        });
    }
    let scenes = scene_order(&pts);
    let mut out = Vec::new();
    for s in scenes {
        let mut group: Vec<BudgetPoint> = pts.iter().filter(|p| p.scene == s).cloned().collect();
        let xy: Vec<(f64, f64)> = group.iter().map(|p| (p.train_macs as f64, p.psnr_test)).collect();
        for i in plots::pareto_front(&xy) {
            // Not on the frontier when another point did better for the same work.
            let (w, q) = xy[i];
            group[i].frontier = !xy.iter().any(|&(w2, q2)| q2 > q && w2 <= w * SAME_WORK);
        }
        group.sort_by_key(|p| (p.key, p.train_macs));
        out.extend(group);
    }
    Ok(out)
}

/// Scenes in the order they first appear.
pub fn scene_order(pts: &[BudgetPoint]) -> Vec<String> {
    crate::analysis::tables::first_seen(pts.iter().map(|p| p.scene.clone()))
}

/// A scene's points grouped by size, in the order [`points`] leaves them.
fn by_size<'a>(group: &[&'a BudgetPoint]) -> Vec<(&'a str, Vec<&'a BudgetPoint>)> {
    let mut sizes: Vec<(&str, Vec<&BudgetPoint>)> = Vec::new();
    for p in group {
        match sizes.iter_mut().find(|(s, _)| *s == p.size) {
            Some((_, at)) => at.push(p),
            None => sizes.push((p.size.as_str(), vec![p])),
        }
    }
    sizes
}

/// The report: per scene, each size's PSNR and training work at every budget, the best size
/// at each budget (equal steps), and the frontier (equal work).
pub fn markdown(pts: &[BudgetPoint]) -> String {
    let mut md = String::from(
        "# PSNR against training work\n\nDense models of capacity sweeps run at different budgets. Training work is estimated as 3x the forward pass's multiply-adds for every ray and sample trained (`train_macs`); unlike seconds it does not depend on what ran beside a cell. The frontier holds the points that no other point beats with no more work: what to train for a given amount of it.\n",
    );
    for scene in scene_order(pts) {
        let group: Vec<&BudgetPoint> = pts.iter().filter(|p| p.scene == scene).collect();
        // Budgets as columns, by the least work any size did under them.
        let mut budgets: Vec<(u64, String)> = Vec::new();
        for p in &group {
            match budgets.iter_mut().find(|b| b.1 == p.budget()) {
                Some(b) => b.0 = b.0.min(p.train_macs),
                None => budgets.push((p.train_macs, p.budget())),
            }
        }
        budgets.sort();
        let budgets: Vec<String> = budgets.into_iter().map(|b| b.1).collect();
        md.push_str(&format!("\n## {scene}\n\n| size |"));
        for b in &budgets {
            md.push_str(&format!(" {b}: PSNR | TMAC |"));
        }
        md.push_str("\n|---|");
        md.push_str(&"---|---|".repeat(budgets.len()));
        md.push('\n');
        for (size, at) in by_size(&group) {
            md.push_str(&format!("| {size} |"));
            for b in &budgets {
                match at.iter().find(|p| p.budget() == *b) {
                    Some(p) => md.push_str(&format!(" {:.2} | {:.1} |", p.psnr_test, p.train_macs as f64 / 1e12)),
                    None => md.push_str(" | |"),
                }
            }
            md.push('\n');
        }
        md.push_str("\nBest at each budget:\n\n");
        for b in &budgets {
            let best = group
                .iter()
                .filter(|p| p.budget() == *b)
                .max_by(|x, y| x.psnr_test.total_cmp(&y.psnr_test))
                .expect("a budget has a point");
            md.push_str(&format!(
                "- {b}: {} ({} steps x {} rays) at {:.2} dB, {:.1} TMAC\n",
                best.size,
                best.steps,
                best.rays_per_step,
                best.psnr_test,
                best.train_macs as f64 / 1e12
            ));
        }
        md.push_str("\nFrontier (best for the training work):\n\n| training TMAC | size | budget | PSNR | training s | render ms |\n|---|---|---|---|---|---|\n");
        let mut front: Vec<&&BudgetPoint> = group.iter().filter(|p| p.frontier).collect();
        front.sort_by_key(|p| p.train_macs);
        for p in front {
            md.push_str(&format!(
                "| {:.1} | {} | {} | {:.2} | {:.0} | {:.0} |\n",
                p.train_macs as f64 / 1e12,
                p.size,
                p.budget(),
                p.psnr_test,
                p.train_s,
                p.render_ms
            ));
        }
    }
    md
}

/// PSNR against training work (log scale), one line per size through its budgets, the
/// frontier marked.
pub fn chart(scene: &str, pts: &[BudgetPoint]) -> Chart {
    let mut c = Chart::new(
        format!("{scene}: PSNR against training work"),
        "training multiply-adds (TMAC, log scale)",
        "test PSNR (dB)",
    );
    c.log_x = true;
    let group: Vec<&BudgetPoint> = pts.iter().filter(|p| p.scene == scene).collect();
    for (size, at) in by_size(&group) {
        let xy = at.iter().map(|p| (p.train_macs as f64 / 1e12, p.psnr_test)).collect();
        c.series.push(Series::line(size, xy));
    }
    c.marked = group
        .iter()
        .filter(|p| p.frontier)
        .map(|p| (p.train_macs as f64 / 1e12, p.psnr_test))
        .collect();
    c.marked_name = "frontier".into();
    c
}

/// Reads the rows of every sweep: a folder's `capacity.csv`, or a CSV file of that format
/// given by name (a sweep's table kept in a record under another name).
///
/// # Errors
/// A folder without a readable `capacity.csv`, a file that cannot be read, a malformed row.
pub fn read_sweeps(sweeps: &[PathBuf]) -> Result<Vec<CapacityRow>> {
    let mut rows = Vec::new();
    for d in sweeps {
        if !d.exists() {
            bail!(
                "no sweep at {} (a sweep's folder, holding capacity.csv, or a capacity CSV file)",
                d.display()
            );
        }
        let path = if d.is_dir() { d.join("capacity.csv") } else { d.clone() };
        let mut r = csv::Reader::from_path(&path).with_context(|| format!("cannot read {}", path.display()))?;
        for row in r.deserialize() {
            rows.push(row.with_context(|| format!("malformed row in {}", path.display()))?);
        }
    }
    Ok(rows)
}

/// The sweeps' paths as one comma-separated string, for messages.
pub fn list(sweeps: &[PathBuf]) -> String {
    sweeps
        .iter()
        .map(|d| d.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(width: usize, steps: usize, macs_t: f64, psnr: f64) -> CapacityRow {
        CapacityRow {
            scene: "s".into(),
            cell: format!("s-4x{width}-32+64"),
            width,
            depth: 4,
            n_coarse: 32,
            n_fine: 64,
            seed: 0,
            steps,
            rays_per_step: 512,
            kind: Kind::Dense,
            from: String::new(),
            target_sparsity: 0.0,
            params: width,
            nonzero_params: width,
            macs_per_image: 1,
            nonzero_macs_per_image: 1,
            psnr_test: psnr,
            ssim_test: 0.5,
            train_s: steps as f64,
            train_macs: (macs_t * 1e12) as u64,
            render_ms: 1.0,
            threads: 1,
            render_threads: 1,
            status: crate::capacity::Outcome::Ok,
            work_budget: None,
        }
    }

    /// The small model at four times the steps beats the large one at equal work; the large
    /// one at its longer budget is the best overall.
    fn table() -> Vec<CapacityRow> {
        vec![
            row(64, 1000, 10.0, 18.0),
            row(64, 4000, 40.0, 20.0),
            row(256, 1000, 40.0, 19.5),
            row(256, 4000, 160.0, 21.0),
            // Collapsed models and pruned ones are left out.
            CapacityRow {
                status: crate::capacity::Outcome::Stopped("collapsed".into()),
                work_budget: None,
                psnr_test: f64::NAN,
                ..row(16, 1000, 1.0, 0.0)
            },
            CapacityRow {
                kind: Kind::OneShot,
                train_macs: 0,
                ..row(256, 1000, 0.0, 25.0)
            },
        ]
    }

    #[test]
    fn the_frontier_is_the_best_for_the_work() {
        let pts = points(&table()).unwrap();
        assert_eq!(pts.len(), 4);
        let front: Vec<(String, usize)> = pts
            .iter()
            .filter(|p| p.frontier)
            .map(|p| (p.size.clone(), p.steps))
            .collect();
        assert_eq!(
            front,
            [
                ("4x64 32+64".to_string(), 1000),
                ("4x64 32+64".to_string(), 4000),
                ("4x256 32+64".to_string(), 4000)
            ]
        );
        let md = markdown(&pts);
        assert!(
            md.contains("- 1000 x 512: 4x256 32+64 (1000 steps x 512 rays) at 19.50 dB"),
            "{md}"
        );
        assert!(md.contains("| 40.0 | 4x64 32+64 | 4000 x 512 | 20.00 |"), "{md}");
        assert!(!md.contains("| 40.0 | 4x256"), "{md}");
        let c = chart("s", &pts);
        assert_eq!(c.series.len(), 2);
        assert_eq!(c.marked.len(), 3);
    }

    /// A sweep at equal work is one budget, whatever steps each size took, and of two sizes
    /// that did the same work (to the rounding of their steps) only the better is on the
    /// frontier.
    #[test]
    fn an_equal_work_sweep_is_one_budget_and_ties_in_work_go_to_the_better() {
        let at = |width, steps, macs_t, psnr| CapacityRow {
            work_budget: Some(1e13),
            ..row(width, steps, macs_t, psnr)
        };
        let pts = points(&[at(64, 3000, 10.0, 19.0), at(256, 190, 9.9, 12.0)]).unwrap();
        assert_eq!(pts.iter().filter(|p| p.frontier).count(), 1);
        assert!(pts.iter().find(|p| p.frontier).unwrap().size.starts_with("4x64"));
        let md = markdown(&pts);
        assert!(md.contains("| size | equal work 10.0 TMAC: PSNR | TMAC |\n"), "{md}");
        assert!(
            md.contains("- equal work 10.0 TMAC: 4x64 32+64 (3000 steps x 512 rays) at 19.00 dB"),
            "{md}"
        );
    }

    #[test]
    fn rows_without_training_work_or_given_twice_are_refused() {
        let mut t = table();
        t[0].train_macs = 0;
        assert!(points(&t).unwrap_err().to_string().contains("--retime"));
        let mut t = table();
        t.push(t[0].clone());
        assert!(points(&t).unwrap_err().to_string().contains("given twice"));
    }
}
