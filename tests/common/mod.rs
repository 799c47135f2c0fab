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
