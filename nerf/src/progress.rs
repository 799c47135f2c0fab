//! Progress bars (indicatif), hidden when not wanted or not on a terminal.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps showing position, rate, ETA and a message.
pub fn bar(len: u64, visible: bool, prefix: &str) -> ProgressBar {
    let b = ProgressBar::with_draw_target(
        Some(len),
        if visible {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    b.set_style(
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} ({per_sec}, ETA {eta}) {msg}")
            .expect("valid template"),
    );
    b.set_prefix(prefix.to_string());
    b
}

/// A set of bars drawn together (one per job running at once), hidden when not wanted.
pub fn multi(visible: bool) -> MultiProgress {
    MultiProgress::with_draw_target(if visible {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    })
}
