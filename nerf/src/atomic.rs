//! Files written atomically (a sibling temp file, fsync, rename, the folder synced): every
//! result, checkpoint and image this crate writes goes through [`write_atomic`].

use std::path::Path;

use crate::error::{io_err, NerfError, Result};

/// A temporary file beside the target, created with the mode `File::create` gives (0666 less
/// the umask) rather than tempfile's private 0600, so results others should read stay
/// readable once renamed.
fn sibling_temp(dir: &Path) -> std::io::Result<tempfile::NamedTempFile> {
    let mut b = tempfile::Builder::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        b.permissions(std::fs::Permissions::from_mode(0o666));
    }
    b.tempfile_in(dir)
}

/// Writes `bytes` to `path` atomically: a sibling temp file, fsync, rename. (atomic-write-file
/// was tried here and refused: it leaves its temporary file when the rename fails; see
/// `docs/crates-tried-2026-12-18.md`.)
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    // A uniquely named temporary file in the same folder (so the rename is atomic and two
    // writers of one path never share it), removed on any failure when it drops.
    let write_err = |source| NerfError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = sibling_temp(dir).map_err(write_err)?;
    tmp.as_file_mut().write_all(bytes).map_err(write_err)?;
    tmp.as_file().sync_all().map_err(write_err)?;
    tmp.persist(path).map_err(|e| write_err(e.error))?;
    // The rename itself made durable: sync the folder (where the platform allows opening one).
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
