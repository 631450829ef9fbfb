//! The world's ground truth and its step.
//!
//! `WorldState` is the one serialisable value that says where everything is: the tick, every
//! vehicle's position, status, accumulated effort and random streams. `World` adds what is
//! rebuilt from the scenario (the flow, the map, parameters) and never saved. One control
//! period is `advance`: each live vehicle integrates `substeps` physics steps of the flow
//! plus its held command plus the noise, then walls apply.

use std::collections::BTreeMap;
use std::sync::Arc;

use cellmap::{CellMap, Point};
use protocol::{CellId, RobotId, Sample};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::flow::Flow;
use crate::physics::{self, Boundary, NoiseConfig, PhysicsConfig};
use crate::rng::{self, Purpose, Stream};

/// Where the robots start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "expected `uniform` or a table `{ cells = [ids..] }`")]
pub enum Initial {
    /// `"uniform"`: uniformly over the whole workspace (the paper's Cases I and II).
    Named(InitialKind),
    /// `{ cells = [..] }`: uniformly over the listed cells, each cell equally likely.
    Cells { cells: Vec<u32> },
}

/// The named initial distributions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialKind {
    Uniform,
}

impl Default for Initial {
    fn default() -> Initial {
        Initial::Named(InitialKind::Uniform)
    }
}

/// Why a vehicle was taken out of the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QuarantineReason {
    /// Its command was not finite.
    NonFiniteCommand,
    /// The flow at its position was not finite.
    NonFiniteFlow,
    /// Its integrated position was not finite.
    NonFinitePosition,
}

/// A vehicle's status.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "status")]
pub enum RobotStatus {
    Live,
    /// Frozen at its last finite position, counted in no cell, given no more samples.
    Quarantined {
        tick: u64,
        reason: QuarantineReason,
    },
}

/// A quarantine event, for the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quarantine {
    pub robot: RobotId,
    pub tick: u64,
    pub t: f64,
    pub reason: QuarantineReason,
}

/// One vehicle's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    pub pos: [f64; 2],
    pub status: RobotStatus,
    /// The cell it is in, `None` outside the workspace or when quarantined.
    pub cell: Option<CellId>,
    /// Accumulated control effort, the integral of |u| dt.
    pub effort: f64,
    noise: Stream,
}

/// The world's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldState {
    pub seed: u64,
    /// Control ticks completed; the time is `tick * control_dt`.
    pub tick: u64,
    pub vehicles: Vec<Vehicle>,
    /// Robot moves between cells, `(from, to) -> count`, `None` = outside.
    pub transitions: BTreeMap<(Option<CellId>, Option<CellId>), u64>,
    pub quarantines: Vec<Quarantine>,
}

/// Why a world could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildWorldError {
    /// An initial-distribution cell id is not in the map.
    #[error("initial cell {cell} does not exist: the map has cells 0..{cells}")]
    NoSuchCell { cell: u32, cells: usize },
    /// The initial-distribution cell list is empty.
    #[error("the initial cell list is empty")]
    NoInitialCells,
}

/// The world: ground truth plus what is rebuilt from the scenario.
#[derive(Debug)]
pub struct World {
    flow: Box<dyn Flow>,
    map: Arc<CellMap>,
    noise: NoiseConfig,
    physics: PhysicsConfig,
    state: WorldState,
    /// Each vehicle's flow at the start of the tick, left by `advance` (not state: rebuilt
    /// from it on demand).
    flow_at: Vec<FlowAt>,
    /// Each vehicle's cell (`Vehicle::cell`, kept here too as one compact array, which the
    /// metrics read every tick without touching the vehicles).
    located: Vec<Option<CellId>>,
    /// The moves between cells of the last `advance`, in robot order.
    last_moves: Vec<(Option<CellId>, Option<CellId>)>,
    gang: Option<Arc<gang::Gang>>,
}

impl World {
    /// A world of `robots` vehicles placed by `initial`, each from its own `Initial` stream.
    pub fn new(
        flow: Box<dyn Flow>,
        map: Arc<CellMap>,
        noise: NoiseConfig,
        physics: PhysicsConfig,
        robots: u32,
        seed: u64,
        initial: &Initial,
    ) -> Result<World, BuildWorldError> {
        let areas: Vec<cellmap::Rect> = match initial {
            Initial::Named(InitialKind::Uniform) => vec![map.bounds()],
            Initial::Cells { cells } => {
                if cells.is_empty() {
                    return Err(BuildWorldError::NoInitialCells);
                }
                let mut rects = Vec::with_capacity(cells.len());
                for &c in cells {
                    if c as usize >= map.len() {
                        return Err(BuildWorldError::NoSuchCell { cell: c, cells: map.len() });
                    }
                    match map.cell(CellId(c)).shape {
                        cellmap::Shape::Rect(r) => rects.push(r),
                    }
                }
                rects
            }
        };
        let vehicles = (0..robots)
            .map(|r| {
                let id = RobotId(r);
                let mut init = rng::stream(seed, id, Purpose::Initial);
                let area = if areas.len() == 1 { areas[0] } else { areas[init.random_range(0..areas.len())] };
                let x = area.x0 + init.random::<f64>() * area.width();
                let y = area.y0 + init.random::<f64>() * area.height();
                let pos = [x, y];
                Vehicle {
                    pos,
                    status: RobotStatus::Live,
                    cell: map.locate(Point::new(x, y)),
                    effort: 0.0,
                    noise: rng::stream(seed, id, Purpose::FlowNoise),
                }
            })
            .collect();
        let state = WorldState { seed, tick: 0, vehicles, transitions: BTreeMap::new(), quarantines: Vec::new() };
        let located = state.vehicles.iter().map(|v| v.cell).collect();
        // The flow at every start, for the first samples and physics steps.
        let flow_at = state.vehicles.iter().map(|v| FlowAt { tick: 0, f: flow.velocity(Point::new(v.pos[0], v.pos[1]), 0.0) }).collect();
        Ok(World { flow, map, noise, physics, state, flow_at, located, last_moves: Vec::new(), gang: None })
    }

    pub fn state(&self) -> &WorldState {
        &self.state
    }

    pub fn map(&self) -> &CellMap {
        &self.map
    }

    /// Every vehicle's cell, robot by robot (`None` outside the workspace or quarantined):
    /// the same as each `Vehicle::cell`, in one compact array.
    pub fn cells(&self) -> &[Option<CellId>] {
        &self.located
    }

    /// The moves between cells (from, to) of the last `advance` (the one that reached the
    /// current tick), in robot order; `transitions` sums them over the run.
    pub fn last_moves(&self) -> &[(Option<CellId>, Option<CellId>)] {
        &self.last_moves
    }

    pub fn robots(&self) -> usize {
        self.state.vehicles.len()
    }

    pub fn tick(&self) -> u64 {
        self.state.tick
    }

    pub fn control_dt(&self) -> f64 {
        self.physics.control_dt()
    }

    /// The simulation time, computed from the tick so it never drifts.
    pub fn time(&self) -> f64 {
        self.state.tick as f64 * self.control_dt()
    }

    /// Step the vehicles on `gang`'s threads from now on (None: on the caller's thread). The
    /// results are the same bits for any number of threads: each vehicle's period depends on
    /// that vehicle alone, and what is gathered (quarantines, transitions) is gathered in
    /// robot-id order.
    pub fn set_gang(&mut self, gang: Option<Arc<gang::Gang>>) {
        self.gang = gang;
    }

    /// Robot `robot`'s sample for this tick: its own position and the fluid velocity it
    /// measures there. `None` for a quarantined vehicle. Measurement noise, if any, comes
    /// from the robot's stream for this tick, so asking twice gives the same sample and a
    /// robot not asked at some tick changes nothing later.
    pub fn sample(&self, robot: RobotId) -> Option<Sample> {
        let i = robot.index();
        let v = self.state.vehicles.get(i)?;
        let seen = Seen { flow: &*self.flow, seed: self.state.seed, measurement_std: self.noise.measurement_std };
        seen.sample(robot, v, self.flow_at[i], self.state.tick, self.time())
    }

    /// Advance one control period with `commands[robot]` held by each robot (quarantined
    /// robots' entries are ignored; robots past the end get u = 0). Returns the vehicles
    /// quarantined during this period.
    pub fn advance(&mut self, commands: &[[f64; 2]]) -> Vec<Quarantine> {
        self.advance_by(|i| commands.get(i).copied().unwrap_or([0.0; 2]))
    }

    /// `advance` with robot i's command `command(i)` (called once for each live robot, from
    /// the gang's threads when there is a gang).
    pub fn advance_by<U: Fn(usize) -> [f64; 2] + Sync>(&mut self, command: U) -> Vec<Quarantine> {
        let n = self.state.vehicles.len();
        let split = self.gang.clone().and_then(|g| {
            let chunk = g.chunk_len(n)?;
            Some((g, chunk))
        });
        let chunk = split.as_ref().map(|&(_, chunk)| chunk);
        let ((), quarantined) = self.period(chunk, |lanes| match &split {
            Some((gang, _)) => gang.each(lanes, |_, lane| lane.advance_all(&command)),
            None => lanes.iter_mut().for_each(|lane| lane.advance_all(&command)),
        });
        quarantined
    }

    /// One control period done robot by robot by `pass`, which gets the vehicles in lanes of
    /// `lane_len` consecutive robots (None: one lane of all) and must call
    /// `PeriodLane::advance` for every robot of every lane, in robot order within a lane; it
    /// may ask each robot's `PeriodLane::sample` first, which is this tick's (the same as
    /// `World::sample` before the period). This is how the in-memory transport does a tick
    /// in one pass: each robot is answered, stepped and integrated before the next one's
    /// turn. The same bits as `sample` for every robot, then `advance_by`, for any split.
    /// Returns what `pass` returned and the vehicles quarantined; if `pass` fails midway the
    /// world is left partly advanced, so the caller gives the run up.
    pub fn period<R>(&mut self, lane_len: Option<usize>, pass: impl FnOnce(&mut [PeriodLane<'_>]) -> R) -> (R, Vec<Quarantine>) {
        let dt = self.physics.dt_s;
        let tick = self.state.tick;
        let step = Period {
            flow: &*self.flow,
            map: &self.map,
            dt,
            control_dt: self.control_dt(),
            t0: self.time(),
            t_next: (tick + 1) as f64 * self.control_dt(),
            k: self.noise.step_scale(dt),
            bounds: self.map.bounds(),
            reflect: self.physics.boundary == Boundary::Reflect,
            substeps: self.physics.substeps,
            tick,
            seen: Seen { flow: &*self.flow, seed: self.state.seed, measurement_std: self.noise.measurement_std },
        };
        let n = self.state.vehicles.len();
        let vehicles = &mut self.state.vehicles;
        let (flow_at, located) = (&mut self.flow_at, &mut self.located);
        let mut lanes: Vec<PeriodLane<'_>> = match lane_len {
            Some(chunk) if chunk > 0 && chunk < n => vehicles
                .chunks_mut(chunk)
                .zip(flow_at.chunks_mut(chunk))
                .zip(located.chunks_mut(chunk))
                .enumerate()
                .map(|(c, ((vehicles, flow_at), located))| PeriodLane {
                    period: &step,
                    part: Part::new(c * chunk, vehicles, flow_at, located),
                })
                .collect(),
            _ => vec![PeriodLane { period: &step, part: Part::new(0, vehicles, flow_at, located) }],
        };
        let out = pass(&mut lanes);

        self.state.tick += 1;
        let mut quarantined = Vec::new();
        self.last_moves.clear();
        for lane in &mut lanes {
            let part = &mut lane.part;
            quarantined.append(&mut part.quarantined);
            for &edge in &part.moves {
                *self.state.transitions.entry(edge).or_insert(0) += 1;
            }
            self.last_moves.extend_from_slice(&part.moves);
        }
        self.state.quarantines.extend_from_slice(&quarantined);
        (out, quarantined)
    }
}

/// The vehicles of one lane of `World::period`: their samples for this tick, and their
/// period.
pub struct PeriodLane<'a> {
    period: &'a Period<'a>,
    part: Part<'a>,
}

impl std::fmt::Debug for PeriodLane<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodLane").field("robots", &self.robots()).field("tick", &self.period.tick).finish()
    }
}

impl PeriodLane<'_> {
    /// The robots of this lane.
    pub fn robots(&self) -> std::ops::Range<usize> {
        self.part.first..self.part.first + self.part.vehicles.len()
    }

    /// Robot `robot`'s sample for this tick, as `World::sample`; None for a quarantined
    /// vehicle or a robot not of this lane. Only before the robot's `advance`.
    #[inline]
    pub fn sample(&self, robot: RobotId) -> Option<Sample> {
        let j = robot.index().checked_sub(self.part.first)?;
        let v = self.part.vehicles.get(j)?;
        self.period.seen.sample(robot, v, self.part.flow_at[j], self.period.tick, self.period.t0)
    }

    /// Robot `robot`'s period with command `cmd` (ignored for a quarantined vehicle). Every
    /// robot of the lane once, in robot order; a robot not of this lane is ignored.
    #[inline]
    pub fn advance(&mut self, robot: RobotId, cmd: [f64; 2]) {
        if let Some(j) = robot.index().checked_sub(self.part.first)
            && j < self.part.vehicles.len()
        {
            self.period.one(&mut self.part, j, cmd);
        }
    }

    /// Every robot's period, robot `i` with `command(i)`.
    fn advance_all<U: Fn(usize) -> [f64; 2]>(&mut self, command: &U) {
        for j in 0..self.part.vehicles.len() {
            let cmd = if self.part.vehicles[j].status == RobotStatus::Live { command(self.part.first + j) } else { [0.0; 2] };
            self.period.one(&mut self.part, j, cmd);
        }
    }
}

/// What a robot's sample is made of this tick, besides its vehicle.
struct Seen<'a> {
    flow: &'a dyn Flow,
    seed: u64,
    measurement_std: f64,
}

impl Seen<'_> {
    /// The sample of `robot` at tick `tick` (time `t`), whose vehicle is `v` and whose flow
    /// the last period left at `at`.
    #[inline(always)]
    fn sample(&self, robot: RobotId, v: &Vehicle, at: FlowAt, tick: u64, t: f64) -> Option<Sample> {
        if v.status != RobotStatus::Live {
            return None;
        }
        // The flow here and now is also the first physics step's: `advance` left it behind
        // (`World::new` for tick 0).
        let mut flow = if at.tick == tick { at.f } else { self.flow.velocity(Point::new(v.pos[0], v.pos[1]), t) };
        if self.measurement_std > 0.0 {
            let mut noise = rng::stream_at(self.seed, robot, Purpose::Measurement, tick);
            let nx: f64 = StandardNormal.sample(&mut noise);
            let ny: f64 = StandardNormal.sample(&mut noise);
            flow += Point::new(nx, ny) * self.measurement_std;
        }
        Some(Sample { robot, tick, t, pos: v.pos, flow: [flow.x, flow.y] })
    }
}

/// One unit of parallel work of `World::advance`: consecutive vehicles, from robot `first`
/// on, and what their period leaves behind.
struct Part<'a> {
    first: usize,
    vehicles: &'a mut [Vehicle],
    flow_at: &'a mut [FlowAt],
    located: &'a mut [Option<CellId>],
    quarantined: Vec<Quarantine>,
    /// Moves between cells, (from, to), in robot order.
    moves: Vec<(Option<CellId>, Option<CellId>)>,
}

impl<'a> Part<'a> {
    fn new(first: usize, vehicles: &'a mut [Vehicle], flow_at: &'a mut [FlowAt], located: &'a mut [Option<CellId>]) -> Part<'a> {
        Part { first, vehicles, flow_at, located, quarantined: Vec::new(), moves: Vec::new() }
    }
}

/// The fluid velocity at a vehicle's position at the start of tick `tick`. It is needed
/// twice, for the robot's sample and for the first physics step.
#[derive(Debug, Clone, Copy)]
struct FlowAt {
    tick: u64,
    f: Point,
}

/// What one control period is for every vehicle.
struct Period<'a> {
    flow: &'a dyn Flow,
    map: &'a CellMap,
    dt: f64,
    control_dt: f64,
    t0: f64,
    t_next: f64,
    k: f64,
    bounds: cellmap::Rect,
    reflect: bool,
    substeps: u32,
    tick: u64,
    seen: Seen<'a>,
}

impl Period<'_> {
    /// The period of vehicle `j` of `part` with command `cmd`: its flow for the next tick,
    /// its cell after the period and its move, if it changed cell, land in the part.
    #[inline(always)]
    fn one(&self, part: &mut Part<'_>, j: usize, cmd: [f64; 2]) {
        let (v, at) = (&mut part.vehicles[j], &mut part.flow_at[j]);
        if v.status == RobotStatus::Live
            && let Some(reason) = self.vehicle(v, at, cmd)
        {
            v.status = RobotStatus::Quarantined { tick: self.tick, reason };
            part.quarantined.push(Quarantine { robot: RobotId((part.first + j) as u32), tick: self.tick, t: self.t0, reason });
        }
        let live = v.status == RobotStatus::Live;
        let now = if live { self.map.locate_from(Point::new(v.pos[0], v.pos[1]), v.cell) } else { None };
        if now != v.cell {
            // A quarantined vehicle leaves the count without moving: not a transition.
            if live {
                part.moves.push((v.cell, now));
            }
            v.cell = now;
        }
        part.located[j] = now;
    }

    /// One vehicle's period: `substeps` physics steps of the flow plus `cmd` plus the noise,
    /// then the walls. Why it was quarantined, if it was.
    ///
    /// Done first without looking at each step's numbers: a flow or position that is not
    /// finite stays so to the period's end (NaN and infinities propagate through the steps
    /// and the walls), so a finite end means every step was finite. Only then, which is rare,
    /// is the period done again from its start, step by step (`vehicle_checked`), to find
    /// the failing step. The same bits either way.
    #[inline]
    fn vehicle(&self, v: &mut Vehicle, at: &mut FlowAt, cmd: [f64; 2]) -> Option<QuarantineReason> {
        let u = Point::new(cmd[0], cmd[1]);
        let speed = u.norm();
        if !speed.is_finite() || self.substeps == 0 {
            return self.vehicle_checked(v, at, cmd);
        }
        // The stream is drawn from a copy (kept in registers), the vehicle's own is moved on
        // only when the period holds.
        let mut noise = v.noise.clone();
        let mut p = Point::new(v.pos[0], v.pos[1]);
        let first = if at.tick == self.tick { at.f } else { self.flow.velocity(p, self.t0) };
        p = self.step(p, first, u, &mut noise);
        for s in 1..self.substeps {
            let f = self.flow.velocity(p, self.t0 + f64::from(s) * self.dt);
            p = self.step(p, f, u, &mut noise);
        }
        if !(p.x.is_finite() && p.y.is_finite()) {
            return self.vehicle_checked(v, at, cmd);
        }
        v.noise = noise;
        v.pos = [p.x, p.y];
        v.effort += speed * self.control_dt;
        *at = FlowAt { tick: self.tick + 1, f: self.flow.velocity(p, self.t_next) };
        None
    }

    /// One physics step from `p` in flow `f` with control `u`: the flow, the control and the
    /// noise, then the walls.
    #[inline(always)]
    fn step(&self, p: Point, f: Point, u: Point, noise: &mut rng::Stream) -> Point {
        let mut next = p + (f + u) * self.dt;
        if self.k > 0.0 {
            let nx: f64 = StandardNormal.sample(noise);
            let ny: f64 = StandardNormal.sample(noise);
            next += Point::new(nx, ny) * self.k;
        }
        if self.reflect {
            next = physics::reflect(next, self.bounds);
        }
        next
    }

    /// `vehicle`, checking every step: a flow or position that is not finite stops the
    /// period there and quarantines the vehicle.
    #[cold]
    fn vehicle_checked(&self, v: &mut Vehicle, at: &mut FlowAt, cmd: [f64; 2]) -> Option<QuarantineReason> {
        let u = Point::new(cmd[0], cmd[1]);
        let speed = u.norm();
        if !speed.is_finite() {
            // Covers NaN or infinite components and finite ones whose norm overflows.
            return Some(QuarantineReason::NonFiniteCommand);
        }
        let mut reason = None;
        let mut p = Point::new(v.pos[0], v.pos[1]);
        let mut done = 0u32;
        for s in 0..self.substeps {
            let f = if s == 0 && at.tick == self.tick { at.f } else { self.flow.velocity(p, self.t0 + f64::from(s) * self.dt) };
            if !(f.x.is_finite() && f.y.is_finite()) {
                reason = Some(QuarantineReason::NonFiniteFlow);
                break;
            }
            let next = self.step(p, f, u, &mut v.noise);
            if !(next.x.is_finite() && next.y.is_finite()) {
                reason = Some(QuarantineReason::NonFinitePosition);
                break;
            }
            p = next;
            done += 1;
        }
        // On a failure the vehicle keeps its last finite position, and the effort of the steps
        // it did make.
        v.pos = [p.x, p.y];
        v.effort += if reason.is_none() { speed * self.control_dt } else { speed * self.dt * f64::from(done) };
        if reason.is_none() {
            *at = FlowAt { tick: self.tick + 1, f: self.flow.velocity(p, self.t_next) };
        }
        reason
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::{Gyres, MultiGyre};
    use cellmap::Rect;

    fn grid() -> Arc<CellMap> {
        Arc::new(CellMap::grid(4, 4, Gyres::default().bounds()).expect("grid"))
    }

    fn world(robots: u32, seed: u64, physics: PhysicsConfig) -> World {
        let flow = Box::new(MultiGyre::new(Gyres::default()));
        World::new(flow, grid(), NoiseConfig::default(), physics, robots, seed, &Initial::default()).expect("world")
    }

    /// A flow that is NaN left of x = 10 and still elsewhere.
    #[derive(Debug)]
    struct Poisoned;

    impl Flow for Poisoned {
        fn velocity(&self, p: Point, _t: f64) -> Point {
            if p.x < 10.0 { Point::new(f64::NAN, 0.0) } else { Point::new(0.0, 0.0) }
        }
        fn bounds(&self) -> Rect {
            Gyres::default().bounds()
        }
    }

    /// No flow at all, so displacements are the noise alone.
    #[derive(Debug)]
    struct Still;

    impl Flow for Still {
        fn velocity(&self, _p: Point, _t: f64) -> Point {
            Point::new(0.0, 0.0)
        }
        fn bounds(&self) -> Rect {
            Gyres::default().bounds()
        }
    }

    /// Variance per component of the displacement of 4000 robots over `ticks` in still water.
    fn displacement_variance(scheme: crate::physics::NoiseScheme, ticks: u32) -> f64 {
        let noise = NoiseConfig { intensity: 35.0, scheme, measurement_std: 0.0 };
        let physics = PhysicsConfig { boundary: Boundary::Open, ..PhysicsConfig::default() };
        let mut w = World::new(Box::new(Still), grid(), noise, physics, 4000, 9, &Initial::default()).expect("world");
        let start: Vec<[f64; 2]> = w.state().vehicles.iter().map(|v| v.pos).collect();
        for _ in 0..ticks {
            w.advance(&[[0.0, 0.0]; 4000]);
        }
        let d: Vec<f64> = w.state().vehicles.iter().zip(&start).flat_map(|(v, s)| [v.pos[0] - s[0], v.pos[1] - s[1]]).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64
    }

    #[test]
    fn the_velocity_scheme_diffuses_with_i_dt_and_euler_maruyama_with_i() {
        // t = 1 (10 control periods of 5 steps of 0.02). Velocity: variance 2 I dt t = 1.4;
        // Euler-Maruyama: 2 I t = 70. 8000 samples: the standard error is about 1.6%.
        let v = displacement_variance(crate::physics::NoiseScheme::Velocity, 10);
        assert!((v / 1.4 - 1.0).abs() < 0.06, "velocity scheme variance {v}, expected 1.4");
        let em = displacement_variance(crate::physics::NoiseScheme::EulerMaruyama, 10);
        assert!((em / 70.0 - 1.0).abs() < 0.06, "Euler-Maruyama variance {em}, expected 70");
    }

    #[test]
    fn robots_measure_the_noise_free_flow_unless_measurement_noise_is_set() {
        let flow = || Box::new(MultiGyre::new(Gyres::default()));
        let exact =
            World::new(flow(), grid(), NoiseConfig::default(), PhysicsConfig::default(), 500, 2, &Initial::default()).expect("world");
        let truth = MultiGyre::new(Gyres::default());
        for r in 0..500 {
            let s = exact.sample(RobotId(r)).expect("live");
            let f = truth.velocity(Point::new(s.pos[0], s.pos[1]), s.t);
            assert_eq!(s.flow, [f.x, f.y]);
        }
        let noise = NoiseConfig { measurement_std: 0.5, ..NoiseConfig::default() };
        let noisy = World::new(flow(), grid(), noise, PhysicsConfig::default(), 500, 2, &Initial::default()).expect("world");
        let errors: Vec<f64> = (0..500)
            .flat_map(|r| {
                let s = noisy.sample(RobotId(r)).expect("live");
                let f = truth.velocity(Point::new(s.pos[0], s.pos[1]), s.t);
                [s.flow[0] - f.x, s.flow[1] - f.y]
            })
            .collect();
        let var = errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64;
        assert!((var.sqrt() / 0.5 - 1.0).abs() < 0.08, "measurement std {}", var.sqrt());
    }

    #[test]
    fn a_robot_is_the_same_whatever_the_swarm_around_it() {
        // Streams depend on (seed, robot, purpose) only, so robot 3 moves identically in a
        // swarm of 5 and of 50, and processing order cannot matter.
        let mut small = world(5, 42, PhysicsConfig::default());
        let mut large = world(50, 42, PhysicsConfig::default());
        for _ in 0..50 {
            small.advance(&[[0.1, -0.2]; 5]);
            large.advance(&[[0.1, -0.2]; 50]);
        }
        let a = small.state().vehicles[3].pos;
        let b = large.state().vehicles[3].pos;
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }

    #[test]
    fn the_same_seed_gives_the_same_state_bit_for_bit() {
        let mut a = world(20, 7, PhysicsConfig::default());
        let mut b = world(20, 7, PhysicsConfig::default());
        for _ in 0..30 {
            a.advance(&[[0.5, 0.5]; 20]);
            b.advance(&[[0.5, 0.5]; 20]);
        }
        let bits = |w: &World| {
            w.state().vehicles.iter().flat_map(|v| [v.pos[0].to_bits(), v.pos[1].to_bits(), v.effort.to_bits()]).collect::<Vec<u64>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.state(), b.state());
        let mut c = world(20, 8, PhysicsConfig::default());
        c.advance(&[[0.5, 0.5]; 20]);
        assert_ne!(a.state().vehicles[0].pos, c.state().vehicles[0].pos);
    }

    #[test]
    fn reflecting_walls_keep_every_robot_in_the_workspace() {
        let mut w = world(300, 3, PhysicsConfig::default());
        for _ in 0..200 {
            w.advance(&[[3.0, -3.0]; 300]);
        }
        let pop = crate::metrics::Population::of(&w);
        assert_eq!(pop.outside, 0);
        assert_eq!(pop.per_cell.iter().sum::<u32>(), 300);
    }

    #[test]
    fn open_walls_let_robots_leave_and_they_are_still_counted() {
        let physics = PhysicsConfig { boundary: Boundary::Open, ..PhysicsConfig::default() };
        let mut w = world(300, 3, physics);
        for _ in 0..200 {
            w.advance(&[[-3.0, -3.0]; 300]);
        }
        let pop = crate::metrics::Population::of(&w);
        assert!(pop.outside > 0, "a strong push toward the origin corner must take some robots out");
        assert_eq!(pop.total(), 300);
        assert!(w.state().transitions.keys().any(|(_, to)| to.is_none()));
    }

    #[test]
    fn non_finite_values_quarantine_the_robot_and_nothing_else() {
        let mut w = World::new(
            Box::new(Poisoned),
            grid(),
            NoiseConfig { intensity: 0.0, ..NoiseConfig::default() },
            PhysicsConfig::default(),
            40,
            5,
            &Initial::default(),
        )
        .expect("world");
        let left: Vec<usize> = w.state().vehicles.iter().enumerate().filter(|(_, v)| v.pos[0] < 10.0).map(|(i, _)| i).collect();
        assert!(!left.is_empty());
        let mut commands = vec![[0.0, 0.0]; 40];
        commands[39] = [f64::INFINITY, 0.0];
        commands[38] = [1e308, 1e308]; // finite, but |u| overflows
        let q = w.advance(&commands);
        for v in &w.state().vehicles {
            assert!(v.pos.iter().all(|c| c.is_finite()));
        }
        let hit: Vec<usize> = q.iter().map(|q| q.robot.index()).collect();
        for i in &left {
            assert!(hit.contains(i), "robot {i} in the NaN region was not quarantined");
        }
        for robot in [38, 39] {
            assert!(q.iter().any(|q| q.robot.0 == robot && q.reason == QuarantineReason::NonFiniteCommand), "robot {robot}");
        }
        assert!(w.state().vehicles.iter().all(|v| v.effort.is_finite()));
        assert_eq!(w.sample(RobotId(hit[0] as u32)), None);
        let pop = crate::metrics::Population::of(&w);
        assert_eq!(pop.quarantined as usize, hit.len());
        assert_eq!(pop.total(), 40);
        // Quarantined robots stay put.
        let before = w.state().vehicles[hit[0]].pos;
        w.advance(&commands);
        assert_eq!(w.state().vehicles[hit[0]].pos, before);
    }

    /// A flow that carries everything left at speed 2 right of x = 10 and is NaN left of it.
    #[derive(Debug)]
    struct Drain;

    impl Flow for Drain {
        fn velocity(&self, p: Point, _t: f64) -> Point {
            if p.x < 10.0 { Point::new(f64::NAN, 0.0) } else { Point::new(-2.0, 0.0) }
        }
        fn bounds(&self) -> Rect {
            Gyres::default().bounds()
        }
    }

    #[test]
    fn a_robot_that_fails_within_a_period_keeps_its_last_finite_step_and_the_draws_made_before() {
        let noise = NoiseConfig { intensity: 1e-12, ..NoiseConfig::default() };
        let mut w = World::new(Box::new(Drain), grid(), noise, PhysicsConfig::default(), 2, 3, &Initial::default()).expect("world");
        w.state.vehicles[0].pos = [10.05, 40.0];
        w.state.vehicles[1].pos = [60.0, 40.0];
        for at in &mut w.flow_at {
            at.tick = u64::MAX; // computed afresh at the new positions
        }
        // Net speed 1.5 to the left at dt = 0.02: 10.02, 9.99, and the third step's flow is NaN.
        let q = w.advance(&[[0.5, 0.0], [0.5, 0.0]]);
        assert_eq!(q.len(), 1, "{q:?}");
        assert_eq!((q[0].robot, q[0].reason), (RobotId(0), QuarantineReason::NonFiniteFlow));
        let v = &w.state.vehicles[0];
        assert!((v.pos[0] - 9.99).abs() < 1e-6 && (v.pos[1] - 40.0).abs() < 1e-6, "{:?}", v.pos);
        assert!((v.effort - 0.5 * 0.02 * 2.0).abs() < 1e-15, "the effort of the two steps made: {}", v.effort);
        // Two steps drew two normals each; the failing step drew none.
        let mut expect = rng::stream(3, RobotId(0), Purpose::FlowNoise);
        for _ in 0..4 {
            let _: f64 = StandardNormal.sample(&mut expect);
        }
        assert_eq!(v.noise, expect);
        // The other robot's period held: five steps, all its draws.
        let mut expect = rng::stream(3, RobotId(1), Purpose::FlowNoise);
        for _ in 0..10 {
            let _: f64 = StandardNormal.sample(&mut expect);
        }
        assert_eq!(w.state.vehicles[1].noise, expect);
        assert!((w.state.vehicles[1].pos[0] - (60.0 - 1.5 * 0.1)).abs() < 1e-6);
    }

    #[test]
    fn a_period_in_lanes_gives_the_samples_and_the_steps_of_sample_then_advance() {
        // Measurement noise, a flow that poisons robots left of x = 10 (quarantines mid-run)
        // and a command that depends on the sample: each robot's sample and period in its
        // lane must be what `sample` for all and then `advance_by` give, for any lane length.
        let noise = NoiseConfig { measurement_std: 0.3, ..NoiseConfig::default() };
        let make =
            || World::new(Box::new(Poisoned), grid(), noise.clone(), PhysicsConfig::default(), 37, 9, &Initial::default()).expect("world");
        let command = |s: &Sample| [0.01 * s.flow[0] - 0.5, 0.2 * (s.pos[1] / 80.0)];
        let mut reference = make();
        let mut log = Vec::new();
        for _ in 0..30 {
            let samples: Vec<Option<Sample>> = (0..37).map(|r| reference.sample(RobotId(r))).collect();
            let q = reference.advance_by(|i| samples[i].as_ref().map_or([0.0; 2], command));
            log.push((samples, q));
        }
        assert!(log.iter().any(|(_, q)| !q.is_empty()), "some robot is quarantined on the way");
        for lane_len in [None, Some(1), Some(7), Some(36), Some(37), Some(64)] {
            let mut w = make();
            for (tick, (samples, q)) in log.iter().enumerate() {
                let mut seen = vec![None; 37];
                let ((), got) = w.period(lane_len, |lanes| {
                    let mut next = 0;
                    for lane in lanes.iter_mut() {
                        assert_eq!(lane.robots().start, next, "lanes cover the robots in order");
                        next = lane.robots().end;
                        for i in lane.robots() {
                            let s = lane.sample(RobotId(i as u32));
                            lane.advance(RobotId(i as u32), s.as_ref().map_or([0.0; 2], command));
                            seen[i] = s;
                        }
                    }
                    assert_eq!(next, 37);
                });
                // Compared by their bits: the poisoned flow's NaN is no equal of itself.
                let bits = |s: &[Option<Sample>]| -> Vec<Option<(RobotId, u64, [u64; 5])>> {
                    s.iter()
                        .map(|s| s.map(|s| (s.robot, s.tick, [s.t, s.pos[0], s.pos[1], s.flow[0], s.flow[1]].map(f64::to_bits))))
                        .collect()
                };
                assert_eq!(bits(&seen), bits(samples), "lanes of {lane_len:?}, tick {tick}");
                assert_eq!(&got, q, "lanes of {lane_len:?}, tick {tick}");
            }
            assert_eq!(w.state, reference.state, "lanes of {lane_len:?}");
            assert_eq!(w.last_moves, reference.last_moves);
        }
    }

    #[test]
    fn initial_cells_place_robots_only_in_those_cells() {
        let flow = Box::new(MultiGyre::new(Gyres::default()));
        let w = World::new(flow, grid(), NoiseConfig::default(), PhysicsConfig::default(), 200, 1, &Initial::Cells { cells: vec![5, 6] })
            .expect("world");
        let pop = crate::metrics::Population::of(&w);
        assert_eq!(pop.per_cell[5] + pop.per_cell[6], 200);
        assert!(pop.per_cell[5] > 50 && pop.per_cell[6] > 50);
        let flow = Box::new(MultiGyre::new(Gyres::default()));
        let e = World::new(flow, grid(), NoiseConfig::default(), PhysicsConfig::default(), 1, 1, &Initial::Cells { cells: vec![16] });
        assert!(matches!(e, Err(BuildWorldError::NoSuchCell { cell: 16, .. })));
    }

    #[test]
    fn effort_is_the_integral_of_the_command_speed() {
        let mut w = world(2, 1, PhysicsConfig::default());
        for _ in 0..10 {
            w.advance(&[[3.0, 4.0], [0.0, 0.0]]);
        }
        // |u| = 5 over 10 control periods of 0.1.
        assert!((w.state().vehicles[0].effort - 5.0).abs() < 1e-12);
        assert_eq!(w.state().vehicles[1].effort, 0.0);
    }
}
