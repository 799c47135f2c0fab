//! A lock beside a unit of work, so that two processes given the same cell (two array tasks,
//! a `run-cell` beside a `replay`, a requeued task whose first run still lives) never both
//! run and write it.
//!
//! The lock is a file created exclusively, holding its holder's host, pid and process start
//! time, and touched every [`HEARTBEAT_S`] seconds while held. A lock is stale, and taken
//! over, when its holder is on this host and is no longer running (no such pid, or the pid
//! now belongs to a process started at another time), or when it has not been touched for
//! [`STALE_AFTER_S`] seconds (a holder on another node that died). It is removed when its
//! guard drops.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering::SeqCst};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

/// How often a held lock's file is touched.
pub const HEARTBEAT_S: u64 = 30;
/// A lock not touched for this long is stale whoever holds it.
pub const STALE_AFTER_S: u64 = 300;

/// The lock is held by a live process.
#[derive(Debug, thiserror::Error)]
#[error("{what} is being run by {holder} (lock {}); not run twice", path.display())]
pub struct Held {
    pub what: String,
    pub holder: String,
    pub path: PathBuf,
}

/// Who holds a lock: `host pid start-time`.
fn me() -> String {
    let pid = std::process::id();
    format!("{} {pid} {}", host(), start_time(pid).unwrap_or_default())
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_else(|_| "unknown-host".into())
}

/// A running process's start time in clock ticks since boot (`/proc/PID/stat`, field 22),
/// `None` when there is no such process (or no `/proc`), or it has exited and waits to be
/// reaped (a zombie, state `Z`, or dead, `X`: a killed holder whose parent has not waited).
fn start_time(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let mut rest = stat[stat.rfind(')')? + 1..].split_whitespace();
    if matches!(rest.next(), Some("Z" | "X")) {
        return None;
    }
    rest.nth(18).map(str::to_string)
}

/// How long ago the file at `path` was last touched (zero when that cannot be read).
fn age_of(path: &Path) -> Duration {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .unwrap_or_default()
}

/// Whether the lock with `content`, last touched `age` ago, no longer has a live holder.
fn stale(content: &str, age: Duration) -> bool {
    if age.as_secs() >= STALE_AFTER_S {
        return true;
    }
    let mut f = content.split_whitespace();
    let (Some(h), Some(pid), start) = (f.next(), f.next().and_then(|p| p.parse::<u32>().ok()), f.next()) else {
        // Unreadable content (a holder cut off while writing it): judged by its age alone.
        return false;
    };
    if h != host() || !Path::new("/proc/self/stat").exists() {
        return false;
    }
    match start_time(pid) {
        None => true,
        Some(now) => start.is_some_and(|s| s != now),
    }
}

/// A held lock; dropping it stops the heartbeat and removes the file.
#[derive(Debug)]
pub struct Guard {
    path: PathBuf,
    done: Arc<AtomicBool>,
    beat: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Guard {
    fn drop(&mut self) {
        self.done.store(true, SeqCst);
        if let Some(b) = self.beat.take() {
            let _ = b.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Takes the lock at `path` for `what` (named in the error), taking over a stale one (said on
/// one line).
///
/// # Errors
/// [`Held`] when a live process holds it; an I/O error when the lock cannot be created.
pub fn acquire(path: &Path, what: &str) -> anyhow::Result<Guard> {
    use std::io::Write as _;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    for _ in 0..3 {
        match std::fs::OpenOptions::new().write(true).create_new(true).open(path) {
            Ok(mut f) => {
                f.write_all(me().as_bytes())?;
                f.sync_all()?;
                return Ok(start_heartbeat(path));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let content = std::fs::read_to_string(path).unwrap_or_default();
                let age = age_of(path);
                if !stale(&content, age) {
                    anyhow::bail!(Held {
                        what: what.into(),
                        holder: content.split_whitespace().take(2).collect::<Vec<_>>().join(" pid "),
                        path: path.to_path_buf(),
                    });
                }
                eprintln!(
                    "note: taking over the stale lock {} (holder {:?}, touched {} s ago)",
                    path.display(),
                    content.trim(),
                    age.as_secs()
                );
                let _ = std::fs::remove_file(path);
            }
            Err(e) => return Err(anyhow::Error::new(e).context(format!("creating the lock {}", path.display()))),
        }
    }
    anyhow::bail!("cannot take the lock {}: it keeps reappearing", path.display())
}

/// Whether no live process holds the lock at `path` now: a stale lock is removed (said on one
/// line), a live holder's is kept (false). For work found finished: a holder killed after its
/// result was written, before it dropped its guard, leaves its lock (and its partial save)
/// behind, and nobody takes a finished cell's lock again.
pub fn clear_stale(path: &Path, what: &str) -> bool {
    let Ok(content) = std::fs::read_to_string(path) else {
        return !path.exists();
    };
    let age = age_of(path);
    if !stale(&content, age) {
        return false;
    }
    eprintln!(
        "note: {what} is finished; its stale lock {} (holder {:?}) and leftovers removed",
        path.display(),
        content.trim()
    );
    let _ = std::fs::remove_file(path);
    true
}

fn start_heartbeat(path: &Path) -> Guard {
    let done = Arc::new(AtomicBool::new(false));
    let (d, p) = (Arc::clone(&done), path.to_path_buf());
    let beat = std::thread::spawn(move || {
        let mut waited = 0;
        while !d.load(SeqCst) {
            std::thread::sleep(Duration::from_millis(200));
            waited += 200;
            if waited >= HEARTBEAT_S * 1000 {
                waited = 0;
                if let Ok(f) = std::fs::OpenOptions::new().append(true).open(&p) {
                    let _ = f.set_modified(SystemTime::now());
                }
            }
        }
    });
    Guard {
        path: path.to_path_buf(),
        done,
        beat: Some(beat),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_holder_and_goes_with_its_guard() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.lock");
        let g = acquire(&p, "cell c").unwrap();
        let e = acquire(&p, "cell c").unwrap_err();
        assert!(e.downcast_ref::<Held>().is_some(), "{e:#}");
        assert!(format!("{e}").contains("cell c is being run by"), "{e}");
        drop(g);
        assert!(!p.exists());
        drop(acquire(&p, "cell c").unwrap());
    }

    #[test]
    fn a_finished_units_stale_lock_is_cleared_and_a_live_one_kept() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.lock");
        assert!(clear_stale(&p, "cell c"), "no lock: nothing holds it");
        std::fs::write(&p, format!("{} 4194999 123", host())).unwrap();
        assert!(clear_stale(&p, "cell c"));
        assert!(!p.exists());
        let g = acquire(&p, "cell c").unwrap();
        assert!(!clear_stale(&p, "cell c"), "a live holder's lock stays");
        assert!(p.exists());
        drop(g);
    }

    #[test]
    fn a_lock_of_a_dead_or_replaced_process_or_an_old_one_is_stale() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.lock");
        // A pid that cannot be running (above the kernel's pid_max limit of 2^22).
        std::fs::write(&p, format!("{} 4194999 123", host())).unwrap();
        drop(acquire(&p, "cell c").unwrap());
        // This process, but started at another time: its pid was reused.
        std::fs::write(&p, format!("{} {} 1", host(), std::process::id())).unwrap();
        drop(acquire(&p, "cell c").unwrap());
        // A holder killed and not yet reaped (a zombie) no longer runs.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        let start = start_time(pid);
        for _ in 0..100 {
            if start_time(pid).is_none() {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(
            start.is_none() || start_time(pid).is_none(),
            "a zombie reads as running"
        );
        std::fs::write(&p, format!("{} {pid} {}", host(), start.unwrap_or_default())).unwrap();
        drop(acquire(&p, "cell c").unwrap());
        child.wait().unwrap();
        // Another host's live-looking lock is held until it is old.
        let other = "some-other-node 1 1";
        assert!(!stale(other, Duration::from_secs(10)));
        assert!(stale(other, Duration::from_secs(STALE_AFTER_S)));
        assert!(!stale(&me(), Duration::from_secs(1)));
    }
}
