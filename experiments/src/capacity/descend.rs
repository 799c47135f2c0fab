//! Below the grid's edge: at equal training work the smallest size of a grid often wins (it
//! trains for the most steps), and then the grid cannot say whether a smaller one would do
//! better. Descending trains the best model's smaller neighbours that are missing (half the
//! width, half the depth, half the samples: [`Size::below`]), then those of the new best,
//! round after round, until halving any axis of the best has been tried and lost or the
//! rounds run out.

use anyhow::Result;

use super::{CapacityRow, Job, Kind, Size, Sweep, SweepScene};

/// The sizes to train next on `scene`: the smaller neighbours of its best dense model (the
/// highest test PSNR among cells that trained) that no dense row of the scene has. Empty when
/// every neighbour has a row (each was tried and, since the best is the best, lost) or when
/// nothing trained.
pub fn next_below(rows: &[CapacityRow], scene: &str) -> Vec<Size> {
    let dense = || rows.iter().filter(|r| r.scene == scene && r.kind == Kind::Dense);
    let Some(best) = dense()
        .filter(|r| r.status.is_ok() && r.psnr_test.is_finite())
        .max_by(|a, b| a.psnr_test.total_cmp(&b.psnr_test))
    else {
        return Vec::new();
    };
    best.size()
        .below()
        .into_iter()
        .filter(|s| !dense().any(|r| r.size() == *s))
        .collect()
}

/// Up to `rounds` rounds below the edge on every scene, appending each round's finished rows
/// to `rows`. `step` gets each round's (scene index, job) pairs before their rows are read:
/// a training run trains them ([`Sweep::run_pairs`], resumable like every cell), `--retime`
/// renders them again, `--report` does nothing, so that the rounds a training run made are
/// found again from its cells alone. Stops early when no scene has a size to try or a round
/// finds no finished cell.
///
/// # Errors
/// What `step` returns, or a cell file that cannot be read.
pub fn descend(
    sweep: &Sweep,
    scenes: &[SweepScene],
    rows: &mut Vec<CapacityRow>,
    rounds: usize,
    mut step: impl FnMut(&[(usize, Job)]) -> Result<()>,
) -> Result<()> {
    for _ in 0..rounds {
        let pairs: Vec<(usize, Job)> = scenes
            .iter()
            .enumerate()
            .flat_map(|(i, s)| next_below(rows, &s.name).into_iter().map(move |z| (i, Job::Dense(z))))
            .collect();
        if pairs.is_empty() {
            break;
        }
        step(&pairs)?;
        let before = rows.len();
        for (i, job) in &pairs {
            rows.extend(sweep.finished(&scenes[*i], job)?);
        }
        if rows.len() == before {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capacity::choice::tests::row as base_row;
    use crate::capacity::Outcome;

    fn row(scene: &str, size: &str, psnr: f64) -> CapacityRow {
        let s: Size = size.parse().unwrap();
        let mut r = base_row(scene, &format!("{scene}-{size}"), 0, psnr);
        (r.width, r.depth, r.n_coarse, r.n_fine) = (s.width, s.depth, s.n_coarse, s.n_fine);
        r
    }

    #[test]
    fn the_next_sizes_are_the_missing_halvings_of_each_scenes_best() {
        let mut rows = vec![
            row("a", "4x16-16+32", 24.0),
            row("a", "4x64-32+64", 20.0),
            row("a", "4x8-16+32", 23.0),
            row("b", "4x64-32+64", 30.0),
            row("b", "4x16-16+32", 25.0),
        ];
        let ids = |v: Vec<Size>| v.iter().map(Size::id).collect::<Vec<_>>();
        // a: 4x8 is trained (and lost), so depth and samples are left; b's best is the big one.
        assert_eq!(ids(next_below(&rows, "a")), ["2x16-16+32", "4x16-8+16"]);
        assert_eq!(ids(next_below(&rows, "b")), ["4x32-32+64", "2x64-32+64", "4x64-16+32"]);
        // Once every halving has a row (a collapsed one counts as tried), nothing is left.
        rows.push(row("a", "2x16-16+32", 21.0));
        let mut collapsed = row("a", "4x16-8+16", f64::NAN);
        collapsed.status = Outcome::Stopped("training collapsed".into());
        rows.push(collapsed);
        assert!(next_below(&rows, "a").is_empty());
        // A new best moves the search below it; a scene with nothing trained has none.
        rows.push(row("a", "4x8-8+16", 26.0));
        assert_eq!(ids(next_below(&rows, "a")), ["4x4-8+16", "2x8-8+16", "4x8-4+8"]);
        assert!(next_below(&rows, "none").is_empty());
    }
}
