//! The daemon's termination request: SIGINT or SIGTERM, and nothing else.
//!
//! iceoryx2's wait set reports every interrupted wait as `Interrupt`, and a wait is interrupted
//! by more than SIGINT: a SIGSTOP/SIGCONT pair interrupts `epoll_wait` (EINTR) with no signal
//! delivered to a handler at all. So the supervisor never reads termination from the wait set.
//! Instead SIGINT and SIGTERM are blocked in every thread and taken by one thread with
//! `sigwait(2)`, which stores the signal in an atomic the serve loop reads each pass. Nothing
//! runs in signal context (no handler), so nothing here has to be async-signal-safe beyond the
//! atomic store, and no library can replace the handler (iceoryx2 installs its own handlers
//! for these signals when it first zeroes shared memory; with the signals blocked they never
//! run).

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::Arc;

/// The termination signals: SIGINT and SIGTERM.
const TERMINATION: [libc::c_int; 2] = [libc::SIGINT, libc::SIGTERM];

/// A SIGINT/SIGTERM seen by the daemon.
#[derive(Debug, Clone)]
pub struct Termination {
    received: Arc<AtomicI32>,
}

impl Termination {
    /// Blocks SIGINT and SIGTERM in the calling thread, so in every thread it starts afterwards,
    /// and starts the thread that waits for them. Call it first in `main`, before any other
    /// thread exists (a thread started earlier would keep the signals unblocked and could take
    /// them with the default action: exit without stopping the arm).
    pub fn install() -> std::io::Result<Termination> {
        // SAFETY: sigset operations on a local, zero-initialised set; pthread_sigmask on the
        // calling thread.
        let set = unsafe {
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            for s in TERMINATION {
                libc::sigaddset(&mut set, s);
            }
            let rc = libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
            if rc != 0 {
                return Err(std::io::Error::from_raw_os_error(rc));
            }
            set
        };
        let received = Arc::new(AtomicI32::new(0));
        let flag = received.clone();
        std::thread::Builder::new()
            .name("mimicd-signals".into())
            .spawn(move || loop {
                let mut sig: libc::c_int = 0;
                // SAFETY: `set` is a valid signal set; `sig` a valid out pointer.
                if unsafe { libc::sigwait(&set, &mut sig) } == 0 {
                    flag.store(sig, Ordering::Release);
                }
            })?;
        Ok(Termination { received })
    }

    /// A termination flag that no signal sets (in-process use of the supervisor, tests).
    pub fn never() -> Termination {
        Termination {
            received: Arc::new(AtomicI32::new(0)),
        }
    }

    /// The termination signal received, if any (SIGINT or SIGTERM).
    pub fn requested(&self) -> Option<i32> {
        match self.received.load(Ordering::Acquire) {
            0 => None,
            s => Some(s),
        }
    }

    /// The signal's name, for the log.
    pub fn name(signal: i32) -> &'static str {
        match signal {
            libc::SIGINT => "SIGINT",
            libc::SIGTERM => "SIGTERM",
            _ => "a signal",
        }
    }
}
