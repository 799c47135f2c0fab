//! A stop asked for while a sweep trains: Ctrl-C (SIGINT) or SIGTERM. The training loops that
//! can resume save their progress and return [`Stopped`]; a second signal quits at once.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering::SeqCst};
use std::sync::Arc;

/// Set by the signal handlers (signal-hook's flag, async-signal-safe).
static SIGNALLED: std::sync::LazyLock<Arc<AtomicBool>> = std::sync::LazyLock::new(|| Arc::new(AtomicBool::new(false)));

/// The error a stopped loop returns, after saving what it had.
#[derive(Debug, thiserror::Error)]
#[error("stopped by a signal; unfinished cells kept a partial checkpoint, so the same command resumes them")]
pub struct Stopped;

/// A signal handler could not be installed.
#[derive(Debug, thiserror::Error)]
#[error("cannot install the handler of signal {signal} (a stop would lose the run's progress)")]
pub struct SignalsError {
    pub signal: i32,
    #[source]
    pub source: std::io::Error,
}

/// Whether a stop has been asked for: by a signal (when made by [`Stop::on_signals`]) or by
/// [`Stop::request`]. The default never hears signals, so tests can stop their own runs
/// without touching others in the same process.
#[derive(Clone, Debug, Default)]
pub struct Stop {
    own: Arc<AtomicBool>,
    signals: bool,
    /// Queries left before [`Stop::after`]'s stop asks itself; `None` for other stops.
    countdown: Option<Arc<AtomicUsize>>,
}

impl Stop {
    /// Installs the SIGINT and SIGTERM handlers and returns a stop that hears them. The
    /// first signal asks the loops to stop at their next step; the second exits with status
    /// 130 at once.
    ///
    /// # Errors
    /// A handler cannot be installed: a run that could not checkpoint on Ctrl-C does not start.
    pub fn on_signals() -> Result<Self, SignalsError> {
        #[cfg(unix)]
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // Registered first, so the flag is still unset when the first signal reaches it.
            signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&SIGNALLED))
                .and_then(|_| signal_hook::flag::register(sig, Arc::clone(&SIGNALLED)))
                .map_err(|source| SignalsError { signal: sig, source })?;
        }
        eprintln_once_on_signal();
        Ok(Self {
            signals: true,
            ..Self::default()
        })
    }

    /// A stop that asks itself after answering `n` queries: an interruption at a known point
    /// (the sweep asks once before each cell and once after each training step).
    pub fn after(n: usize) -> Self {
        Self {
            countdown: Some(Arc::new(AtomicUsize::new(n))),
            ..Self::default()
        }
    }

    /// Asks every holder of this stop (and its clones) to stop.
    pub fn request(&self) {
        self.own.store(true, SeqCst);
    }

    /// Whether a stop has been asked for.
    pub fn requested(&self) -> bool {
        if let Some(c) = &self.countdown {
            if c.fetch_update(SeqCst, SeqCst, |n| n.checked_sub(1)).is_err() {
                self.request();
            }
        }
        self.own.load(SeqCst) || (self.signals && SIGNALLED.load(SeqCst))
    }

    /// [`Stopped`] when a stop has been asked for.
    ///
    /// # Errors
    /// [`Stopped`].
    pub fn check(&self) -> Result<(), Stopped> {
        if self.requested() {
            Err(Stopped)
        } else {
            Ok(())
        }
    }
}

/// Prints, from a watcher thread, what the first signal does (a signal handler may not print).
fn eprintln_once_on_signal() {
    static WATCHING: std::sync::Once = std::sync::Once::new();
    WATCHING.call_once(|| {
        std::thread::spawn(|| {
            while !SIGNALLED.load(SeqCst) {
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            eprintln!("\nstopping: training saves its progress at the next step (signal again to quit at once)");
        });
    });
}

/// Makes a write past a file-size limit (`ulimit -f`) fail with an error naming the file,
/// as a full disk does, instead of killing the process with SIGXFSZ mid-write.
///
/// # Errors
/// The handler cannot be installed.
pub fn write_errors_not_signals() -> Result<(), SignalsError> {
    #[cfg(unix)]
    {
        // The flag is never read: catching the signal is what turns it into EFBIG.
        let sig = signal_hook::consts::SIGXFSZ;
        signal_hook::flag::register(sig, Arc::new(AtomicBool::new(false)))
            .map_err(|source| SignalsError { signal: sig, source })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_reaches_clones_and_not_other_stops() {
        let (a, b) = (Stop::default(), Stop::default());
        let a2 = a.clone();
        assert!(a.check().is_ok());
        a2.request();
        assert!(a.requested() && a.check().is_err());
        assert!(!b.requested(), "an unrelated stop heard it");
        let c = Stop::after(2);
        assert_eq!([0; 4].map(|_| c.requested()), [false, false, true, true]);
    }
}
