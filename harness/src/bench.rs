//! The in-process speed benchmark, shared by `harness bench` and `cargo bench -p harness`:
//! times whole runs of a scenario with no output and reports robot-substeps per second,
//! beside the arithmetic limit (`bare_limit`): the same robot-substeps doing nothing but
//! eq. (2) and the noise.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use cellmap::Point;
use rand_distr::{Distribution, StandardNormal};
use world::rng::{self, Purpose};

use std::sync::Arc;

use agent::Controller;
use cellbus::protocol::Decide;
use cellbus::{Order, RobotId};
use world::PeriodLane;
use world_process::driver::SwarmError;

use crate::inproc::{self, RunError};
use scenario::Resolved;
use scenario::record::{NullSink, Recorder};

/// One timed run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub wall_s: f64,
    pub robot_substeps: u64,
    pub rmse_final: f64,
}

impl Timing {
    pub fn per_second(&self) -> f64 {
        self.robot_substeps as f64 / self.wall_s
    }
}

/// Run `resolved` `repeat` times on `threads` threads, and time each run.
pub fn time_runs(resolved: &Resolved, repeat: u32, threads: usize) -> Result<Vec<Timing>, RunError> {
    let s = &resolved.scenario;
    let stop = AtomicBool::new(false);
    (0..repeat.max(1))
        .map(|_| {
            let start = Instant::now();
            let summary = inproc::run_in_process(s, &resolved.source, threads, &mut NullSink, &stop)?;
            let wall_s = start.elapsed().as_secs_f64();
            let robot_substeps = u64::from(s.robots) * summary.ticks * u64::from(s.physics.substeps);
            Ok(Timing { wall_s, robot_substeps, rmse_final: summary.rmse_final })
        })
        .collect()
}

/// What `measure` timed: the runs, the arithmetic limit and the protocol-free floor, run k
/// of each measured one after the other.
#[derive(Debug, Clone, Default)]
pub struct Measured {
    pub runs: Vec<Timing>,
    pub bare: Vec<Timing>,
    pub floor: Vec<Timing>,
}

/// `time_runs`, `bare_limit` and `floor`, one of each in turn `repeat` times (run, limit,
/// floor, run, ...), so that the three see the same machine: on a shared machine each drifts
/// by 10-20% from one minute to the next, which separate series turn into wrong ratios.
pub fn measure(resolved: &Resolved, repeat: u32, threads: usize) -> Result<Measured, RunError> {
    let mut m = Measured::default();
    for _ in 0..repeat.max(1) {
        m.runs.extend(time_runs(resolved, 1, threads)?);
        m.bare.extend(bare_limit(resolved, 1, threads)?);
        m.floor.extend(floor(resolved, 1, threads)?);
    }
    Ok(m)
}

/// The protocol-free floor of a run: the run's own world, controllers and recorder (into no
/// files) stepped directly, each robot's sample, decision and period in one pass on
/// `threads` threads, with no messages, no `RobotSide`, no driver and no auctions (every
/// robot decides with no bids, so its trajectory is not the run's: only the cost per tick is
/// comparable). What a run costs beyond it is the tick protocol and the cell bus; what the
/// floor costs beyond `bare_limit` is the work the paper's run needs besides eq. (2) and the
/// noise (the controller, the walls, the control term, the effort, the cells, the record).
pub fn floor(resolved: &Resolved, repeat: u32, threads: usize) -> Result<Vec<Timing>, RunError> {
    let s = &resolved.scenario;
    let control_dt = s.physics.control_dt();
    let schedule = s.auction_schedule()?;
    let gang = inproc::gang(threads)?;
    let n = s.robots as usize;
    let lane_len = gang.as_ref().and_then(|g| g.chunk_len(n));
    let mut timings = Vec::new();
    for _ in 0..repeat.max(1) {
        let scenario::Setup { map, desired, mut world } = s.setup()?;
        world.set_gang(gang.clone());
        let targets = scenario::plan::targets(s, &world, &desired)?;
        let mut controllers = (0..s.robots)
            .map(|r| {
                let target = targets.get(r as usize).copied();
                Controller::new(RobotId(r), &s.controller, control_dt, Arc::clone(&map), Arc::clone(&desired), target)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut commands: Vec<Option<Order>> = vec![None; n];
        let mut sink = NullSink;
        let mut rec = Recorder::start(s, &resolved.source, desired.to_vec(), schedule, &world, &mut sink).map_err(SwarmError::from)?;
        let began = Instant::now();
        while world.tick() < s.ticks() {
            let chunk = lane_len.unwrap_or(n).max(1);
            let mut robots: Vec<_> = controllers.chunks_mut(chunk).zip(commands.chunks_mut(chunk)).collect();
            world.period(lane_len, |lanes| {
                let mut work: Vec<_> = lanes.iter_mut().zip(robots.iter_mut()).collect();
                let step = |_: usize, (lane, (controllers, commands)): &mut (&mut PeriodLane<'_>, &mut (&mut [Controller], &mut [Option<Order>]))| {
                    let first = lane.robots().start;
                    for i in lane.robots() {
                        let robot = RobotId(i as u32);
                        let Some(sample) = lane.sample(robot) else {
                            commands[i - first] = None;
                            lane.advance(robot, [0.0; 2]);
                            continue;
                        };
                        let decision = controllers[i - first].decide(&sample, &[]);
                        commands[i - first] = Some(decision.command.order());
                        lane.advance(robot, decision.command.u);
                    }
                };
                match &gang {
                    Some(g) => g.each(&mut work, step),
                    None => work.iter_mut().enumerate().for_each(|(c, w)| step(c, w)),
                }
            });
            rec.tick(&world, &commands).map_err(SwarmError::from)?;
        }
        let wall_s = began.elapsed().as_secs_f64();
        let robot_substeps = u64::from(s.robots) * world.tick() * u64::from(s.physics.substeps);
        timings.push(Timing { wall_s, robot_substeps, rmse_final: rec.rmse() });
    }
    Ok(timings)
}

/// The arithmetic limit of a run: every robot-substep of `resolved` evaluates the run's own
/// flow (`Flow::velocity`, eq. (2) for the multi-gyre) and draws the noise of the run's own
/// streams, integrated with one Euler step, on `threads` threads (robots split evenly, no
/// other work, no synchronisation), `repeat` times. A run cannot be faster than this.
pub fn bare_limit(resolved: &Resolved, repeat: u32, threads: usize) -> Result<Vec<Timing>, RunError> {
    let s = &resolved.scenario;
    let setup = s.setup()?;
    let flow = s.build_flow()?;
    let start: Vec<[f64; 2]> = setup.world.state().vehicles.iter().map(|v| v.pos).collect();
    let ticks = s.ticks();
    let (dt, substeps) = (s.physics.dt_s, s.physics.substeps);
    let control_dt = s.physics.control_dt();
    let k = s.noise.step_scale(dt);
    let threads = threads.max(1);
    let per = start.len().div_ceil(threads).max(1);
    Ok((0..repeat.max(1))
        .map(|_| {
            let began = Instant::now();
            let sum: f64 = std::thread::scope(|scope| {
                let handles: Vec<_> = start
                    .chunks(per)
                    .enumerate()
                    .map(|(c, chunk)| {
                        let flow = &*flow;
                        scope.spawn(move || {
                            let mut sum = 0.0;
                            for (j, &pos) in chunk.iter().enumerate() {
                                let id = RobotId((c * per + j) as u32);
                                let mut noise = rng::stream(s.seed, id, Purpose::FlowNoise);
                                let mut p = Point::new(pos[0], pos[1]);
                                for tick in 0..ticks {
                                    let t0 = tick as f64 * control_dt;
                                    for step in 0..substeps {
                                        let f = flow.velocity(p, t0 + f64::from(step) * dt);
                                        let nx: f64 = StandardNormal.sample(&mut noise);
                                        let ny: f64 = StandardNormal.sample(&mut noise);
                                        p += f * dt + Point::new(nx, ny) * k;
                                    }
                                }
                                sum += p.x + p.y;
                            }
                            sum
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().unwrap_or(f64::NAN)).sum()
            });
            let wall_s = began.elapsed().as_secs_f64();
            let robot_substeps = start.len() as u64 * ticks * u64::from(substeps);
            // The positions' sum keeps the loop from being optimised away.
            Timing { wall_s, robot_substeps, rmse_final: sum }
        })
        .collect())
}

/// The cost of the run's velocity code alone: nanoseconds per `Flow::velocity` call, on one
/// thread, over the run's initial positions at the first `ticks` control times (best of
/// `repeat`).
pub fn velocity_ns(resolved: &Resolved, repeat: u32) -> Result<f64, RunError> {
    let s = &resolved.scenario;
    let setup = s.setup()?;
    let flow = s.build_flow()?;
    let points: Vec<Point> = setup.world.state().vehicles.iter().map(|v| Point::new(v.pos[0], v.pos[1])).collect();
    let control_dt = s.physics.control_dt();
    let calls = 4_000_000usize;
    let rounds = calls.div_ceil(points.len().max(1));
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let began = Instant::now();
        let mut sum = Point::new(0.0, 0.0);
        for round in 0..rounds {
            let t = round as f64 * control_dt;
            for p in &points {
                sum += flow.velocity(*p, t);
            }
        }
        let ns = began.elapsed().as_secs_f64() * 1e9 / (rounds * points.len()).max(1) as f64;
        // The sum keeps the loop from being optimised away.
        best = best.min(if sum.x.is_nan() { f64::INFINITY } else { ns });
    }
    Ok(best)
}

/// The report of the in-process runs beside the arithmetic limit and the protocol-free floor
/// on the same threads.
pub fn report_with_limit(resolved: &Resolved, m: &Measured, velocity_ns: f64, threads: usize) -> String {
    let median = |t: &[Timing]| {
        let mut w: Vec<f64> = t.iter().map(|t| t.wall_s).collect();
        w.sort_by(f64::total_cmp);
        w.get(w.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (run, limit, floor) = (median(&m.runs), median(&m.bare), median(&m.floor));
    let rate = |t: &[Timing], wall: f64| t.first().map_or(0.0, |t| t.robot_substeps as f64 / wall / 1e6);
    // Run k beside limit k, measured one after the other.
    let paired = |a: &[Timing], b: &[Timing]| {
        let mut pairs: Vec<f64> = a.iter().zip(b).map(|(a, b)| a.wall_s / b.wall_s).collect();
        pairs.sort_by(f64::total_cmp);
        match pairs.as_slice() {
            [] => String::new(),
            p => format!(" (run by run: median {:.2}x, {:.2}-{:.2}x)", p[p.len() / 2], p[0], p[p.len() - 1]),
        }
    };
    format!(
        "{}bare limit (eq. (2) + noise only, {threads} threads): wall median {limit:.3} s, {:.1} M robot-substeps/s; the run takes {:.2}x the limit{}\n\
         protocol-free floor (world, controllers and record stepped directly; no messages, no auctions): wall median {floor:.3} s, {:.2}x the limit{}; the run takes {:.2}x the floor\n\
         velocity code alone: {velocity_ns:.1} ns per call (one thread)\n",
        report(resolved, &m.runs, threads),
        rate(&m.bare, limit),
        run / limit,
        paired(&m.runs, &m.bare),
        floor / limit,
        paired(&m.floor, &m.bare),
        run / floor,
    )
}

/// The report lines for a set of timings.
pub fn report(resolved: &Resolved, timings: &[Timing], threads: usize) -> String {
    let s = &resolved.scenario;
    let mut walls: Vec<f64> = timings.iter().map(|t| t.wall_s).collect();
    walls.sort_by(f64::total_cmp);
    let best = timings.iter().map(Timing::per_second).fold(0.0, f64::max);
    let median = walls[walls.len() / 2];
    format!(
        "{} in-process ({threads} threads): N = {}, t_end = {}, {} runs: wall median {:.3} s (min {:.3}, max {:.3}), {:.1} M robot-substeps/s best, final RMSE {:.2}\n",
        resolved.source,
        s.robots,
        s.t_end,
        timings.len(),
        median,
        walls[0],
        walls[walls.len() - 1],
        best / 1e6,
        timings[0].rmse_final,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenario::{Overrides, resolve};

    #[test]
    fn the_floor_steps_every_robot_every_tick_with_the_same_bits_on_any_number_of_threads() {
        let overrides = Overrides { robots: Some(300), set: vec!["t_end=5".to_string()], ..Overrides::default() };
        let r = resolve(None, &overrides).expect("valid scenario");
        let one = floor(&r, 1, 1).expect("floor on one thread");
        let three = floor(&r, 1, 3).expect("floor on three threads");
        assert_eq!(one[0].robot_substeps, 300 * 50 * 5);
        assert_eq!(one[0].robot_substeps, three[0].robot_substeps);
        assert_eq!(one[0].rmse_final.to_bits(), three[0].rmse_final.to_bits());
        // The controllers act: with control off the swarm ends elsewhere.
        let passive = Overrides { set: vec!["t_end=5".to_string(), "controller.policy=passive".to_string()], ..overrides };
        let passive = floor(&resolve(None, &passive).expect("valid scenario"), 1, 1).expect("passive floor");
        assert_ne!(one[0].rmse_final.to_bits(), passive[0].rmse_final.to_bits());
    }
}
