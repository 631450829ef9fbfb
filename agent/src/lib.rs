//! One robot. `controller` is the robot's decision making as a pure, transport-free state
//! machine: it takes the robot's own sample and the bids of its cell's peers and returns a
//! command and a bid. It never sees the flow model, another robot's position, a clock or a
//! socket; the in-process run and the robot process drive the very same code.
//!
//! `policy` is the controller API: the `Policy` trait every policy implements (the built-in
//! ones too), what a robot knows before the run (`Prior`), and the `Registry` a user's crate
//! adds its own policies to before it hands over to the runtime (`cli::main_with`).
//!
//! `process` is the robot process around it (the `agent` binary): it drives the controller
//! over `cellbus::ipc`, reading its configuration from an `AgentSpec` (`spec`); `fork` starts
//! many robot processes from one that has read the spec.

pub mod cli;
pub mod config;
pub mod controller;
pub mod fork;
pub mod policy;
pub mod process;
pub mod spec;

pub use config::{BaselineConfig, ControllerConfig, ControllerError, Policy, Schedule, ScheduleError};
pub use controller::{Controller, Output};
