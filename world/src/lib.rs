//! The world: everything the robots do not know. It owns the flow model (`flow`), the
//! stochastic integrator (`physics`), the ground-truth state of every vehicle (`world`), the
//! random streams (`rng`) and the swarm metrics (`metrics`).
//!
//! Those five modules are a pure core: no files, threads, clocks or transports. A driver (the
//! in-process run in the harness, or the world process) asks it for each robot's sample, hands
//! it the robots' commands, and advances it one control period at a time. Around the core,
//! `scenario` reads and checks the run's description and `record` writes its results; both
//! modes share them, so they produce the same files. `swarm` is the world process's loop (the
//! `world` binary), which drives the core over `cellbus::ipc` with the robots in their own
//! processes. `gridded` is a flow given as data (frames on a grid), `piv` reads and writes
//! PIV text records into it, and `tank` makes the synthetic stand-in for the paper's tank
//! record.

pub mod fault;
pub mod flow;
pub mod ftle;
pub mod gridded;
pub mod macroscopic;
pub mod metrics;
#[cfg(feature = "netcdf")]
pub mod netcdf;
pub mod physics;
pub mod piv;
pub mod plan;
pub mod record;
pub mod rng;
pub mod scenario;
pub mod swarm;
pub mod tank;
pub mod world;

pub use cellbus::latency;
pub use cellmap as map;
pub use flow::{Flow, FlowConfig, MultiGyre};
pub use ftle::{Direction, FtleError, FtleField, FtleParams, ftle};
pub use metrics::{Population, RunMetrics, Transition, effort_stats, percentile, rmse, transitions};
pub use physics::{Boundary, NoiseConfig, NoiseScheme, PhysicsConfig};
pub use world::{BuildWorldError, Initial, InitialKind, Quarantine, QuarantineReason, RobotStatus, Vehicle, World, WorldState};
