//! The demos' figures.

use std::path::{Path, PathBuf};

use super::digits::LearnedSkill;
use super::report::{DrawRow, SweepPoint};

/// Writes the digits figures.
pub fn digits(
    _out: &Path,
    _skills: &[LearnedSkill],
    _rows: &[DrawRow],
    _drawn: &[Vec<[f64; 2]>],
    _sweep: &[SweepPoint],
) -> anyhow::Result<Vec<PathBuf>> {
    Ok(Vec::new())
}
