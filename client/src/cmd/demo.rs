//! `mimic demo`.

use crate::Global;

/// Arguments of `mimic demo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: &Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("`mimic demo` is not built yet")
}
