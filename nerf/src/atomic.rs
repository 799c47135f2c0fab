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

/// Where in a write [`kill_point`] may end the process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum KillWhen {
    /// The temporary file written and synced, not yet renamed (a kill mid-save).
    BeforeRename,
    /// Right after the rename (a kill at a save's boundary).
    AfterRename,
}

/// The kill point `CFP_KILL_AT` names, parsed once: `<path suffix>:<n>:<before|after>`.
///
/// # Panics
/// On a malformed value: a test that set one must not run on as if it had killed nothing.
fn kill_spec() -> Option<&'static (String, usize, KillWhen)> {
    static SPEC: std::sync::OnceLock<Option<(String, usize, KillWhen)>> = std::sync::OnceLock::new();
    SPEC.get_or_init(|| {
        let v = std::env::var("CFP_KILL_AT").ok()?;
        let mut parts = v.rsplitn(3, ':');
        let (when, n, suffix) = (parts.next(), parts.next(), parts.next());
        let when = match when {
            Some("before") => Some(KillWhen::BeforeRename),
            Some("after") => Some(KillWhen::AfterRename),
            _ => None,
        };
        match (suffix, n.and_then(|n| n.parse::<usize>().ok()), when) {
            (Some(suffix), Some(n), Some(when)) if n > 0 => Some((suffix.to_string(), n, when)),
            _ => panic!("CFP_KILL_AT={v:?} is malformed: expected <path suffix>:<n >= 1>:<before|after>"),
        }
    })
    .as_ref()
}

/// For the resume tests: with `CFP_KILL_AT=<path suffix>:<n>:<before|after>`, the process
/// aborts (no handler, destructor or flush runs, as under `kill -9`) at the n-th write
/// (counting from 1) of a path ending in the suffix, before or after its rename. So a test
/// kills a run at an exact point instead of at a time. Unset, writes are unaffected.
fn kill_point(path: &Path, when: KillWhen) {
    static SEEN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let Some((suffix, n, at)) = kill_spec() else {
        return;
    };
    if !path.to_string_lossy().ends_with(suffix.as_str()) {
        return;
    }
    // Counted once per write, at its first point.
    let k = if when == KillWhen::BeforeRename {
        SEEN.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1
    } else {
        SEEN.load(std::sync::atomic::Ordering::SeqCst)
    };
    if k == *n && when == *at {
        eprintln!("CFP_KILL_AT: killed at write {k} of {}", path.display());
        std::process::abort();
    }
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
    kill_point(path, KillWhen::BeforeRename);
    tmp.persist(path).map_err(|e| write_err(e.error))?;
    kill_point(path, KillWhen::AfterRename);
    // The rename itself made durable: sync the folder (where the platform allows opening one).
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
