//! `mimic fk`.

use crate::Global;

/// Arguments of `mimic fk`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: &Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("`mimic fk` is not built yet")
}
