//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The shipped 100x100 lego scene.
pub fn lego() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lego_100")
}

/// Deterministic sample positions (`n_rays * per_ray` points in [-1.5, 1.5]^3) and one
/// unit view direction per ray, for comparing field evaluations on the same samples.
pub fn sample_points(per_ray: usize, n_rays: usize) -> (Vec<f32>, Vec<f32>) {
    let pts = (0..per_ray * n_rays * 3)
        .map(|i| (i as f32 * 0.37).sin() * 1.5)
        .collect();
    let view = (0..n_rays)
        .flat_map(|r| {
            let a = r as f32 * 0.1;
            [a.cos() * 0.6, a.sin() * 0.6, 0.8]
        })
        .collect();
    (pts, view)
}

/// Snapshots `content` as `golden/<name>.snap` (insta).
pub fn golden(name: &str, content: &str) {
    insta::with_settings!({ snapshot_path => Path::new(env!("CARGO_MANIFEST_DIR")).join("golden"), prepend_module_to_snapshot => false }, {
        insta::assert_snapshot!(name, content);
    });
}

/// What a run's floating-point results depend on besides the code: the product kernel and
/// the worker threads (each splits a batch at fixed points).
pub fn arithmetic() -> String {
    format!(
        "kernel: {}, threads: {}",
        nerf::kernels::Kernel::detect().name(),
        rayon::current_num_threads()
    )
}

/// Snapshots a CSV table of PSNRs, to 0.01 dB, as `golden/<name>.snap`, its first line the
/// [`arithmetic`] it was recorded with. Under that arithmetic the run is bit-for-bit
/// deterministic, so the table must match exactly (insta). Under another (a CPU with other
/// kernels, another thread count) rounding differs and retraining amplifies it, so each
/// value must lie within `tol_db` of the recorded one, and the shape and every label must
/// match. `INSTA_UPDATE` set (e.g. `always`) re-records on this arithmetic.
pub fn golden_psnr(name: &str, csv: &str, tol_db: f64) {
    let here = arithmetic();
    let content = format!("{here}\n{csv}");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("golden/{name}.snap"));
    let recorded = std::fs::read_to_string(&path).ok().and_then(|s| {
        // insta's file: a front matter between two `---` lines, then the content.
        let body = s.splitn(3, "---\n").nth(2)?.to_string();
        Some(body)
    });
    let Some(body) = recorded.filter(|b| std::env::var_os("INSTA_UPDATE").is_none() && !b.starts_with(&here)) else {
        return golden(name, &content);
    };
    let mut lines = body.lines();
    let theirs = lines.next().unwrap_or("");
    let want: Vec<&str> = lines.filter(|l| !l.is_empty()).collect();
    let got: Vec<&str> = csv.lines().filter(|l| !l.is_empty()).collect();
    assert_eq!(
        got.len(),
        want.len(),
        "{name}: {} rows, recorded {}",
        got.len(),
        want.len()
    );
    let mut worst = (0.0f64, String::new());
    for (g, w) in got.iter().zip(&want) {
        let (gc, wc): (Vec<&str>, Vec<&str>) = (g.split(',').collect(), w.split(',').collect());
        assert_eq!(gc.len(), wc.len(), "{name}: row {g:?} against recorded {w:?}");
        for (i, (a, b)) in gc.iter().zip(&wc).enumerate() {
            match (a.parse::<f64>(), b.parse::<f64>()) {
                // Both blank (NaN) agree; one NaN against a number is off by infinity.
                (Ok(x), Ok(y)) if i > 0 && !(x.is_nan() && y.is_nan()) => {
                    let d = if x.is_nan() || y.is_nan() {
                        f64::INFINITY
                    } else {
                        (x - y).abs()
                    };
                    if d > worst.0 {
                        worst = (d, format!("{x} against {y} in row {w:?}"));
                    }
                }
                _ => assert_eq!(a, b, "{name}: label of row {w:?}"),
            }
        }
    }
    assert!(
        worst.0 <= tol_db,
        "{name}: off by {:.2} dB ({}), over {tol_db} dB; recorded under {theirs}, run under {here}",
        worst.0,
        worst.1
    );
}

/// Every file under `dir`, recursively (none where `dir` cannot be read).
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// Every `.rs` file under `dir`, recursively.
pub fn rust_files_under(dir: &Path) -> Vec<PathBuf> {
    files_under(dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x == "rs"))
        .collect()
}
