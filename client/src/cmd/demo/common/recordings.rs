//! Synthetic RGB-D hand recordings (keypoints + 16-bit depth + ground truth) of an experiment,
//! written by `mimic_synth::write_set` exactly as `mimic synth` writes them.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_synth::{self as synth, SetKind, SynthOptions};

use super::progress::Progress;

/// Writes `demos` recordings of `kind` with `seed` into `dir` (emptied first, so no recording
/// of an earlier run stays behind), one progress unit each; returns the recording folders.
pub fn write_set(
    kind: SetKind,
    demos: usize,
    seed: u64,
    dir: &Path,
    progress: &Progress,
) -> anyhow::Result<Vec<PathBuf>> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    let opts = SynthOptions {
        seed,
        ..SynthOptions::default()
    };
    synth::write_set(kind, demos, &opts, dir, |_, _| progress.inc(1))
        .with_context(|| format!("writing the synthetic recordings under {}", dir.display()))
}

/// Removes the recordings folder (after learning, unless the user keeps them).
pub fn remove(dir: &Path) -> anyhow::Result<()> {
    std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))
}
