//! `mimic demo place`.

use crate::Global;

/// Arguments of `mimic demo place`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `mimic demo place`.
pub fn run(_a: &Args, _g: &Global) -> anyhow::Result<()> {
    anyhow::bail!("not built yet")
}
