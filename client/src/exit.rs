//! Exit codes with a meaning, shared by every subcommand.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | the command failed (bad input file, I/O error, run fault) |
//! | 2 | usage error, no mimicd serves the instance, permission denied (another user's daemon), or a service limit of the daemon is reached |
//! | 3 | the request was rejected (invalid skill, infeasible motion, unknown name): by the daemon, or before sending by the rules the daemon applies |
//! | SIGPIPE | stdout was closed by its reader (`mimic status \| head -1`): ended quietly, status 141 in the shell |

use std::fmt;

/// Success.
pub const OK: i32 = 0;
/// The command failed.
pub const FAILURE: i32 = 1;
/// Usage error, no daemon running, not ours to command, or no free slot on the daemon.
pub const UNAVAILABLE: i32 = 2;
/// The daemon rejected the request with a reason.
pub const REJECTED: i32 = 3;

/// An error that carries its exit code; anything else exits with [`FAILURE`].
#[derive(Debug)]
pub struct Exit {
    pub code: i32,
    pub message: String,
}

impl Exit {
    pub fn new(code: i32, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// Restores the default action of SIGPIPE (the Rust runtime ignores it, so a write into a closed
/// pipe fails with EPIPE and `println!` panics): a command whose reader went away (`mimic status
/// | head -1`) ends at its next write without a message, like other Unix tools. The daemon's
/// services use shared memory and datagram sockets, which never raise SIGPIPE.
pub fn die_quietly_on_closed_stdout() {
    // SAFETY: signal(2) with a valid signal number and SIG_DFL, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The exit code for an error returned by a subcommand.
pub fn code_of(err: &anyhow::Error) -> i32 {
    err.chain()
        .find_map(|e| e.downcast_ref::<Exit>())
        .map_or(FAILURE, |e| e.code)
}
