//! An example of a policy of one's own, written against `agent::policy` as a user's crate
//! would write it: **station keeping at the nearest wanted cell**. At its first sample each
//! robot picks, from what it knows before the run, the cell whose centre is nearest among
//! those the desired distribution wants robots in (N-bar > 0), and from then on steers toward
//! that centre while cancelling the flow it measures, within a speed budget. It never bids:
//! it needs no peer, only its own sample, the cell map and the desired counts.
//!
//! It is not the paper's allocation: it fills the wanted cells' support, not their counts (a
//! cell gets whoever started nearest it). Its settings are `[controller.settings]`:
//!
//! ```toml
//! [controller]
//! policy = "station-keeping"
//! [controller.settings]
//! gain = 0.5    # per time unit: how hard the offset from the centre is corrected
//! u_max = 3.0   # the largest control speed, in length units per time unit
//! hold = 2.0    # within this distance of the centre the robot counts as holding (Mode::Hold)
//! ```

use agent::policy::{Policy, Prior, Registry};
use cellbus::{Bid, CellId, Command, Decision, Mode, RobotId, Sample};
use cellmap::{CellMap, Point};
use serde::Deserialize;
use std::sync::Arc;

/// The policy's name in a scenario.
pub const NAME: &str = "station-keeping";

/// `[controller.settings]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    pub gain: f64,
    pub u_max: f64,
    pub hold: f64,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings { gain: 0.5, u_max: 3.0, hold: 2.0 }
    }
}

/// One robot's station keeping.
#[derive(Debug, Clone)]
pub struct StationKeeping {
    robot: RobotId,
    settings: Settings,
    map: Arc<CellMap>,
    desired: Arc<[u32]>,
    /// The centre it holds, chosen at its first sample.
    goal: Option<Point>,
}

impl StationKeeping {
    /// The policy for the robot of `prior`; bad settings are refused, naming the field.
    pub fn new(prior: &Prior) -> Result<StationKeeping, String> {
        let settings: Settings = prior.settings()?;
        for (field, value) in [("gain", settings.gain), ("u_max", settings.u_max), ("hold", settings.hold)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("[controller.settings] {field} = {value}: give a finite number >= 0"));
            }
        }
        if !prior.desired.iter().any(|&d| d > 0) {
            return Err("the desired distribution wants no robot anywhere: there is no cell to hold".into());
        }
        Ok(StationKeeping { robot: prior.robot, settings, map: Arc::clone(&prior.map), desired: Arc::clone(&prior.desired), goal: None })
    }

    /// The centre of the wanted cell nearest `pos` (ties: the lower cell id).
    fn nearest_wanted(&self, pos: Point) -> Point {
        let wanted = (0..self.map.len() as u32).map(CellId).filter(|c| self.desired.get(c.index()).is_some_and(|&d| d > 0));
        let distance = |c: &CellId| (self.map.centroid(*c) - pos).norm();
        let best = wanted.min_by(|a, b| distance(a).total_cmp(&distance(b)).then(a.cmp(b)));
        best.map_or(pos, |c| self.map.centroid(c))
    }
}

impl Policy for StationKeeping {
    fn step(&mut self, sample: &Sample, _bids: &[Bid]) -> Decision {
        let pos = Point::new(sample.pos[0], sample.pos[1]);
        let flow = Point::new(sample.flow[0], sample.flow[1]);
        let goal = match self.goal {
            Some(g) => g,
            None => *self.goal.insert(self.nearest_wanted(pos)),
        };
        let offset = goal - pos;
        let mut u = offset * self.settings.gain - flow;
        let speed = u.norm();
        if speed > self.settings.u_max {
            u *= self.settings.u_max / speed;
        }
        if !(u.x.is_finite() && u.y.is_finite()) {
            u = Point::zeros();
        }
        let mode = if offset.norm() <= self.settings.hold { Mode::Hold } else { Mode::Transit };
        Decision { command: Command { tick: sample.tick, robot: self.robot, mode, u: [u.x, u.y] }, bid: None }
    }
}

fn build(prior: &Prior) -> Result<Box<dyn Policy>, String> {
    Ok(Box::new(StationKeeping::new(prior)?))
}

/// The built-in policies and this one.
pub fn registry() -> Registry {
    let mut registry = Registry::builtin();
    // The name is new to the built-in registry.
    registry.register(NAME, build).unwrap_or_else(|e| unreachable!("{e}"));
    registry
}

#[cfg(test)]
mod tests {
    use super::*;
    use agent::ControllerConfig;
    use cellmap::Rect;

    fn prior(desired: Vec<u32>, settings: &str) -> Prior {
        let map = Arc::new(CellMap::grid(4, 4, Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 }).expect("grid"));
        let settings = match serde_json::from_str(settings).expect("json") {
            serde_json::Value::Object(m) => m,
            other => panic!("{other}"),
        };
        let config = ControllerConfig { settings, ..ControllerConfig::default() };
        Prior { robot: RobotId(7), map, desired: desired.into(), schedule: None, control_dt: 0.1, config, target: None }
    }

    fn sample(tick: u64, pos: [f64; 2], flow: [f64; 2]) -> Sample {
        Sample { robot: RobotId(7), tick, t: tick as f64 * 0.1, pos, flow }
    }

    #[test]
    fn a_robot_heads_for_the_nearest_wanted_cell_against_the_flow_within_its_budget_and_never_bids() {
        // Only cell 5 (x 20..40, y 20..40; centre (30, 30)) and cell 15 are wanted.
        let mut desired = vec![0; 16];
        desired[5] = 3;
        desired[15] = 3;
        let mut p = StationKeeping::new(&prior(desired, r#"{"gain": 0.5, "u_max": 3.0}"#)).expect("built");
        // From cell 0's centre, cell 5's centre is nearest.
        let d = p.step(&sample(0, [10.0, 10.0], [0.0, 0.0]), &[]);
        assert!(d.bid.is_none());
        assert_eq!((d.command.tick, d.command.robot, d.command.mode), (0, RobotId(7), Mode::Transit));
        let u = Point::new(d.command.u[0], d.command.u[1]);
        assert!((u.norm() - 3.0).abs() < 1e-12, "saturated at u_max: {u}");
        assert!((u.normalize() - Point::new(1.0, 1.0).normalize()).norm() < 1e-12, "toward (30, 30): {u}");
        // Near the goal it cancels the flow and corrects the small offset; the goal stays.
        let d = p.step(&sample(1, [29.0, 30.0], [0.4, -0.2]), &[]);
        assert_eq!(d.command.mode, Mode::Hold);
        assert!((d.command.u[0] - (0.5 - 0.4)).abs() < 1e-12 && (d.command.u[1] - 0.2).abs() < 1e-12, "{:?}", d.command.u);
        let d = p.step(&sample(2, [75.0, 75.0], [0.0, 0.0]), &[]);
        assert!(d.command.u[0] < 0.0 && d.command.u[1] < 0.0, "still bound for cell 5, not 15: {:?}", d.command.u);
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let wanted = vec![1; 16];
        let e = StationKeeping::new(&prior(wanted.clone(), r#"{"gian": 1.0}"#)).expect_err("a misspelt field");
        assert!(e.contains("gian") && e.contains("[controller.settings]"), "{e}");
        let e = StationKeeping::new(&prior(wanted, r#"{"u_max": -1.0}"#)).expect_err("a negative budget");
        assert!(e.contains("u_max"), "{e}");
        let e = StationKeeping::new(&prior(vec![0; 16], "{}")).expect_err("nothing wanted");
        assert!(e.contains("no cell"), "{e}");
        assert!(registry().knows(NAME) && registry().knows("auction"));
    }
}
