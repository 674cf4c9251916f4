//! `mimic sim`.

use crate::Global;

/// Arguments of `mimic sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: &Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("`mimic sim` is not built yet")
}
