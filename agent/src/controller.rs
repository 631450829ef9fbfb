//! The robot controller: Algorithm 1 (the auction) and eq. (3) (the hybrid leave/stay law).
//! Equation numbers follow the paper's source: (1) kinematics, (2) the multi-gyre flow, (3) the
//! control law (`eq:control`; issue #2 calls it eq. (4)), (4)-(5) the macroscopic model.
//!
//! Per control tick the controller gets its own `Sample` and the bids its cell's bus delivered
//! this tick, and returns the `Command` to hold over the next control period plus, on auction
//! ticks, the `Bid` to post to its current cell. The auction's semantics (see
//! `cellbus::local`): a bid posted at round r's tick is decided on at the next tick, with the
//! round-r bids of the cell bid for, own bid included. Every member of a cell sees the same
//! set, ranks it the same way (distance to the boundary, ties by robot id) and so agrees on
//! who leaves, with no coordinator.

use std::sync::Arc;

use cellbus::{Bid, CellId, Command, Mode, RobotId, Sample};
use cellmap::{CellMap, Point};

use crate::config::{ControllerConfig, ControllerError, Policy as Named, Schedule};
use crate::policy::{self, Custom, Policy, Prior};

/// What one step produces (the protocol's `Decision`).
pub type Output = cellbus::Decision;

/// One robot's controller: a built-in policy, or one a user's crate registered
/// (`crate::policy`). The world and the transports drive any of them the same way.
#[derive(Debug)]
pub enum Controller {
    Auction(Auction),
    Passive(Passive),
    Baseline(Baseline),
    Custom(Custom),
}

impl Controller {
    /// The controller for `robot`, for a control period of `control_dt` time units. `target`
    /// is the cell the baseline's plan (`cellmap::assign`) gives this robot; the other
    /// policies ignore it.
    pub fn new(
        robot: RobotId,
        config: &ControllerConfig,
        control_dt: f64,
        map: Arc<CellMap>,
        desired: Arc<[u32]>,
        target: Option<CellId>,
    ) -> Result<Controller, ControllerError> {
        Ok(match &config.policy {
            Named::Auction => {
                let schedule = Schedule::new(config.t_a, config.t_c, control_dt)?;
                Controller::Auction(Auction {
                    robot,
                    c: config.c,
                    d_min: config.d_min,
                    flow_floor: config.flow_floor,
                    schedule,
                    map,
                    desired,
                    task: Task::Stay,
                    pending: None,
                    cell: None,
                })
            }
            Named::Passive => Controller::Passive(Passive { robot }),
            Named::Named(name) => {
                let prior = Prior {
                    robot,
                    schedule: config.auction_schedule(control_dt)?,
                    control_dt,
                    config: config.clone(),
                    map,
                    desired,
                    target,
                };
                Controller::Custom(Custom { robot, policy: policy::registry().build(name, &prior)? })
            }
            Named::Baseline => {
                let target = target.filter(|c| c.index() < map.len()).ok_or(ControllerError::BaselineTarget(robot.0))?;
                Controller::Baseline(Baseline {
                    robot,
                    config: config.baseline.clone(),
                    control_dt,
                    goal: map.centroid(target),
                    start: None,
                    integral: Point::zeros(),
                    last_error: None,
                })
            }
        })
    }

    /// One control tick: decide with the delivered `bids` and the robot's own `sample`.
    pub fn step(&mut self, sample: &Sample, bids: &[Bid]) -> Output {
        match self {
            Controller::Auction(a) => a.step(sample, bids),
            Controller::Passive(p) => p.step(sample),
            Controller::Baseline(b) => b.step(sample),
            Controller::Custom(c) => c.policy.step(sample, bids),
        }
    }

    /// The robot this controller drives (see also `Decide`).
    pub fn robot(&self) -> RobotId {
        match self {
            Controller::Auction(a) => a.robot,
            Controller::Passive(p) => p.robot,
            Controller::Baseline(b) => b.robot,
            Controller::Custom(c) => c.robot,
        }
    }
}

impl Policy for Auction {
    fn step(&mut self, sample: &Sample, bids: &[Bid]) -> Output {
        Auction::step(self, sample, bids)
    }
}

impl Policy for Passive {
    fn step(&mut self, sample: &Sample, _bids: &[Bid]) -> Output {
        Passive::step(self, sample)
    }
}

impl Policy for Baseline {
    fn step(&mut self, sample: &Sample, _bids: &[Bid]) -> Output {
        Baseline::step(self, sample)
    }
}

impl cellbus::Decide for Controller {
    fn decide(&mut self, sample: &Sample, bids: &[Bid]) -> cellbus::Decision {
        self.step(sample, bids)
    }
}

/// A drifter: never actuates, never bids.
#[derive(Debug, Clone)]
pub struct Passive {
    robot: RobotId,
}

impl Passive {
    fn step(&mut self, sample: &Sample) -> Output {
        let command = Command { tick: sample.tick, robot: self.robot, mode: Mode::Passive, u: [0.0; 2] };
        Output { command, bid: None }
    }
}

/// The paper's comparison baseline: its target cell was planned before the run; it tracks a
/// straight line from where it started to that cell's centre at a fixed speed, with a PID
/// follower that treats the flow as a disturbance, and then holds station there. It never
/// bids. Its effort is the world's integral of |u| dt, as for every policy.
#[derive(Debug, Clone)]
pub struct Baseline {
    robot: RobotId,
    config: crate::config::BaselineConfig,
    control_dt: f64,
    goal: Point,
    /// Where and when the robot started (its first sample).
    start: Option<(Point, f64)>,
    integral: Point,
    last_error: Option<Point>,
}

impl Baseline {
    fn step(&mut self, sample: &Sample) -> Output {
        let pos = Point::new(sample.pos[0], sample.pos[1]);
        let (p0, t0) = *self.start.get_or_insert((pos, sample.t));
        let line = self.goal - p0;
        let length = line.norm();
        let dir = if length > 0.0 { line / length } else { Point::zeros() };
        let along = (self.config.speed * (sample.t - t0)).min(length);
        let reference = p0 + dir * along;
        let arrived = along >= length;
        let v_ref = if arrived { Point::zeros() } else { dir * self.config.speed };
        let error = reference - pos;
        let derivative = self.last_error.map_or(Point::zeros(), |e| (error - e) / self.control_dt);
        self.last_error = Some(error);
        let c = &self.config;
        let mut u = v_ref + error * c.kp + (self.integral + error * self.control_dt) * c.ki + derivative * c.kd;
        let speed = u.norm();
        if speed > c.u_max {
            // Saturated: clip, and hold the integral (no wind-up).
            u *= c.u_max / speed;
        } else {
            self.integral += error * self.control_dt;
        }
        if !u.x.is_finite() || !u.y.is_finite() {
            u = Point::zeros();
        }
        let mode = if arrived { Mode::Hold } else { Mode::Transit };
        let command = Command { tick: sample.tick, robot: self.robot, mode, u: [u.x, u.y] };
        Output { command, bid: None }
    }
}

/// The task an auction assigned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Task {
    Stay,
    /// Leave `from`; held until the robot is no longer in it.
    Leave {
        from: CellId,
    },
}

/// The paper's distributed auction controller.
#[derive(Debug, Clone)]
pub struct Auction {
    robot: RobotId,
    c: f64,
    d_min: f64,
    flow_floor: f64,
    schedule: Schedule,
    map: Arc<CellMap>,
    desired: Arc<[u32]>,
    task: Task,
    /// Our own bid of the last auction tick, awaiting that round's bids.
    pending: Option<Bid>,
    /// The cell we were in at the last tick: where `locate` looks first.
    cell: Option<CellId>,
}

impl Auction {
    fn step(&mut self, sample: &Sample, bids: &[Bid]) -> Output {
        let pos = Point::new(sample.pos[0], sample.pos[1]);
        let flow = Point::new(sample.flow[0], sample.flow[1]);
        let cell = self.map.locate_from(pos, self.cell);
        self.cell = cell;

        if let Some(own) = self.pending.take() {
            self.task = self.decide(&own, bids);
        }
        if let Task::Leave { from } = self.task
            && cell != Some(from)
        {
            self.task = Task::Stay;
        }

        let mut command = Command { tick: sample.tick, robot: self.robot, mode: Mode::Outside, u: [0.0; 2] };
        let Some(cell) = cell else {
            // Outside the workspace (open walls): no cell to bid in or to be kept in.
            return Output { command, bid: None };
        };
        let distance = self.map.distance_to_boundary(pos, cell);

        // (round, tick within the round): one division for the auction, the round and the
        // actuation window.
        let (round, within) = self.schedule.split(sample.tick);
        let bid = (within == 0).then_some(Bid { tick: sample.tick, robot: self.robot, cell, round, distance });
        self.pending = bid;

        let (mode, sign) = match self.task {
            Task::Leave { .. } => (Mode::Leave, 1.0),
            Task::Stay if distance < self.d_min => (Mode::StayActive, -1.0),
            Task::Stay => (Mode::StayPassive, 0.0),
        };
        command.mode = mode;
        if sign != 0.0 && within < self.schedule.active_ticks {
            let n = outward_normal(pos, flow, self.map.centroid(cell), self.flow_floor);
            let u = n * (sign * self.c);
            command.u = [u.x, u.y];
        }
        Output { command, bid }
    }

    /// Algorithm 1 for our own cell at the round of `own`: rank the round's bids of that cell
    /// by distance to the boundary (nearest first, ties by robot id); if the cell holds more
    /// robots than desired, the first `N_i - N-bar_i` leave and the rest stay.
    ///
    /// Bids of another round or cell (stale, misrouted) are ignored, a robot's duplicate bids
    /// count once with its nearest claim, and our own bid counts even if the bus did not hand
    /// it back. Only our own rank is needed, so this counts instead of sorting: one pass and
    /// no allocation when the bids come sorted by robot id, as every transport delivers them.
    fn decide(&self, own: &Bid, bids: &[Bid]) -> Task {
        let counts = |b: &&Bid| b.round == own.round && b.cell == own.cell && b.robot != own.robot && b.distance.is_finite();
        let (members, ahead) = if bids.is_sorted_by_key(|b| b.robot) {
            tally(own, bids.iter().filter(counts))
        } else {
            let mut sorted: Vec<&Bid> = bids.iter().filter(counts).collect();
            sorted.sort_by_key(|b| b.robot);
            tally(own, sorted.into_iter())
        };
        let desired = self.desired.get(own.cell.index()).copied().unwrap_or(0) as usize;
        let surplus = members.saturating_sub(desired);
        if ahead < surplus { Task::Leave { from: own.cell } } else { Task::Stay }
    }
}

/// For bids grouped by robot id: how many distinct robots bid, ourselves included, and how
/// many of them rank ahead of `own` (nearer the boundary, or as near with a lower id).
fn tally<'a>(own: &Bid, bids: impl Iterator<Item = &'a Bid>) -> (usize, usize) {
    let mut members = 1;
    let mut ahead = 0;
    let mut count = |robot: RobotId, distance: f64| {
        members += 1;
        if distance.total_cmp(&own.distance).then(robot.cmp(&own.robot)).is_lt() {
            ahead += 1;
        }
    };
    let mut current: Option<(RobotId, f64)> = None;
    for b in bids {
        current = match current {
            Some((robot, d)) if robot == b.robot => Some((robot, d.min(b.distance))),
            Some((robot, d)) => {
                count(robot, d);
                Some((b.robot, b.distance))
            }
            None => Some((b.robot, b.distance)),
        };
    }
    if let Some((robot, d)) = current {
        count(robot, d);
    }
    (members, ahead)
}

/// The unit vector n of eq. (3): perpendicular to the measured flow, on the side pointing away
/// from the cell's centroid.
///
/// Read literally, eq. (3a) is omega_i x c F/|F| with omega_i = +z, which rotates F by +90
/// degrees: for a clockwise gyre that points away from the centroid, but for a
/// counter-clockwise gyre it points toward it. The text says U_L pushes the robot toward the
/// cell boundary and U_SA away from it, so we follow the text: the sign is chosen per robot
/// so that n points away from the centroid, and U_L = c n, U_SA = -c n.
///
/// Where the measured flow is slower than `flow_floor` its direction means nothing, so n falls
/// back to the radial direction from the centroid (and +x at the centroid itself): never NaN.
pub fn outward_normal(pos: Point, flow: Point, centroid: Point, flow_floor: f64) -> Point {
    let radial = pos - centroid;
    let speed = flow.norm();
    if speed > flow_floor && speed.is_finite() {
        let perp = Point::new(-flow.y, flow.x) / speed;
        return if perp.dot(&radial) < 0.0 { -perp } else { perp };
    }
    let r = radial.norm();
    if r > 0.0 && r.is_finite() { radial / r } else { Point::new(1.0, 0.0) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellmap::Rect;

    const DT: f64 = 0.1;

    fn map() -> Arc<CellMap> {
        Arc::new(CellMap::grid(4, 4, Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 }).expect("grid"))
    }

    fn controller(robot: u32, desired: Vec<u32>) -> Controller {
        let config = ControllerConfig::default();
        Controller::new(RobotId(robot), &config, DT, map(), desired.into(), None).expect("schedule fits")
    }

    fn sample(robot: u32, tick: u64, pos: [f64; 2], flow: [f64; 2]) -> Sample {
        Sample { tick, robot: RobotId(robot), t: tick as f64 * DT, pos, flow }
    }

    fn u(out: &Output) -> Point {
        Point::new(out.command.u[0], out.command.u[1])
    }

    /// Run one auction in cell 5 ([20,40)^2) with robots at the given positions; returns each
    /// robot's command at the decision tick (tick 1).
    fn auction_in_cell_5(positions: &[[f64; 2]], desired_in_cell: u32) -> Vec<Output> {
        let mut desired = vec![0; 16];
        desired[5] = desired_in_cell;
        let mut robots: Vec<Controller> = (0..positions.len() as u32).map(|r| controller(r, desired.clone())).collect();
        let flow = [0.0, 1.0];
        let bids: Vec<Bid> = robots
            .iter_mut()
            .zip(positions)
            .map(|(c, p)| c.step(&sample(c.robot().0, 0, *p, flow), &[]).bid.expect("tick 0 is an auction"))
            .collect();
        robots.iter_mut().zip(positions).map(|(c, p)| c.step(&sample(c.robot().0, 1, *p, flow), &bids)).collect()
    }

    #[test]
    fn leave_is_perpendicular_to_the_flow_and_points_away_from_the_centroid() {
        // One robot in cell 5, which wants none: it must leave.
        let pos = [36.0, 31.0]; // right of the centroid (30, 30)
        for flow in [[0.0, 1.0], [0.0, -1.0], [0.3, 0.9], [-0.5, -0.2]] {
            let mut desired = vec![0; 16];
            desired[0] = 1;
            let mut c = controller(0, desired);
            let bid = c.step(&sample(0, 0, pos, flow), &[]).bid.expect("auction tick");
            let out = c.step(&sample(0, 1, pos, flow), &[bid]);
            assert_eq!(out.command.mode, Mode::Leave);
            let u = u(&out);
            let f = Point::new(flow[0], flow[1]);
            assert!(u.dot(&f).abs() < 1e-12, "u {u:?} not perpendicular to {f:?}");
            assert!((u.norm() - 2.0).abs() < 1e-12);
            assert!(u.dot(&(Point::new(pos[0], pos[1]) - Point::new(30.0, 30.0))) > 0.0);
        }
    }

    #[test]
    fn stay_active_pushes_toward_the_centroid_and_stay_passive_does_nothing() {
        let mut desired = vec![0; 16];
        desired[5] = 5;
        let mut c = controller(0, desired.clone());
        let near_edge = [38.0, 30.0]; // 2 from the right edge, d_min = 8
        let out = c.step(&sample(0, 0, near_edge, [0.0, 1.0]), &[]);
        assert_eq!(out.command.mode, Mode::StayActive);
        let u = u(&out);
        assert!(u.x < 0.0 && u.y.abs() < 1e-12, "u {u:?} should point left, toward the centre");
        // And in general: perpendicular to the flow, speed c, toward the centroid side.
        for (pos, flow) in [([22.0, 25.0], [0.4, -0.9]), ([33.0, 38.5], [-1.0, 0.2]), ([21.0, 39.0], [0.7, 0.7])] {
            let mut c = controller(0, {
                let mut d = vec![0; 16];
                d[5] = 5;
                d
            });
            let out = c.step(&sample(0, 0, pos, flow), &[]);
            assert_eq!(out.command.mode, Mode::StayActive);
            let (u, f) = (Point::new(out.command.u[0], out.command.u[1]), Point::new(flow[0], flow[1]));
            assert!(u.dot(&f).abs() < 1e-12 && (u.norm() - 2.0).abs() < 1e-12, "u {u:?}");
            assert!(u.dot(&(Point::new(pos[0], pos[1]) - Point::new(30.0, 30.0))) < 0.0, "u {u:?} at {pos:?}");
        }

        let mut c = controller(0, desired);
        let out = c.step(&sample(0, 0, [30.0, 31.0], [1.0, 0.0]), &[]);
        assert_eq!(out.command.mode, Mode::StayPassive);
        assert_eq!(out.command.u, [0.0, 0.0]);
    }

    #[test]
    fn nothing_is_actuated_outside_the_actuation_window() {
        let mut desired = vec![0; 16];
        desired[5] = 5;
        let mut c = controller(0, desired);
        let near_edge = [38.0, 30.0];
        for tick in 0..300 {
            let out = c.step(&sample(0, tick, near_edge, [0.0, 1.0]), &[]);
            let active = tick % 100 < 80; // T_a = 10, T_c = 8, control period 0.1
            assert_eq!(out.command.u != [0.0, 0.0], active, "tick {tick}");
            assert_eq!(out.command.mode, Mode::StayActive);
        }
    }

    #[test]
    fn a_leaving_robot_actuates_only_in_the_window_and_keeps_its_task_outside_it() {
        let mut c = controller(0, vec![0; 16]); // nobody wanted anywhere: always LEAVE
        let pos = [30.0, 34.0];
        let bid = c.step(&sample(0, 0, pos, [1.0, 0.0]), &[]).bid.expect("auction tick");
        let mut delivered = vec![bid];
        for tick in 1..100 {
            let out = c.step(&sample(0, tick, pos, [1.0, 0.0]), &delivered);
            delivered.clear();
            assert_eq!(out.command.mode, Mode::Leave, "tick {tick}");
            assert_eq!(out.command.u != [0.0, 0.0], tick < 80, "tick {tick}");
        }
    }

    #[test]
    fn the_nearest_to_the_boundary_leave_first_and_ties_go_by_robot_id() {
        // Five robots, two wanted: the three nearest the boundary leave.
        let positions = [[30.0, 30.0], [21.0, 30.0], [30.0, 38.0], [22.0, 30.0], [30.0, 22.0]];
        // distances:     10             1             2             2             2
        let outs = auction_in_cell_5(&positions, 2);
        let modes: Vec<Mode> = outs.iter().map(|o| o.command.mode).collect();
        // Robot 1 (d=1) leaves, then the tie at d=2 goes to robots 2 and 3; robot 4 stays.
        assert_eq!(modes[1], Mode::Leave);
        assert_eq!(modes[2], Mode::Leave);
        assert_eq!(modes[3], Mode::Leave);
        assert_ne!(modes[4], Mode::Leave);
        assert_ne!(modes[0], Mode::Leave);
    }

    #[test]
    fn the_decision_does_not_depend_on_delivery_order_or_duplicates() {
        let positions = [[30.0, 30.0], [21.0, 30.0], [30.0, 38.0], [22.0, 30.0], [30.0, 22.0], [25.0, 25.0]];
        let mut desired = vec![0; 16];
        desired[5] = 3;
        let decide = |shuffle: &dyn Fn(Vec<Bid>) -> Vec<Bid>| -> Vec<Mode> {
            let mut robots: Vec<Controller> = (0..6).map(|r| controller(r, desired.clone())).collect();
            let bids: Vec<Bid> = robots
                .iter_mut()
                .zip(&positions)
                .map(|(c, p)| c.step(&sample(c.robot().0, 0, *p, [0.0, 1.0]), &[]).bid.expect("auction tick"))
                .collect();
            let delivered = shuffle(bids);
            robots
                .iter_mut()
                .zip(&positions)
                .map(|(c, p)| c.step(&sample(c.robot().0, 1, *p, [0.0, 1.0]), &delivered).command.mode)
                .collect()
        };
        let sorted = decide(&|b| b);
        let reversed = decide(&|mut b: Vec<Bid>| {
            b.reverse();
            b
        });
        // Every bid twice, the copy claiming a farther distance: the nearest claim counts.
        let doubled = decide(&|b: Vec<Bid>| b.iter().flat_map(|x| [*x, Bid { distance: x.distance + 5.0, ..*x }]).rev().collect());
        assert_eq!(sorted, reversed);
        assert_eq!(sorted, doubled);
        assert_eq!(sorted.iter().filter(|m| **m == Mode::Leave).count(), 3);
    }

    #[test]
    fn nobody_leaves_a_cell_without_a_surplus() {
        let positions = [[30.0, 30.0], [21.0, 30.0], [30.0, 38.0]];
        let outs = auction_in_cell_5(&positions, 3);
        assert!(outs.iter().all(|o| o.command.mode != Mode::Leave));
    }

    #[test]
    fn stale_and_duplicate_bids_do_not_change_the_count() {
        let mut desired = vec![0; 16];
        desired[5] = 1;
        let mut c = controller(0, desired);
        let own = c.step(&sample(0, 0, [30.0, 30.0], [0.0, 1.0]), &[]).bid.expect("auction tick");
        let other = Bid { robot: RobotId(7), distance: 3.0, ..own };
        let stale = Bid { robot: RobotId(8), round: 5, distance: 1.0, ..own };
        let elsewhere = Bid { robot: RobotId(9), cell: CellId(6), distance: 1.0, ..own };
        // Two robots in the cell (us at d=10, robot 7 at d=3), one wanted: robot 7 leaves, we stay.
        let out = c.step(&sample(0, 1, [30.0, 30.0], [0.0, 1.0]), &[other, other, stale, elsewhere]);
        assert_eq!(out.command.mode, Mode::StayPassive);
    }

    #[test]
    fn a_leaving_robot_stays_once_it_has_left_its_cell() {
        let mut desired = vec![0; 16];
        desired[4] = 1;
        let mut c = controller(0, desired);
        let bid = c.step(&sample(0, 0, [39.0, 30.0], [0.0, 1.0]), &[]).bid.expect("auction tick");
        let out = c.step(&sample(0, 1, [39.0, 30.0], [0.0, 1.0]), &[bid]);
        assert_eq!(out.command.mode, Mode::Leave);
        let out = c.step(&sample(0, 2, [41.0, 30.0], [0.0, 1.0]), &[]);
        assert_ne!(out.command.mode, Mode::Leave);
    }

    #[test]
    fn a_still_flow_falls_back_to_the_radial_direction_and_never_gives_nan() {
        let n = outward_normal(Point::new(35.0, 30.0), Point::new(0.0, 0.0), Point::new(30.0, 30.0), 1e-9);
        assert_eq!(n, Point::new(1.0, 0.0));
        let n = outward_normal(Point::new(30.0, 30.0), Point::new(0.0, 0.0), Point::new(30.0, 30.0), 1e-9);
        assert_eq!(n, Point::new(1.0, 0.0));
        let n = outward_normal(Point::new(30.0, 34.0), Point::new(f64::NAN, 0.0), Point::new(30.0, 30.0), 1e-9);
        assert_eq!(n, Point::new(0.0, 1.0));
    }

    #[test]
    fn a_robot_outside_the_workspace_neither_bids_nor_actuates() {
        let mut c = controller(0, vec![1; 16]);
        let out = c.step(&sample(0, 0, [-5.0, 30.0], [0.0, 1.0]), &[]);
        assert_eq!(out.bid, None);
        assert_eq!(out.command.mode, Mode::Outside);
        assert_eq!(out.command.u, [0.0, 0.0]);
    }

    #[test]
    fn a_passive_drifter_never_actuates_or_bids() {
        let config = ControllerConfig { policy: Named::Passive, ..ControllerConfig::default() };
        let mut c = Controller::new(RobotId(3), &config, DT, map(), vec![0; 16].into(), None).expect("passive");
        for tick in 0..200 {
            let out = c.step(&sample(3, tick, [39.0, 39.0], [1.0, 0.0]), &[]);
            assert_eq!(out.command.u, [0.0, 0.0]);
            assert_eq!(out.bid, None);
        }
    }

    #[test]
    fn the_baseline_tracks_its_line_into_its_target_cell_and_holds_there() {
        // Still water, exact kinematics: x += u dt. From the bottom-left cell to cell 10's
        // centre (50, 50).
        let config = ControllerConfig { policy: Named::Baseline, ..ControllerConfig::default() };
        let mut c = Controller::new(RobotId(3), &config, DT, map(), vec![0; 16].into(), Some(CellId(10))).expect("target given");
        let mut pos = Point::new(5.0, 5.0);
        let mut modes = Vec::new();
        for tick in 0..1200u64 {
            let sample = Sample { tick, robot: RobotId(3), t: tick as f64 * DT, pos: [pos.x, pos.y], flow: [0.0; 2] };
            let out = c.step(&sample, &[]);
            assert!(out.bid.is_none(), "the baseline never bids");
            let u = Point::new(out.command.u[0], out.command.u[1]);
            assert!(u.norm() <= config.baseline.u_max + 1e-12);
            modes.push(out.command.mode);
            pos += u * DT;
        }
        assert!((pos - Point::new(50.0, 50.0)).norm() < 0.05, "ends at the centre of cell 10, not {pos:?}");
        assert_eq!(map().locate(pos), Some(CellId(10)));
        assert_eq!(modes[0], Mode::Transit);
        assert_eq!(modes.last().copied(), Some(Mode::Hold));
        // Without its planned target it refuses to exist rather than guess.
        assert!(matches!(
            Controller::new(RobotId(3), &config, DT, map(), vec![0; 16].into(), None),
            Err(ControllerError::BaselineTarget(3))
        ));
    }
}
