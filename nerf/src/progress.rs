//! Progress for people and for logs: indicatif bars on a terminal; where stderr is not a
//! terminal (nohup, a batch job, CI), one plain line per bar every [`LOG_EVERY`] (the bar's
//! phase, position, rate, ETA and message, e.g. its PSNR); nothing when not wanted.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle, TermLike};

/// How often a bar writes its line to a log.
pub const LOG_EVERY: Duration = Duration::from_secs(30);

/// Writes each bar's line (keyed by its prefix, the first word) at most once per
/// [`LOG_EVERY`], as a plain line on stderr; cursor movements are dropped.
#[derive(Debug, Default)]
pub struct LogLines {
    last: Mutex<HashMap<String, Instant>>,
}

impl LogLines {
    /// Whether `line` is due at `now`: the first line of its bar, or [`LOG_EVERY`] after the
    /// bar's last written line. Records it when due.
    pub fn admit(&self, line: &str, now: Instant) -> bool {
        let line = line.trim();
        if line.is_empty() {
            return false;
        }
        let key = line.split_whitespace().next().unwrap_or_default().to_string();
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        let due = last.get(&key).is_none_or(|&t| now.duration_since(t) >= LOG_EVERY);
        if due {
            last.insert(key, now);
        }
        due
    }

    fn emit(&self, s: &str) -> std::io::Result<()> {
        if self.admit(s, Instant::now()) {
            eprintln!("{}", s.trim());
        }
        Ok(())
    }
}

impl TermLike for LogLines {
    fn width(&self) -> u16 {
        160
    }
    fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn write_line(&self, s: &str) -> std::io::Result<()> {
        self.emit(s)
    }
    fn write_str(&self, s: &str) -> std::io::Result<()> {
        self.emit(s)
    }
    fn clear_line(&self) -> std::io::Result<()> {
        Ok(())
    }
    fn flush(&self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Where bars draw: stderr on a terminal, plain log lines elsewhere, or nowhere.
fn target(visible: bool) -> ProgressDrawTarget {
    if !visible {
        ProgressDrawTarget::hidden()
    } else if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::term_like_with_hz(Box::new(LogLines::default()), 1)
    }
}

/// A bar of `len` steps showing position, rate, ETA and a message (no bar graphic in a log).
pub fn bar(len: u64, visible: bool, prefix: &str) -> ProgressBar {
    styled(ProgressBar::with_draw_target(Some(len), target(visible)), prefix)
}

/// A bar of `len` steps as [`bar`] styles it, drawn by `bars` (and so shown only where
/// `bars` is): built hidden, so that nothing is drawn before it joins them.
pub fn bar_in(bars: &MultiProgress, len: u64, prefix: &str) -> ProgressBar {
    let b = styled(ProgressBar::hidden(), prefix);
    b.set_length(len);
    bars.add(b)
}

fn styled(b: ProgressBar, prefix: &str) -> ProgressBar {
    let template = if std::io::stderr().is_terminal() {
        "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} ({per_sec}, ETA {eta}) {msg}"
    } else {
        "{prefix} [{elapsed_precise}] {pos}/{len} ({per_sec}, ETA {eta}) {msg}"
    };
    b.set_style(ProgressStyle::with_template(template).expect("valid template"));
    b.set_prefix(prefix.to_string());
    b
}

/// A set of bars drawn together (one per job running at once), as [`bar`] draws.
pub fn multi(visible: bool) -> MultiProgress {
    MultiProgress::with_draw_target(target(visible))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_logs_its_first_line_then_one_per_interval() {
        let log = LogLines::default();
        let t0 = Instant::now();
        assert!(log.admit("pretrain [00:00:01] 10/2000 (3/s, ETA 11m) psnr 12.1", t0));
        assert!(!log.admit(
            "pretrain [00:00:02] 13/2000 (3/s, ETA 11m) psnr 12.3",
            t0 + Duration::from_secs(1)
        ));
        // Another bar (another prefix) has its own clock.
        assert!(log.admit("A2-fine-one-shot-50-s0 [00:00:01] 1/200", t0 + Duration::from_secs(1)));
        assert!(!log.admit("pretrain [00:00:29] 99/2000", t0 + Duration::from_secs(29)));
        assert!(log.admit("pretrain [00:00:30] 100/2000", t0 + LOG_EVERY));
        assert!(!log.admit("   ", t0 + 3 * LOG_EVERY));
    }
}
