//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The shipped 100x100 lego scene.
pub fn lego() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/lego_100")
}

/// Snapshots `content` as `golden/<name>.snap` (insta).
pub fn golden(name: &str, content: &str) {
    insta::with_settings!({ snapshot_path => Path::new(env!("CARGO_MANIFEST_DIR")).join("golden"), prepend_module_to_snapshot => false }, {
        insta::assert_snapshot!(name, content);
    });
}
