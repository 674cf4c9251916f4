//! Typed errors of the safe layer, and the capture of MuJoCo's own error/warning callbacks.
//!
//! MuJoCo 2.2 reports fatal conditions through `mju_error`, which calls `exit()` unless a user
//! handler is installed. We install one ([`install_handlers`]) that records the message in a
//! thread-local fixed-size slot; the wrappers ([`crate::step`], [`crate::forward`], ...) check the
//! slot after each call and turn a recorded message into [`SimError::Mujoco`].
//!
//! Limits: `mju_error` *returns* into MuJoCo after our handler, so the engine continues the
//! failing call with whatever state it had (for instance after a stack overflow in `mj_stackAlloc`
//! it may work on a bad pointer). The error is therefore reported reliably, but the `Data` it
//! happened on must be considered corrupt: reset it (`Data::reset`) or drop it. Only errors
//! raised on the calling thread are seen by that thread.

use std::cell::RefCell;
use std::ffi::{c_char, CStr};
use std::path::PathBuf;
use std::sync::Once;

use crate::ffi;

/// Everything that can go wrong in the safe layer.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The linked libmujoco is not the version the bindings were generated for.
    #[error(
        "linked MuJoCo is version {found} but mimic needs {expected} (MuJoCo 2.2.2): install Debian's libmujoco-dev 2.2.2 (`./x setup`) or point the linker at it"
    )]
    Version {
        /// What `mj_version()` returned.
        found: i32,
        /// [`crate::EXPECTED_VERSION`].
        expected: i32,
    },
    /// A model file does not exist or is not readable.
    #[error("model file {path}: {reason}")]
    File {
        /// The path as given.
        path: PathBuf,
        /// Why it cannot be used, and what to do.
        reason: String,
    },
    /// MuJoCo's XML parser or compiler rejected a model; `message` is MuJoCo's own text.
    #[error("MuJoCo could not load {path}: {message}")]
    Load {
        /// The file that was being loaded.
        path: PathBuf,
        /// MuJoCo's error text (it names the element and line).
        message: String,
    },
    /// A named lookup failed.
    #[error("no {kind} named {name:?} in the model; {available}")]
    Unknown {
        /// "joint", "site", "body", ...
        kind: &'static str,
        /// The name that was asked for.
        name: String,
        /// What exists (names, or a count when there are many).
        available: String,
    },
    /// `scene_path` got a name that is neither a known scene nor an existing file.
    #[error("unknown scene {name:?}: use one of digits, place, panda, or a path to an MJCF file")]
    UnknownScene {
        /// The name as given.
        name: String,
    },
    /// MuJoCo called `mju_error` during the wrapped call; the `Data` should be reset.
    #[error("MuJoCo error: {message} (reset the simulation state before continuing)")]
    Mujoco {
        /// MuJoCo's message.
        message: String,
    },
    /// The simulation became numerically unstable (MuJoCo's bad qpos/qvel/qacc/ctrl warnings, or
    /// a NaN in the state). MuJoCo may already have reset the state.
    #[error("simulation unstable at t={time:.4} s: {what} (index {index}); lower the gains/timestep or check the commanded values")]
    Unstable {
        /// Which check fired.
        what: &'static str,
        /// Index MuJoCo reports (dof, actuator, ...), or -1.
        index: i32,
        /// Simulated time when detected.
        time: f64,
    },
    /// A joint that must have a position range (the Panda's) is unlimited in the model.
    #[error("joint `{joint}` has no position range in the model; the Panda's joints must be limited (range and limited=\"true\", or autolimits)")]
    UnlimitedJoint {
        /// The joint's name.
        joint: &'static str,
    },
    /// A caller-provided buffer has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    Size {
        /// Which argument.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A `Data` was used with a different `Model` than the one it was made from.
    #[error("this Data was made from a different Model; make a new Data with Data::new(&model)")]
    ModelMismatch,
    /// `mj_makeData` failed (out of memory, or the model's memory settings).
    #[error("MuJoCo could not allocate simulation data: {message}")]
    MakeData {
        /// MuJoCo's message, if it gave one.
        message: String,
    },
}

const SLOT_LEN: usize = 512;

/// A fixed-size message slot; filling it never allocates (the handler may run on the 1 kHz thread).
struct Slot {
    set: bool,
    len: usize,
    buf: [u8; SLOT_LEN],
}

impl Slot {
    const fn new() -> Self {
        Self {
            set: false,
            len: 0,
            buf: [0; SLOT_LEN],
        }
    }

    fn record(&mut self, msg: &[u8]) {
        let n = msg.len().min(SLOT_LEN);
        self.buf[..n].copy_from_slice(&msg[..n]);
        self.len = n;
        self.set = true;
    }

    fn take(&mut self) -> Option<String> {
        if !self.set {
            return None;
        }
        self.set = false;
        Some(String::from_utf8_lossy(&self.buf[..self.len]).into_owned())
    }
}

thread_local! {
    static LAST_ERROR: RefCell<Slot> = const { RefCell::new(Slot::new()) };
    static LAST_WARNING: RefCell<Slot> = const { RefCell::new(Slot::new()) };
}

fn record(slot: &'static std::thread::LocalKey<RefCell<Slot>>, msg: *const c_char) {
    if msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the duration of the call.
    let bytes = unsafe { CStr::from_ptr(msg) }.to_bytes();
    // try_with/try_borrow_mut: never panic across the FFI boundary (thread teardown, reentrancy).
    let _ = slot.try_with(|s| {
        if let Ok(mut s) = s.try_borrow_mut() {
            s.record(bytes);
        }
    });
}

unsafe extern "C" fn on_error(msg: *const c_char) {
    record(&LAST_ERROR, msg);
}

unsafe extern "C" fn on_warning(msg: *const c_char) {
    // Keep the text for diagnostics instead of MuJoCo's default of writing MUJOCO_LOG.TXT.
    record(&LAST_WARNING, msg);
}

static INSTALL: Once = Once::new();

/// Installs the error/warning handlers once per process, so `mju_error` never exits the process.
pub(crate) fn install_handlers() {
    INSTALL.call_once(|| {
        // SAFETY: plain writes of function pointers to MuJoCo's global hooks, done once before
        // any other MuJoCo call of ours (every entry point calls this first).
        unsafe {
            ffi::mju_user_error = Some(on_error);
            ffi::mju_user_warning = Some(on_warning);
        }
    });
}

/// Takes the message MuJoCo recorded on this thread through `mju_error`, if any.
pub(crate) fn take_error() -> Option<String> {
    LAST_ERROR
        .try_with(|s| s.try_borrow_mut().ok().and_then(|mut s| s.take()))
        .ok()
        .flatten()
}

/// Whether an error is pending on this thread (no allocation, for the per-tick path).
pub(crate) fn error_pending() -> bool {
    LAST_ERROR
        .try_with(|s| s.try_borrow().map(|s| s.set).unwrap_or(false))
        .unwrap_or(false)
}

/// The last warning text MuJoCo emitted on this thread (e.g. "Nan, Inf or huge value in QACC
/// at DOF 3"), taken out of the slot. Diagnostics only.
pub fn take_last_warning() -> Option<String> {
    LAST_WARNING
        .try_with(|s| s.try_borrow_mut().ok().and_then(|mut s| s.take()))
        .ok()
        .flatten()
}
