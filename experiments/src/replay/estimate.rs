//! What is left of a replay, in time, for `plan --resume` and a resumed `replay`: each cell
//! not yet finished is priced by what the same cell (same table, network, method and
//! sparsities) took on the seeds that finished it, the median of them, and a cell no seed has
//! finished yet by the median finished cell. A finished cell that a longer cap retrains
//! further is priced by its own seconds per paper step, to its cap (the rule may stop it
//! sooner; one whose kept model is gone starts again and costs more). Pure: the finished
//! cells' wall seconds come in, a price goes out.

use super::record::{CellResult, CellSpec};

/// A cell left to run.
#[derive(Clone, Copy, Debug)]
pub enum Left<'a> {
    /// Not finished: run from its start (or its save).
    Fresh(&'a CellSpec),
    /// Finished under a shorter stop setting, going on from its last checkpoint to at most
    /// `cap_end` (a paper step).
    Continues { result: &'a CellResult, cap_end: usize },
}

/// A replay's time, spent and left, in cell-seconds (one cell on its own threads).
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// Finished cells and the wall seconds they took, summed.
    pub finished: usize,
    pub finished_s: f64,
    /// The thread counts the finished cells ran at, sorted, each once.
    pub threads: Vec<usize>,
    /// The cells left, priced: how many by the same cell on another seed, how many by the
    /// median finished cell, how many by their own rate to their cap.
    pub left_s: f64,
    pub by_twin: usize,
    pub by_median: usize,
    pub by_own_rate: usize,
    /// Of the cells left, those with a save to resume from: priced whole, so the price is an
    /// upper bound (the caller counts them; 0 here).
    pub partly: usize,
}

/// The same cell on every seed: its id without the seed.
fn twin(spec: &CellSpec) -> &str {
    let suffix = format!("-s{}", spec.seed);
    spec.id.strip_suffix(&suffix).unwrap_or(&spec.id)
}

/// A cell's wall seconds at its last checkpoint, counted from its start (across any resume).
fn wall(r: &CellResult) -> f64 {
    r.rows.iter().map(|row| row.wall_s).fold(0.0, f64::max)
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// What going on from `result` to `cap_end` costs at the seconds per paper step it has run at
/// so far (nothing where it has no steps to go by).
fn continuation(result: &CellResult, cap_end: usize) -> f64 {
    let last = result.rows.iter().map(|r| r.paper_step).max().unwrap_or(0);
    if last == 0 {
        return 0.0;
    }
    wall(result) / last as f64 * cap_end.saturating_sub(last) as f64
}

/// The price of `left` from `finished`; `None` where nothing has finished to price it by.
pub fn estimate(finished: &[CellResult], left: &[Left]) -> Option<Estimate> {
    let all = median(finished.iter().map(wall).collect())?;
    let mut threads: Vec<usize> = finished.iter().map(|r| r.threads).collect();
    threads.sort_unstable();
    threads.dedup();
    let mut e = Estimate {
        finished: finished.len(),
        finished_s: finished.iter().map(wall).sum(),
        threads,
        left_s: 0.0,
        by_twin: 0,
        by_median: 0,
        by_own_rate: 0,
        partly: 0,
    };
    for cell in left {
        match *cell {
            Left::Continues { result, cap_end } => {
                e.left_s += continuation(result, cap_end);
                e.by_own_rate += 1;
            }
            Left::Fresh(spec) => {
                let same = finished
                    .iter()
                    .filter(|r| twin(&r.spec) == twin(spec))
                    .map(wall)
                    .collect();
                match median(same) {
                    Some(s) => {
                        e.left_s += s;
                        e.by_twin += 1;
                    }
                    None => {
                        e.left_s += all;
                        e.by_median += 1;
                    }
                }
            }
        }
    }
    Some(e)
}

/// A duration in the unit a reader plans by: seconds, minutes or hours.
fn duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

impl Estimate {
    /// One line for `plan --resume` and a resumed `replay`, with the time over `jobs` cells
    /// at once.
    pub fn line(&self, jobs: usize) -> String {
        let threads: Vec<String> = self.threads.iter().map(|t| t.to_string()).collect();
        let mut s = format!(
            "time: the {} finished cell(s) took {} of cell time ({} thread(s) each, beside whatever else ran); the cells left about {}",
            self.finished,
            duration(self.finished_s),
            threads.join(" or "),
            duration(self.left_s),
        );
        if jobs > 1 {
            s.push_str(&format!(" ({} at {jobs} at once)", duration(self.left_s / jobs as f64)));
        }
        s.push_str(&format!(
            ": {} priced by the same cell on another seed, {} by the median finished cell",
            self.by_twin, self.by_median
        ));
        if self.by_own_rate > 0 {
            s.push_str(&format!(
                ", {} going on to their cap at their own rate (the rule may stop them sooner)",
                self.by_own_rate
            ));
        }
        if self.partly > 0 {
            s.push_str(&format!(" (at most: {} of them partly done)", self.partly));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::record::{Method, Network, Row, Status, Table};

    fn spec(id: &str, seed: u64) -> CellSpec {
        CellSpec {
            id: format!("{id}-s{seed}"),
            table: Table::A1,
            network: Network::Coarse,
            method: Method::OneShot,
            coarse: 0.5,
            fine: 0.0,
            seed,
        }
    }

    fn done(id: &str, seed: u64, walls: &[f64]) -> CellResult {
        let s = spec(id, seed);
        let rows = walls
            .iter()
            .map(|&wall_s| Row {
                cell: s.id.clone(),
                table: s.table,
                network: s.network,
                method: s.method,
                target_coarse: s.coarse,
                target_fine: s.fine,
                seed,
                step: 0,
                paper_step: 0,
                sparsity_coarse: 0.0,
                sparsity_fine: 0.0,
                nonzero_params: 0,
                removed_frac: 0.0,
                nonzero_macs_per_ray: 0,
                psnr_test: 0.0,
                psnr_val: 0.0,
                ssim_test: 0.0,
                status: Status::Ok,
                wall_s,
            })
            .collect();
        CellResult {
            spec: s,
            config_hash: String::new(),
            status: Status::Ok,
            message: String::new(),
            rows,
            threads: 1,
        }
    }

    #[test]
    fn a_cell_is_priced_by_its_twins_median_else_by_the_median_cell() {
        // A-x took 100 and 300 s on seeds 0 and 1 (its last checkpoint's wall, not the sum);
        // B-y 1200 s on seed 0.
        let finished = vec![
            done("A-x", 0, &[10.0, 100.0]),
            done("A-x", 1, &[300.0]),
            done("B-y", 0, &[1200.0]),
        ];
        let (ax, by, cz) = (spec("A-x", 2), spec("B-y", 1), spec("C-z", 0));
        let e = estimate(&finished, &[Left::Fresh(&ax), Left::Fresh(&by), Left::Fresh(&cz)]).unwrap();
        // A-x: median of 100 and 300; B-y: 1200; C-z: the median of 100, 300, 1200.
        assert_eq!(e.left_s, 200.0 + 1200.0 + 300.0);
        assert_eq!((e.by_twin, e.by_median), (2, 1));
        assert_eq!((e.finished, e.finished_s, e.threads.clone()), (3, 1600.0, vec![1]));
        let line = e.line(2);
        assert!(
            line.contains("the cells left about 28 min (14 min at 2 at once)"),
            "{line}"
        );
        assert!(
            line.contains("2 priced by the same cell on another seed, 1 by the median"),
            "{line}"
        );
    }

    #[test]
    fn nothing_finished_prices_nothing() {
        assert_eq!(estimate(&[], &[Left::Fresh(&spec("A-x", 0))]), None);
        // Nothing left costs nothing.
        let e = estimate(&[done("A-x", 0, &[5.0])], &[]).unwrap();
        assert_eq!((e.left_s, e.by_twin, e.by_median, e.by_own_rate), (0.0, 0, 0, 0));
    }

    #[test]
    fn a_cell_going_on_is_priced_by_its_own_rate_to_its_cap() {
        // 400 s to paper step 40k (the rows' paper steps: 0 and 40k), to go on to 160k:
        // 120k more paper steps at 0.01 s each. Its twin's time does not enter.
        let mut going = done("A-x", 1, &[0.0, 400.0]);
        going.rows[1].paper_step = 40_000;
        let finished = vec![done("A-x", 0, &[5000.0])];
        let e = estimate(
            &finished,
            &[Left::Continues {
                result: &going,
                cap_end: 160_000,
            }],
        )
        .unwrap();
        assert_eq!((e.left_s, e.by_own_rate, e.by_twin), (1200.0, 1, 0));
        assert!(
            e.line(1)
                .ends_with("1 going on to their cap at their own rate (the rule may stop them sooner)"),
            "{}",
            e.line(1)
        );
        // Cells resumed from a save are priced whole: the line says the price is a bound.
        let partly = Estimate { partly: 2, ..e };
        assert!(
            partly.line(1).ends_with("(at most: 2 of them partly done)"),
            "{}",
            partly.line(1)
        );
        // At its cap already: nothing left.
        assert_eq!(continuation(&going, 40_000), 0.0);
    }

    #[test]
    fn the_twin_is_the_id_without_its_own_seed() {
        // A seed of 1 does not strip the "-s1" out of "-s11"'s id, nor a seed-like tail.
        assert_eq!(twin(&spec("A1-coarse-one-shot-90", 11)), "A1-coarse-one-shot-90");
        let mut odd = spec("X", 3);
        odd.id = "X-s30".into();
        assert_eq!(twin(&odd), "X-s30");
    }
}
