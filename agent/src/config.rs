//! The controller's parameters (the scenario's `[controller]` table) and its tick schedule.

use serde::{Deserialize, Serialize};

/// Which policy a robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Policy {
    /// The paper's auction controller: Algorithm 1 with the hybrid law of eq. (3).
    Auction,
    /// A passive drifter that never actuates (the paper's "no control" runs).
    Passive,
    /// The paper's comparison: a centrally precomputed optimal allocation, each robot tracking
    /// a straight line to its target cell's centre with a PID follower (`[controller.baseline]`).
    Baseline,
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
            Policy::Auction => Schedule::new(self.t_a, self.t_c, control_dt).map(Some),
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
        }
    }
}

/// The auction period and actuation window in whole control ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Control ticks per auction period, T_a / control period.
    pub ticks_per_auction: u64,
    /// Control ticks at the start of each period in which the robot may actuate.
    pub active_ticks: u64,
}

/// Why T_a and T_c do not fit the control period.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// T_a is not a whole number of at least two control periods.
    #[error("T_a = {t_a} is not a whole number of at least two control periods of {control_dt}")]
    AuctionPeriod { t_a: f64, control_dt: f64 },
    /// T_c is negative, not finite, or larger than T_a.
    #[error("T_c = {t_c} must lie in [0, T_a = {t_a}]")]
    ActuationWindow { t_c: f64, t_a: f64 },
    /// A baseline robot was built without the target cell the plan gives it.
    #[error("the baseline controller of robot {0} needs its planned target cell")]
    BaselineTarget(u32),
}

impl Schedule {
    /// The schedule for a control period of `control_dt` time units.
    pub fn new(t_a: f64, t_c: f64, control_dt: f64) -> Result<Schedule, ScheduleError> {
        let ticks = t_a / control_dt;
        let whole = ticks.round();
        // At least two ticks: a round is decided at the tick after its auction, and the robots'
        // cell buses hand over at the tick after that (`cellbus::ipc::cell`).
        if !ticks.is_finite() || whole < 2.0 || (ticks - whole).abs() > 1e-6 * whole.max(1.0) {
            return Err(ScheduleError::AuctionPeriod { t_a, control_dt });
        }
        if !t_c.is_finite() || t_c < 0.0 || t_c > t_a {
            return Err(ScheduleError::ActuationWindow { t_c, t_a });
        }
        let ticks_per_auction = whole as u64;
        let active_ticks = ((t_c / control_dt).round() as u64).min(ticks_per_auction);
        Ok(Schedule { ticks_per_auction, active_ticks })
    }

    /// Whether `tick` starts an auction round.
    pub fn is_auction(&self, tick: u64) -> bool {
        tick.is_multiple_of(self.ticks_per_auction)
    }

    /// The auction round that `tick` belongs to.
    pub fn round(&self, tick: u64) -> u64 {
        tick / self.ticks_per_auction
    }

    /// Whether `tick` lies in the actuation window, the first T_c of its auction period.
    pub fn is_active(&self, tick: u64) -> bool {
        tick % self.ticks_per_auction < self.active_ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_counts_whole_control_periods() {
        let s = Schedule::new(10.0, 8.0, 0.1).expect("fits");
        assert_eq!(s, Schedule { ticks_per_auction: 100, active_ticks: 80 });
        assert!(s.is_auction(0) && s.is_auction(200) && !s.is_auction(150));
        assert!(s.is_active(279) && !s.is_active(280) && s.is_active(300));
        assert_eq!(s.round(250), 2);
    }

    #[test]
    fn schedule_rejects_periods_that_do_not_fit() {
        assert!(matches!(Schedule::new(10.05, 8.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(matches!(Schedule::new(0.0, 0.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(matches!(Schedule::new(0.1, 0.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(Schedule::new(0.2, 0.1, 0.1).is_ok());
        assert!(matches!(Schedule::new(10.0, 11.0, 0.1), Err(ScheduleError::ActuationWindow { .. })));
        assert!(matches!(Schedule::new(10.0, f64::NAN, 0.1), Err(ScheduleError::ActuationWindow { .. })));
    }
}
