//! The e-stop line: one small shared-memory object per daemon instance that any process of the
//! domain may write and the real-time loop reads every tick.
//!
//! An emergency stop must get through when everything else is busy or exhausted, so it uses
//! no iceoryx2 port (ports are limited per service, and requests wait for the supervisor):
//!
//! ```text
//! mimic estop:  requested += 1 ──► (shared memory) ──► RT loop, next tick: requested changed?
//!                                                         → EStop, then handled = requested
//! mimic estop:  waits until handled ≥ its request (the loop acted), reads the state after
//! ```
//!
//! The loop's side is two atomic loads per tick and, after an e-stop, four stores: no
//! allocation, no lock, no system call. Any change of `requested` stops the arm, so no write
//! a process of the domain can make is unsafe. The object is created by the daemon
//! ([`EStopSegment::create`], owner-only or shared with the domain's group) and removed when
//! it exits; clients open it per e-stop ([`EStopSegment::open`]).

use std::ffi::CString;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crate::domain::{Access, Domain};
use crate::{MAGIC, PROTOCOL_VERSION};

/// The shared layout (`#[repr(C)]`, plain atomics).
#[derive(Debug)]
#[repr(C)]
pub struct EStopLine {
    /// [`MAGIC`] once the daemon has initialised the line.
    magic: AtomicU32,
    /// [`PROTOCOL_VERSION`] of the daemon.
    version: AtomicU32,
    /// E-stop requests so far (each client adds one).
    requested: AtomicU64,
    /// The value of `requested` the loop last acted on.
    handled: AtomicU64,
    /// Loop tick of that action.
    handled_tick: AtomicU64,
    /// CLOCK_MONOTONIC at that tick's end, ns.
    handled_stamp_ns: AtomicU64,
    /// Executor state after that tick ([`crate::ExecState::code`]).
    handled_state: AtomicU32,
    /// Process id of the daemon.
    daemon_pid: AtomicU32,
    /// Executor state before the e-stop acted.
    handled_state_before: AtomicU32,
    /// Reserved; zero.
    reserved: AtomicU32,
    /// Run id the stop abandoned (0: none).
    handled_run_id: AtomicU64,
}

/// What the loop reported for an e-stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EStopAck {
    /// The loop tick that acted on it.
    pub tick: u64,
    /// CLOCK_MONOTONIC at the end of that tick, ns.
    pub stamp_ns: u64,
    /// Executor state when it acted ([`crate::ExecState::code`]): what it stopped.
    pub state_before: u32,
    /// Executor state after that tick (a slow motion may already be at rest).
    pub state: u32,
    /// Run the stop abandoned, or the last one when the arm was at rest (0: none yet).
    pub run_id: u64,
}

impl EStopLine {
    /// A fresh line of this protocol version.
    pub fn new() -> EStopLine {
        EStopLine {
            magic: AtomicU32::new(MAGIC),
            version: AtomicU32::new(PROTOCOL_VERSION),
            requested: AtomicU64::new(0),
            handled: AtomicU64::new(0),
            handled_tick: AtomicU64::new(0),
            handled_stamp_ns: AtomicU64::new(0),
            handled_state: AtomicU32::new(0),
            daemon_pid: AtomicU32::new(0),
            handled_state_before: AtomicU32::new(0),
            reserved: AtomicU32::new(0),
            handled_run_id: AtomicU64::new(0),
        }
    }

    /// Asks for an e-stop; returns the request number to wait for with [`EStopLine::ack_of`].
    pub fn request(&self) -> u64 {
        self.requested
            .fetch_add(1, Ordering::AcqRel)
            .wrapping_add(1)
    }

    /// The request count (the loop compares it with the last one it saw, every tick).
    pub fn requested(&self) -> u64 {
        self.requested.load(Ordering::Acquire)
    }

    /// The loop's acknowledgement of everything up to `requested`, after the tick that acted.
    pub fn acknowledge(&self, requested: u64, ack: EStopAck) {
        self.handled_tick.store(ack.tick, Ordering::Relaxed);
        self.handled_stamp_ns.store(ack.stamp_ns, Ordering::Relaxed);
        self.handled_state.store(ack.state, Ordering::Relaxed);
        self.handled_state_before
            .store(ack.state_before, Ordering::Relaxed);
        self.handled_run_id.store(ack.run_id, Ordering::Relaxed);
        self.handled.store(requested, Ordering::Release);
    }

    /// The acknowledgement of request `request`, once the loop has acted on it.
    pub fn ack_of(&self, request: u64) -> Option<EStopAck> {
        let handled = self.handled.load(Ordering::Acquire);
        // Wrapping comparison: `handled` is at or past `request`.
        if handled.wrapping_sub(request) >= u64::MAX / 2 {
            return None;
        }
        Some(EStopAck {
            tick: self.handled_tick.load(Ordering::Relaxed),
            stamp_ns: self.handled_stamp_ns.load(Ordering::Relaxed),
            state_before: self.handled_state_before.load(Ordering::Relaxed),
            state: self.handled_state.load(Ordering::Relaxed),
            run_id: self.handled_run_id.load(Ordering::Relaxed),
        })
    }

    /// The daemon's process id (0 before it set it).
    pub fn daemon_pid(&self) -> u32 {
        self.daemon_pid.load(Ordering::Relaxed)
    }

    fn is_current(&self) -> bool {
        self.magic.load(Ordering::Acquire) == MAGIC
            && self.version.load(Ordering::Relaxed) == PROTOCOL_VERSION
    }
}

impl Default for EStopLine {
    fn default() -> Self {
        Self::new()
    }
}

/// Why the e-stop line cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum EStopError {
    /// No daemon has created the line (none runs, or it is still starting).
    #[error("no e-stop line {name}")]
    Missing {
        /// The object's name.
        name: String,
    },
    /// The line exists but this process may not use it.
    #[error("permission denied")]
    PermissionDenied,
    /// The line was made by a daemon of another protocol version.
    #[error(
        "the daemon speaks another protocol version; use a client and daemon from the same release"
    )]
    Version,
    /// A system call failed.
    #[error("{what} {name}: {source}")]
    Os {
        /// What failed.
        what: &'static str,
        /// The object's name.
        name: String,
        /// The error.
        source: std::io::Error,
    },
}

/// A mapping of an e-stop line: in `/dev/shm` (daemon and clients) or private to the process
/// (in-process use of the loop).
#[derive(Debug)]
pub struct EStopSegment {
    line: NonNull<EStopLine>,
    /// The shared-memory name this process created and removes on drop.
    owned_name: Option<CString>,
    /// Whether `line` is a mapping (else a boxed private line).
    mapped: bool,
}

// SAFETY: the mapping holds only atomics; it lives until drop and is never remapped.
unsafe impl Send for EStopSegment {}
// SAFETY: as above; every access goes through the atomics.
unsafe impl Sync for EStopSegment {}

const LEN: usize = std::mem::size_of::<EStopLine>();

fn os<'a>(what: &'static str, name: &'a str) -> impl FnOnce(std::io::Error) -> EStopError + 'a {
    move |source| EStopError::Os {
        what,
        name: name.to_string(),
        source,
    }
}

impl EStopSegment {
    /// A line private to this process (the loop run in-process, tests).
    pub fn private() -> EStopSegment {
        let line = Box::new(EStopLine::new());
        EStopSegment {
            line: NonNull::from(Box::leak(line)),
            owned_name: None,
            mapped: false,
        }
    }

    /// Creates the line of `instance` in `domain` (the daemon, once no other daemon serves the
    /// instance): a stale one left by a killed daemon is replaced. Owner-only, or shared with
    /// the group of a group domain.
    pub fn create(domain: &Domain, instance: &str) -> Result<EStopSegment, EStopError> {
        let name = domain.estop_name(instance);
        let c =
            CString::new(name.clone()).map_err(|_| EStopError::Missing { name: name.clone() })?;
        let mode: libc::mode_t = match domain.access() {
            Access::Owner => 0o600,
            Access::Group(_) => 0o660,
        };
        // SAFETY: a valid NUL-terminated name; the result is checked.
        unsafe { libc::shm_unlink(c.as_ptr()) };
        // SAFETY: as above.
        let fd = unsafe {
            libc::shm_open(
                c.as_ptr(),
                libc::O_RDWR | libc::O_CREAT | libc::O_EXCL | libc::O_CLOEXEC,
                mode,
            )
        };
        if fd < 0 {
            return Err(os("creating", &name)(std::io::Error::last_os_error()));
        }
        let close = |fd| {
            // SAFETY: closing the descriptor opened above, once.
            unsafe { libc::close(fd) };
        };
        let setup = || -> Result<NonNull<EStopLine>, EStopError> {
            if let Access::Group(gid) = domain.access() {
                // SAFETY: fchown/fchmod on our descriptor; the umask masked the creation mode.
                if unsafe { libc::fchown(fd, u32::MAX, gid) } != 0
                    || unsafe { libc::fchmod(fd, mode) } != 0
                {
                    return Err(os("sharing", &name)(std::io::Error::last_os_error()));
                }
            }
            // SAFETY: resizing our descriptor.
            if unsafe { libc::ftruncate(fd, LEN as libc::off_t) } != 0 {
                return Err(os("sizing", &name)(std::io::Error::last_os_error()));
            }
            let line = map(fd, &name)?;
            // SAFETY: the fresh mapping is LEN zero bytes, exclusively ours until the name is
            // published by this function's return; writing a valid EStopLine over it.
            unsafe {
                line.as_ptr().write(EStopLine::new());
                line.as_ref()
                    .daemon_pid
                    .store(std::process::id(), Ordering::Release);
            }
            Ok(line)
        };
        let result = setup();
        close(fd);
        match result {
            Ok(line) => Ok(EStopSegment {
                line,
                owned_name: Some(c),
                mapped: true,
            }),
            Err(e) => {
                // SAFETY: removing the object this call created.
                unsafe { libc::shm_unlink(c.as_ptr()) };
                Err(e)
            }
        }
    }

    /// Opens the line of `instance` in `domain` (a client, per e-stop).
    pub fn open(domain: &Domain, instance: &str) -> Result<EStopSegment, EStopError> {
        let name = domain.estop_name(instance);
        let c =
            CString::new(name.clone()).map_err(|_| EStopError::Missing { name: name.clone() })?;
        // SAFETY: a valid NUL-terminated name; the result is checked.
        let fd = unsafe { libc::shm_open(c.as_ptr(), libc::O_RDWR | libc::O_CLOEXEC, 0) };
        if fd < 0 {
            let e = std::io::Error::last_os_error();
            return Err(match e.kind() {
                std::io::ErrorKind::NotFound => EStopError::Missing { name },
                std::io::ErrorKind::PermissionDenied => EStopError::PermissionDenied,
                _ => os("opening", &name)(e),
            });
        }
        let mut st: libc::stat = unsafe { std::mem::zeroed() };
        // SAFETY: fstat on our descriptor into a local.
        let sized = unsafe { libc::fstat(fd, &mut st) } == 0 && st.st_size as usize >= LEN;
        let line = if sized {
            map(fd, &name)
        } else {
            // Created but not sized yet: the daemon is starting.
            Err(EStopError::Missing { name: name.clone() })
        };
        // SAFETY: closing the descriptor opened above; the mapping stays valid.
        unsafe { libc::close(fd) };
        let seg = EStopSegment {
            line: line?,
            owned_name: None,
            mapped: true,
        };
        if seg.line().magic.load(Ordering::Acquire) == 0 {
            return Err(EStopError::Missing { name });
        }
        if !seg.line().is_current() {
            return Err(EStopError::Version);
        }
        Ok(seg)
    }

    /// The line.
    pub fn line(&self) -> &EStopLine {
        // SAFETY: the mapping (or box) is valid for LEN bytes until drop and holds an EStopLine.
        unsafe { self.line.as_ref() }
    }
}

fn map(fd: libc::c_int, name: &str) -> Result<NonNull<EStopLine>, EStopError> {
    // SAFETY: mapping LEN bytes of our descriptor, shared, read-write; checked below.
    let p = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            LEN,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            fd,
            0,
        )
    };
    if p == libc::MAP_FAILED {
        return Err(os("mapping", name)(std::io::Error::last_os_error()));
    }
    NonNull::new(p.cast::<EStopLine>()).ok_or_else(|| EStopError::Missing {
        name: name.to_string(),
    })
}

impl Drop for EStopSegment {
    fn drop(&mut self) {
        match self.owned_name.take() {
            None if !self.mapped => {
                // SAFETY: a private line is a leaked Box, freed once here.
                drop(unsafe { Box::from_raw(self.line.as_ptr()) });
            }
            name => {
                // SAFETY: unmapping the LEN bytes mapped by `map`, once.
                unsafe { libc::munmap(self.line.as_ptr().cast(), LEN) };
                if let Some(c) = name {
                    // SAFETY: removing the object this process created.
                    unsafe { libc::shm_unlink(c.as_ptr()) };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain() -> Domain {
        Domain::at(
            std::env::temp_dir().join(format!("mimic-estop-test-{}", std::process::id())),
            Access::Owner,
        )
    }

    #[test]
    fn a_request_crosses_mappings_and_is_acknowledged_once_handled() {
        let d = domain();
        let daemon = EStopSegment::create(&d, "unit").unwrap();
        let client = EStopSegment::open(&d, "unit").unwrap();
        assert_eq!(client.line().daemon_pid(), std::process::id());
        let seen = daemon.line().requested();
        let req = client.line().request();
        assert_ne!(daemon.line().requested(), seen, "the loop sees the change");
        assert_eq!(client.line().ack_of(req), None, "not handled yet");
        let ack = EStopAck {
            tick: 7,
            stamp_ns: 9,
            state_before: 4,
            state: 5,
            run_id: 3,
        };
        daemon.line().acknowledge(daemon.line().requested(), ack);
        assert_eq!(client.line().ack_of(req), Some(ack));
        // A second request is not covered by the first acknowledgement.
        let req2 = client.line().request();
        assert_eq!(client.line().ack_of(req2), None);
        drop(client);
        drop(daemon);
        assert!(matches!(
            EStopSegment::open(&d, "unit"),
            Err(EStopError::Missing { .. })
        ));
    }

    #[test]
    fn a_private_line_works_in_process() {
        let p = EStopSegment::private();
        let r = p.line().request();
        p.line().acknowledge(
            r,
            EStopAck {
                tick: 1,
                stamp_ns: 2,
                state_before: 0,
                state: 0,
                run_id: 0,
            },
        );
        assert_eq!(p.line().ack_of(r).map(|a| a.tick), Some(1));
    }
}
