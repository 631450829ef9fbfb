//! The controller's parameters (the scenario's `[controller]` table) and its tick schedule.

use serde::{Deserialize, Serialize};

pub use cellbus::schedule::{Schedule, ScheduleError};

/// Which policy a robot runs: a built-in one, or one a user's crate registered by name
/// (`crate::policy::Registry`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Policy {
    /// The paper's auction controller: Algorithm 1 with the hybrid law of eq. (3).
    Auction,
    /// A passive drifter that never actuates (the paper's "no control" runs).
    Passive,
    /// The paper's comparison: a centrally precomputed optimal allocation, each robot tracking
    /// a straight line to its target cell's centre with a PID follower (`[controller.baseline]`).
    Baseline,
    /// A policy of a user's own, registered under this name; it runs on the auction schedule
    /// (`T_a`, `T_c`) and reads `[controller.settings]`.
    Named(String),
}

impl Policy {
    /// The built-in policies' names.
    pub const BUILTIN: [&'static str; 3] = ["auction", "passive", "baseline"];

    /// The built-in policy of that name.
    pub fn builtin(name: &str) -> Option<Policy> {
        match name {
            "auction" => Some(Policy::Auction),
            "passive" => Some(Policy::Passive),
            "baseline" => Some(Policy::Baseline),
            _ => None,
        }
    }

    /// Its name, as a scenario writes it.
    pub fn name(&self) -> &str {
        match self {
            Policy::Auction => "auction",
            Policy::Passive => "passive",
            Policy::Baseline => "baseline",
            Policy::Named(name) => name,
        }
    }
}

impl Serialize for Policy {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Policy {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Policy, D::Error> {
        let name = String::deserialize(deserializer)?;
        if name.is_empty() {
            return Err(serde::de::Error::custom("a policy needs a name: auction, passive, baseline, or one a crate registered"));
        }
        Ok(Policy::builtin(&name).unwrap_or(Policy::Named(name)))
    }
}

/// The scenario's `[controller]` table. Times are in the flow's time units ("s" in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The policy every robot runs. Default `auction`.
    pub policy: Policy,
    /// Time between auctions, T_a. Default 10. Must be a whole number of control periods.
    #[serde(rename = "T_a")]
    pub t_a: f64,
    /// Actuation time at the start of each auction period, T_c <= T_a. Default 8. Rounded to
    /// whole control periods.
    #[serde(rename = "T_c")]
    pub t_c: f64,
    /// Control speed c of eq. (3), in length units per time unit. Default 2.
    pub c: f64,
    /// Distance to the cell boundary below which a STAY robot actuates (U_SA), in length
    /// units. Default 8 (cells are 20 wide in Case I).
    pub d_min: f64,
    /// Measured flow speed below which the perpendicular of eq. (3) is undefined and the
    /// controller uses the radial direction from the centroid instead. Default 1e-9.
    pub flow_floor: f64,
    /// The baseline's trajectory follower (used when `policy = "baseline"`).
    pub baseline: BaselineConfig,
    /// A registered policy's own settings (`[controller.settings]`), which it reads itself
    /// (`Prior::settings`); the built-in policies take none.
    #[serde(skip_serializing_if = "serde_json::Map::is_empty")]
    pub settings: serde_json::Map<String, serde_json::Value>,
}

/// The `[controller.baseline]` table: a straight line from the robot's start to its target
/// cell's centre at `speed`, followed with u = v_ref + kp e + ki integral(e) + kd de/dt (e =
/// reference - position; the flow is a disturbance the feedback rejects), |u| <= `u_max`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineConfig {
    /// Speed along the planned line, in length units per time unit. Default 1.
    pub speed: f64,
    /// Proportional gain, per time unit. Default 1.
    pub kp: f64,
    /// Integral gain, per time unit squared. Default 0.05.
    pub ki: f64,
    /// Derivative gain (dimensionless). Default 0.1.
    pub kd: f64,
    /// Largest control speed |u|. Default 4 (more than the flow's peak pi A = 1.57 of Case I).
    pub u_max: f64,
}

impl ControllerConfig {
    /// The auction schedule when the policy holds auctions (None for the others): the one
    /// rule the robots and the world share for which ticks are auction ticks.
    pub fn auction_schedule(&self, control_dt: f64) -> Result<Option<Schedule>, ScheduleError> {
        match self.policy {
            Policy::Auction | Policy::Named(_) => Schedule::new(self.t_a, self.t_c, control_dt).map(Some),
            Policy::Passive | Policy::Baseline => Ok(None),
        }
    }
}

impl Default for BaselineConfig {
    fn default() -> BaselineConfig {
        BaselineConfig { speed: 1.0, kp: 1.0, ki: 0.05, kd: 0.1, u_max: 4.0 }
    }
}

impl Default for ControllerConfig {
    fn default() -> ControllerConfig {
        ControllerConfig {
            policy: Policy::Auction,
            t_a: 10.0,
            t_c: 8.0,
            c: 2.0,
            d_min: 8.0,
            flow_floor: 1e-9,
            baseline: BaselineConfig::default(),
            settings: serde_json::Map::new(),
        }
    }
}

/// Why a robot's controller cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    /// T_a and T_c do not fit the control period.
    #[error(transparent)]
    Schedule(#[from] ScheduleError),
    /// A baseline robot was built without the target cell the plan gives it.
    #[error("the baseline controller of robot {0} needs its planned target cell")]
    BaselineTarget(u32),
    /// A registered policy is unknown here, or could not be built.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
}
