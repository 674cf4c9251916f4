//! The stage progress bar: shown on a terminal, hidden with `--json` or when stderr is piped.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar over the demo's work units, with the current stage as its message.
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// A bar over `total` units; hidden when `json` is set or stderr is not a terminal.
    pub fn new(total: u64, json: bool) -> Progress {
        let bar = ProgressBar::new(total);
        if json || !std::io::stderr().is_terminal() {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        } else if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise:.dim} [{bar:30.cyan/blue}] {pos}/{len} {msg}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        Progress { bar }
    }

    /// Names the stage being worked on.
    pub fn stage(&self, msg: impl Into<String>) {
        self.bar.set_message(msg.into());
    }

    /// Adds `n` finished units.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    /// Changes the total (when a stage's size becomes known).
    pub fn set_total(&self, total: u64) {
        self.bar.set_length(total);
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    /// Prints a line above the bar (or on stderr when hidden and not JSON).
    pub fn println(&self, line: impl AsRef<str>) {
        if self.bar.is_hidden() {
            eprintln!("{}", line.as_ref());
        } else {
            self.bar.println(line.as_ref());
        }
    }
}
