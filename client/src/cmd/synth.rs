//! `mimic synth`.

use crate::Global;

/// Arguments of `mimic synth`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: &Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("`mimic synth` is not built yet")
}
