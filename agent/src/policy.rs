//! The controller API: how a policy of anyone's own runs as a robot of a swarm.
//!
//! A policy is a pure state machine (`Policy`): built once from what its robot knows before
//! the run (`Prior`: its id, the cell map, the desired counts, the auction schedule, the
//! policy's own settings, a planned target cell where there is one), then stepped every
//! control tick with the robot's own sample and the bids its cell's bus delivered, returning
//! the command to hold over the next control period and, on auction ticks, a bid. It never
//! sees the flow model, another robot's position, a clock or a socket: the runtime (the robot
//! process, or the in-process run) drives it, and the same seed gives the same bits in every
//! mode.
//!
//! Policies are found by name (`[controller] policy = "..."`) in the process's `Registry`,
//! which holds the built-in ones (`auction`, `passive`, `baseline`) and whatever a user's
//! crate registers before it hands over to the runtime:
//!
//! ```no_run
//! use agent::policy::{Policy, Prior, Registry};
//! use cellbus::{Bid, Command, Decision, Mode, Sample};
//!
//! #[derive(Debug)]
//! struct Still(cellbus::RobotId);
//!
//! impl Policy for Still {
//!     fn step(&mut self, sample: &Sample, _bids: &[Bid]) -> Decision {
//!         Decision { command: Command { tick: sample.tick, robot: self.0, mode: Mode::Passive, u: [0.0; 2] }, bid: None }
//!     }
//! }
//!
//! fn still(prior: &Prior) -> Result<Box<dyn Policy>, String> {
//!     Ok(Box::new(Still(prior.robot)))
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     let mut registry = Registry::builtin();
//!     registry.register("still", still).expect("a new name");
//!     agent::cli::main_with(registry)
//! }
//! ```

use std::sync::{Arc, OnceLock};

use cellbus::{Bid, CellId, Decision, RobotId, Sample};
use cellmap::CellMap;
use serde::de::DeserializeOwned;

use crate::config::{ControllerConfig, Schedule};

/// One robot's decision making, stepped once per control tick.
///
/// `bids` is the bid set of the auction the robot bid in at the previous tick (every member
/// of its cell gets the same set, its own bid included), or empty. On an auction tick
/// (`Prior::schedule`) the returned `bid`, if any, is posted to the robot's current cell; on
/// other ticks it is ignored. The command's `tick` and `robot` must be the sample's tick and
/// the robot's id, or the world counts a miss.
pub trait Policy: Send + std::fmt::Debug {
    fn step(&mut self, sample: &Sample, bids: &[Bid]) -> Decision;
}

/// What a robot knows before the run, which its policy is built from.
#[derive(Debug, Clone)]
pub struct Prior {
    pub robot: RobotId,
    /// The cells: `locate`, `distance_to_boundary`, `centroid`, adjacency.
    pub map: Arc<CellMap>,
    /// The desired number of robots per cell (N-bar), by cell id.
    pub desired: Arc<[u32]>,
    /// Which ticks are auction ticks and how long each period actuates (None: the policy
    /// holds no auctions). A policy of a user's own runs on the schedule of `[controller]`'s
    /// `T_a` and `T_c`.
    pub schedule: Option<Schedule>,
    /// The control period, in the flow's time units.
    pub control_dt: f64,
    /// The scenario's whole `[controller]` table: the policy's own settings are its
    /// `settings` (`[controller.settings]`, empty when not given; `Prior::settings` reads
    /// them as the policy's type).
    pub config: ControllerConfig,
    /// The cell a centrally planned allocation gives this robot (the baseline's), if any.
    pub target: Option<CellId>,
}

impl Prior {
    /// The policy's settings as its own type (unknown fields are the type's business:
    /// `#[serde(deny_unknown_fields)]` refuses them, naming the field).
    pub fn settings<T: DeserializeOwned>(&self) -> Result<T, String> {
        serde_json::from_value(serde_json::Value::Object(self.config.settings.clone())).map_err(|e| format!("[controller.settings]: {e}"))
    }
}

/// Makes a robot's policy from what it knows; an error says what is wrong, in words.
pub type Build = fn(&Prior) -> Result<Box<dyn Policy>, String>;

/// Why a policy cannot be had.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    #[error(
        "no policy `{name}` in this build (it knows {known}): a policy of your own is registered by your crate's main before it hands over (README, \"Your own controller\")"
    )]
    Unknown { name: String, known: String },
    #[error("policy `{name}` is registered twice")]
    Twice { name: String },
    #[error("policy `{name}` of robot {robot}: {message}")]
    Build { name: String, robot: u32, message: String },
    #[error("the process's policies were installed already")]
    Installed,
}

/// The policies a process knows, by name.
#[derive(Debug, Clone)]
pub struct Registry {
    entries: Vec<(String, Build)>,
}

impl Registry {
    /// The built-in policies: `auction`, `passive`, `baseline`.
    pub fn builtin() -> Registry {
        Registry { entries: Vec::new() }
    }

    /// Add policy `name`, made by `build`; a name taken already (a built-in's too) is refused.
    pub fn register(&mut self, name: &str, build: Build) -> Result<(), PolicyError> {
        if crate::config::Policy::builtin(name).is_some() || self.entries.iter().any(|(n, _)| n == name) {
            return Err(PolicyError::Twice { name: name.to_string() });
        }
        self.entries.push((name.to_string(), build));
        Ok(())
    }

    /// Every name it knows, the built-in ones first.
    pub fn names(&self) -> Vec<String> {
        crate::config::Policy::BUILTIN.iter().map(|s| s.to_string()).chain(self.entries.iter().map(|(n, _)| n.clone())).collect()
    }

    /// Whether it knows `name`.
    pub fn knows(&self, name: &str) -> bool {
        crate::config::Policy::builtin(name).is_some() || self.entries.iter().any(|(n, _)| n == name)
    }

    /// Policy `name` (registered, not built-in) for the robot of `prior`.
    pub fn build(&self, name: &str, prior: &Prior) -> Result<Box<dyn Policy>, PolicyError> {
        let Some((_, build)) = self.entries.iter().find(|(n, _)| n == name) else {
            return Err(PolicyError::Unknown { name: name.to_string(), known: self.names().join(", ") });
        };
        build(prior).map_err(|message| PolicyError::Build { name: name.to_string(), robot: prior.robot.0, message })
    }
}

static INSTALLED: OnceLock<Registry> = OnceLock::new();

/// Make `registry` this process's (once, before any robot is built: a user's `main` does it,
/// or hands it to `cli::main_with` or the harness's `main_with`, which do).
pub fn install(registry: Registry) -> Result<(), PolicyError> {
    INSTALLED.set(registry).map_err(|_| PolicyError::Installed)
}

/// This process's policies: those installed, or the built-in ones.
pub fn registry() -> &'static Registry {
    static BUILTIN: OnceLock<Registry> = OnceLock::new();
    INSTALLED.get().unwrap_or_else(|| BUILTIN.get_or_init(Registry::builtin))
}

/// A policy of a user's own inside a `Controller`.
#[derive(Debug)]
pub struct Custom {
    pub(crate) robot: RobotId,
    pub(crate) policy: Box<dyn Policy>,
}
