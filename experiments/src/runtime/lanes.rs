//! Jobs run at once in lanes, each lane on its own share of the worker threads.

use anyhow::Result;

/// Calls `f` on every item, `jobs` at a time, each lane on `threads / jobs` worker threads
/// (at least one). `jobs = 1` runs on the caller's pool, where matrix products spread over
/// every thread. The first error stops the lanes from taking more items and is returned.
///
/// Small layers scale poorly over threads, so on two cores two single-threaded jobs finish
/// more work per hour than one job on both. A job's numbers may depend on its thread count,
/// never on which jobs ran beside it or in what order.
pub fn run_in_lanes<T: Sync>(items: &[T], jobs: usize, f: impl Fn(&T) -> Result<()> + Sync) -> Result<()> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::SeqCst};
    let jobs = jobs.max(1);
    let per_job = (rayon::current_num_threads() / jobs).max(1);
    let (next, stop) = (AtomicUsize::new(0), AtomicBool::new(false));
    let lane = || -> Result<()> {
        let pool = (jobs > 1)
            .then(|| rayon::ThreadPoolBuilder::new().num_threads(per_job).build())
            .transpose()?;
        while !stop.load(SeqCst) {
            let Some(item) = items.get(next.fetch_add(1, SeqCst)) else {
                break;
            };
            let done = match &pool {
                Some(p) => p.install(|| f(item)),
                None => f(item),
            };
            if done.is_err() {
                stop.store(true, SeqCst);
                return done;
            }
        }
        Ok(())
    };
    let lanes = jobs.min(items.len()).max(1);
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..lanes).map(|_| s.spawn(lane)).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a worker panicked"))))
            .collect()
    });
    results.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_runs_once_and_an_error_stops_the_rest() {
        let seen = std::sync::Mutex::new(Vec::new());
        run_in_lanes(&[1, 2, 3, 4, 5], 2, |&i| {
            seen.lock().unwrap().push((i, rayon::current_num_threads()));
            Ok(())
        })
        .unwrap();
        let mut s = seen.into_inner().unwrap();
        s.sort();
        let per = (rayon::current_num_threads() / 2).max(1);
        assert_eq!(s, (1..=5).map(|i| (i, per)).collect::<Vec<_>>());
        let e = run_in_lanes(
            &[1, 2, 3],
            1,
            |&i| if i == 2 { anyhow::bail!("item {i}") } else { Ok(()) },
        );
        assert_eq!(e.unwrap_err().to_string(), "item 2");
    }
}
