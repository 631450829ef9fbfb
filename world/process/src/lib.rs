//! The world process of a multi-process swarm (the `world` binary, `main.rs`): `driver` runs
//! a scenario's world over cellbus's iceoryx2 transport, with every robot in its own process,
//! and reports to the harness on stdout; `control` is that channel's one definition, which
//! the harness decodes with the same code.

pub mod control;
pub mod driver;
