//! One module per subcommand (or family of subcommands), matching the pipeline stages.

pub mod control;
pub mod demo;
pub mod fk;
pub mod ik;
pub mod learn;
pub mod record;
pub mod render;
pub mod sim;
pub mod synth;
pub mod track;
pub mod view;
