//! The world: everything the robots do not know. It owns the flow models (`flow`: the
//! paper's eq. (2); `gridded`: a flow given as frames on a grid), the stochastic integrator
//! (`physics`), the ground-truth state of every vehicle (`world`), the random streams (`rng`)
//! and the swarm metrics (`metrics`), with the analyses built on them: the finite-time
//! Lyapunov exponent (`ftle`) and the paper's macroscopic model (`macroscopic`).
//!
//! It is a pure core: no files, transports, clocks or process-wide state (`ftle` alone uses
//! threads, and gives the same bits for any number). A flow comes in as a value (`Box<dyn
//! Flow>`); reading records is `flowdata`'s job, describing a run `scenario`'s, and driving
//! the core tick by tick the world driver's (`world_process`). It depends on no robot code:
//! what it shares with the robots (ids, messages, the auction schedule) is `cellbus`'s.

pub mod flow;
pub mod ftle;
pub mod gridded;
pub mod macroscopic;
pub mod metrics;
pub mod physics;
pub mod rng;
pub mod trig;
pub mod world;

pub use cellmap as map;
pub use flow::{Flow, Gyres, MultiGyre};
pub use ftle::{Direction, FtleError, FtleField, FtleParams, ftle};
pub use metrics::{Population, RunMetrics, Transition, effort_stats, percentile, rmse, transitions};
pub use physics::{Boundary, NoiseConfig, NoiseScheme, PhysicsConfig};
pub use world::{BuildWorldError, Initial, InitialKind, PeriodLane, Quarantine, QuarantineReason, RobotStatus, Vehicle, World, WorldState};
