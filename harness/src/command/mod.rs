//! One module per subcommand: its arguments and its `run`.

pub mod analyse;
pub mod bench;
pub mod clean;
pub mod flow;
pub mod ftle;
pub mod plot;
pub mod profile;
pub mod reproduce;
pub mod run;
pub mod show;
pub mod soak;
pub mod sweep;
