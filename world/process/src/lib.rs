//! The world process of a multi-process swarm (the `world` binary: `main.rs`, with its
//! command line in `cli`) and the one world driver. `driver` runs a scenario's world over any
//! transport of the tick protocol: iceoryx2 with every robot in its own process
//! (`run_world`), or the in-process robots of `harness run --in-process`. `control` is the
//! channel between the harness and a world process, one definition for both ends.

pub mod cli;
pub mod control;
pub mod driver;
pub mod tap;
