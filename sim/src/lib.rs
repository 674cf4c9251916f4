//! Safe Rust layer over Debian's MuJoCo 2.2.2, plus the project's Panda model and scenes.
//!
//! The shape follows MuJoCo itself: a [`Model`] is compiled once and never changes; a [`Data`]
//! holds all mutable state, allocated up front. [`step`], [`forward`], [`kinematics`],
//! [`Data::site_jacobian`] and the [`panda::Arm`] accessors do not allocate and may run on the
//! 1 kHz control thread.
//!
//! ```no_run
//! use mimic_sim::{panda, scene_path, step, Data, Model};
//! let m = Model::from_xml(scene_path("digits")?)?;
//! let mut d = Data::new(&m)?;
//! d.reset_keyframe(&m, panda::HOME_KEY)?;
//! let arm = panda::Arm::new(&m)?;
//! for _ in 0..1000 {
//!     arm.compensate_gravity(&mut d); // the model expects this from its controller
//!     step(&m, &mut d)?;
//! }
//! println!("TCP at {}", arm.tcp_pose(&d).0);
//! # Ok::<(), mimic_sim::SimError>(())
//! ```
//!
//! Models live in [`models_dir`]: `panda_robot.xml` (the robot, no keyframe), `panda.xml` (the
//! robot and `home`), `scene_digits.xml` and `scene_place.xml` (table, sheet or cubes, and their
//! own `home`).
//! MuJoCo 2.2 requires a keyframe to cover every coordinate of the model, so each scene repeats
//! the arm's `home` pose; a test checks they all equal [`panda::HOME_Q`].
//!
//! Errors: MuJoCo's `mju_error` would `exit()` the process; this crate installs handlers that
//! record the message instead, and the next wrapper call on that thread returns
//! [`SimError::Mujoco`]. MuJoCo continues after the handler returns, so after such an error the
//! `Data` must be reset. Loading is serialised because MuJoCo's compiler swaps the global handlers
//! while it runs; an engine error raised on another thread during that window would not be
//! captured (it would abort the process instead of exiting it).

#![warn(missing_docs)]

pub mod ffi;

mod data;
mod error;
mod model;
pub mod panda;
pub mod pose;
/// Offscreen rendering (the `egl` feature, on by default).
#[cfg(feature = "egl")]
pub mod render;
pub mod scene;

use std::path::{Path, PathBuf};

pub use data::{forward, kinematics, step, Contact, Data, Warnings};
pub use error::{take_last_warning, SimError};
pub use model::{ActuatorId, BodyId, GeomId, JointId, Model, SiteId};

/// The MuJoCo version the bindings were generated for (`mj_version()` of 2.2.2).
pub const EXPECTED_VERSION: i32 = 222;

/// The linked library's version, e.g. 222 for MuJoCo 2.2.2.
pub fn version() -> i32 {
    error::install_handlers();
    // SAFETY: no arguments, no state.
    unsafe { ffi::mj_version() }
}

/// `Ok` when the linked libmujoco is 2.2.2; otherwise an error naming both versions.
/// Also installs the error handlers that keep `mju_error` from exiting the process.
pub fn check_version() -> Result<(), SimError> {
    let found = version();
    if found == EXPECTED_VERSION {
        Ok(())
    } else {
        Err(SimError::Version {
            found,
            expected: EXPECTED_VERSION,
        })
    }
}

/// Directory holding `panda.xml` and the scenes: `$MIMIC_MODELS_DIR` if set, else this crate's
/// `models/` directory.
pub fn models_dir() -> PathBuf {
    match std::env::var_os("MIMIC_MODELS_DIR") {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("models"),
    }
}

/// Resolves a scene name to a file: `digits` → `scene_digits.xml`, `place` → `scene_place.xml`,
/// `panda` → `panda.xml` (robot only), or any existing file path.
pub fn scene_path(name: &str) -> Result<PathBuf, SimError> {
    let file = match name {
        "digits" => Some("scene_digits.xml"),
        "place" => Some("scene_place.xml"),
        "panda" => Some("panda.xml"),
        _ => None,
    };
    if let Some(file) = file {
        return Ok(models_dir().join(file));
    }
    let p = PathBuf::from(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(SimError::UnknownScene {
            name: name.to_string(),
        })
    }
}
