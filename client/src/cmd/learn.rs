//! `mimic learn`.

use crate::Global;

/// Arguments of `mimic learn`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: &Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("`mimic learn` is not built yet")
}
