//! Commands that talk to a running mimicd over iceoryx2.

use crate::Global;

/// The daemon-facing subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {}

pub fn run(command: &Command, _global: &Global) -> anyhow::Result<()> {
    match *command {}
}
