//! `scales`: replays at several scales side by side with the paper (`scales.md`).

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::analysis::scales::{markdown, Scale};

/// Loads each replay folder, writes the comparison to `out` atomically and prints it.
///
/// # Errors
/// A folder that is not a merged replay, or `out` that cannot be written.
pub fn scales_cmd(replays: &[PathBuf], out: &Path) -> Result<()> {
    let scales = replays.iter().map(|d| Scale::load(d)).collect::<Result<Vec<_>>>()?;
    let md = markdown(&scales);
    nerf::write_atomic(out, md.as_bytes())?;
    print!("{md}");
    Ok(())
}
