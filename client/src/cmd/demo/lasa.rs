//! `mimic demo lasa`.

use crate::Global;

/// Arguments of `mimic demo lasa`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `mimic demo lasa`.
pub fn run(_a: &Args, _g: &Global) -> anyhow::Result<()> {
    anyhow::bail!("not built yet")
}
