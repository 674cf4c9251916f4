//! Safe Rust layer over Debian's MuJoCo 2.2.2, plus the project's Panda model and scenes.
//!
//! The shape follows MuJoCo itself: a [`Model`] is compiled once and never changes; a [`Data`]
//! holds all mutable state, allocated up front. [`step`], [`forward`], [`kinematics`] and
//! [`Data::site_jacobian`] do not allocate and may run on the 1 kHz control thread.
//!
//! ```no_run
//! let m = mimic_sim::Model::from_xml(mimic_sim::scene_path("panda")?)?;
//! let mut d = mimic_sim::Data::new(&m)?;
//! d.reset_keyframe(&m, "home")?;
//! let tcp = m.site(mimic_sim::panda::TCP_SITE)?;
//! mimic_sim::step(&m, &mut d)?;
//! println!("TCP at {}", d.site_pos(tcp));
//! # Ok::<(), mimic_sim::SimError>(())
//! ```

#![warn(missing_docs)]

pub mod ffi;

mod data;
mod error;
mod model;
pub mod panda;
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
