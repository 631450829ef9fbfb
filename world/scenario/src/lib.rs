//! A run's description and its results, shared by every driver so that every mode writes the
//! same files. `scenario` (re-exported here) is the one TOML file that describes a run: its
//! fields, the built-in scenarios, command-line overrides, validation and `Scenario::setup`,
//! which builds the cell map, the desired counts and the world (loading a flow record through
//! `flowdata`). `flow` is its `[flow]` table, `fault` the `[[fault]]` schedule, `agents` the
//! `[[agent]]` tables (which program runs which robots), `plan` the
//! baseline's allocation made from the initial state, and `record` the `Recorder` that
//! decides what is written when and the `RunDir` it writes to.

pub mod agents;
pub mod fault;
pub mod flow;
pub mod plan;
pub mod record;
mod scenario;

pub use flow::{FlowConfig, FlowKind};
pub use scenario::*;
