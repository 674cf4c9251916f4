//! What the supervisor writes to its log about clients: their text escaped, their mistakes
//! counted rather than echoed without bound.
//!
//! Every string that comes from a client (a skill's name, a refusal's sentence, which may quote
//! the client's input) goes through [`untrusted`] before it reaches a log line, so no control
//! character (`ESC[2J`, a newline that starts a forged line) reaches the terminal or the log
//! file. Warnings a client can provoke at will (rejected pushes and commands, vanished clients)
//! go through a [`WarnLimiter`]: the first [`WARNINGS_PER_WINDOW`] of each [`WINDOW`] are
//! logged, the rest counted and reported in one "suppressed" line.

use std::fmt;
use std::time::{Duration, Instant};

/// Client-caused warnings logged per window.
pub const WARNINGS_PER_WINDOW: u32 = 20;
/// The rate limiter's window.
pub const WINDOW: Duration = Duration::from_secs(1);

/// A client-supplied string for a log line, with control characters and backslashes escaped
/// (`\x1b`, `\n`, `\\`, ...); printable text, including non-ASCII, is kept.
pub fn untrusted(s: &str) -> Untrusted<'_> {
    Untrusted(s)
}

/// See [`untrusted`].
#[derive(Debug, Clone, Copy)]
pub struct Untrusted<'a>(&'a str);

impl fmt::Display for Untrusted<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use fmt::Write;
        for c in self.0.chars() {
            match c {
                '\\' => f.write_str("\\\\")?,
                // Unicode's bidirectional overrides reorder what a terminal shows, like controls.
                c if c.is_control()
                    || ('\u{202a}'..='\u{202e}').contains(&c)
                    || ('\u{2066}'..='\u{2069}').contains(&c) =>
                {
                    for e in c.escape_default() {
                        f.write_char(e)?;
                    }
                }
                c => f.write_char(c)?,
            }
        }
        Ok(())
    }
}

/// Lets the first [`WARNINGS_PER_WINDOW`] warnings of each [`WINDOW`] through and counts the
/// rest.
#[derive(Debug)]
pub struct WarnLimiter {
    window_start: Instant,
    logged: u32,
    suppressed: u64,
}

impl WarnLimiter {
    /// A limiter whose first window starts now.
    pub fn new() -> WarnLimiter {
        WarnLimiter {
            window_start: Instant::now(),
            logged: 0,
            suppressed: 0,
        }
    }

    /// Whether to log one more warning now; a `false` is counted for the next summary.
    pub fn allow(&mut self) -> bool {
        self.roll();
        if self.logged < WARNINGS_PER_WINDOW {
            self.logged += 1;
            true
        } else {
            self.suppressed += 1;
            false
        }
    }

    /// Call periodically: at the end of a window in which warnings were suppressed, logs how
    /// many.
    pub fn flush(&mut self) {
        self.roll();
    }

    fn roll(&mut self) {
        let elapsed = self.window_start.elapsed();
        if elapsed < WINDOW {
            return;
        }
        if self.suppressed > 0 {
            tracing::warn!(
                suppressed = self.suppressed,
                "suppressed {} similar warnings about client requests in the last {:.1} s",
                self.suppressed,
                elapsed.as_secs_f64()
            );
        }
        self.window_start = Instant::now();
        self.logged = 0;
        self.suppressed = 0;
    }
}

impl Default for WarnLimiter {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped_and_text_is_kept() {
        let s = "pick\u{1b}[2J\nINFO forged\\x é\u{202e}";
        let out = untrusted(s).to_string();
        assert!(!out.chars().any(|c| c.is_control()), "{out:?}");
        assert_eq!(out, "pick\\u{1b}[2J\\nINFO forged\\\\x é\\u{202e}");
    }

    #[test]
    fn the_limiter_lets_a_window_s_share_through_and_counts_the_rest() {
        let mut l = WarnLimiter::new();
        let allowed = (0..1000).filter(|_| l.allow()).count();
        assert_eq!(allowed, WARNINGS_PER_WINDOW as usize);
        assert_eq!(l.suppressed, 1000 - u64::from(WARNINGS_PER_WINDOW));
        // A new window starts counting afresh.
        l.window_start -= WINDOW;
        assert!(l.allow());
        assert_eq!(l.suppressed, 0);
    }
}
