//! The protocol's conformance suite, for every transport: one world script over
//! `WorldTransport` and robots with a probe controller, checking what every transport must
//! honour. The in-memory transport runs it in `local`'s tests and iceoryx2 in `ipc::robot`'s;
//! a new transport (a cross-host gateway, a robot in another language) proves itself by
//! passing it too.
//!
//! The script: `ROBOTS` robots in two cells (even ids in cell 0, odd in cell 1), an auction
//! every `TICKS_PER_AUCTION` ticks, `TICKS` ticks. It checks:
//! - every robot says hello with this build's `PROTOCOL_VERSION`;
//! - the barrier: on an auction tick every robot is `Ready` before any `Go`, and nobody
//!   commands before its `Go`;
//! - the bid set: at the tick after an auction every robot of a cell decides with the same
//!   set, that round's bids of its cell, one per robot, sorted by id, its own included, also
//!   when bids are sent twice (`duplicate-bids`) or an old one again (`reorder-bids`);
//! - a stale command (`drop-commands` marks it with a past tick, as a robot that fell behind
//!   sends one): not taken, a miss for that tick, and the robot is back in step at the next;
//! - `Stop`: every robot ends.
//!
//! Auction ticks go through `answer_all` and `collect`, the ticks between them through
//! `answer_collect` and, from `STALE_TICK` on, `answer_collect_then` with work per robot in
//! the transport's lanes (one pass for a transport whose robots answer at once), so a
//! transport passes with all three.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cellmap::{CellId, CellMap, Rect};

use crate::fault::{MessageFault, MessageFaultKind, MessageFaults};
use crate::ids::RobotId;
use crate::msg::{Bid, Command, Mode, Sample};
use crate::schedule::Schedule;
use crate::tick::{Decide, Decision, PROTOCOL_VERSION, RobotSide, ToRobot, ToWorld, WorldTransport};

pub const ROBOTS: u32 = 6;
pub const TICKS: u64 = 7;
pub const TICKS_PER_AUCTION: u64 = 2;
/// The robot whose command at `STALE_TICK` is spoiled.
pub const STALE_ROBOT: u32 = 2;
pub const STALE_TICK: u64 = 3;

/// What the probe controllers saw: (robot, tick, the bid set handed to it).
pub type Log = Arc<Mutex<Vec<(u32, u64, Vec<Bid>)>>>;

/// A controller that bids its own id as its distance on auction ticks and logs every set.
#[derive(Debug)]
pub struct Probe {
    robot: RobotId,
    schedule: Schedule,
    log: Log,
}

impl Decide for Probe {
    fn decide(&mut self, sample: &Sample, bids: &[Bid]) -> Decision {
        if let Ok(mut log) = self.log.lock() {
            log.push((self.robot.0, sample.tick, bids.to_vec()));
        }
        let cell = CellId(self.robot.0 % 2);
        let bid = self.schedule.is_auction(sample.tick).then(|| Bid {
            robot: self.robot,
            cell,
            tick: sample.tick,
            round: self.schedule.round(sample.tick),
            distance: f64::from(self.robot.0),
        });
        Decision { command: Command { robot: self.robot, tick: sample.tick, mode: Mode::StayPassive, u: [0.0; 2] }, bid }
    }
}

/// The two cells, side by side.
pub fn map() -> Arc<CellMap> {
    Arc::new(CellMap::grid(2, 1, Rect { x0: 0.0, y0: 0.0, x1: 40.0, y1: 20.0 }).expect("a 2 x 1 grid"))
}

pub fn schedule() -> Schedule {
    Schedule::of(TICKS_PER_AUCTION, TICKS_PER_AUCTION)
}

/// The faults the script expects: robot 0 sends its bid twice at tick 2, robot 1 its previous
/// bid again after its own at tick 4, robot `STALE_ROBOT`'s command at `STALE_TICK` is stale.
pub fn faults() -> Arc<MessageFaults> {
    let fault = |kind, index, robot, tick| MessageFault {
        kind,
        index,
        from: tick,
        until: tick + 1,
        robots: vec![robot],
        cell: None,
        p: 1.0,
        delay: 0,
    };
    Arc::new(MessageFaults {
        seed: 1,
        faults: vec![
            fault(MessageFaultKind::DuplicateBids, 0, 0, 2),
            fault(MessageFaultKind::ReorderBids, 1, 1, 4),
            fault(MessageFaultKind::DropCommands, 2, STALE_ROBOT, STALE_TICK),
        ],
    })
}

/// Robot `robot`'s side with a probe logging into `log`.
pub fn side(robot: u32, log: &Log) -> RobotSide<Probe> {
    let probe = Probe { robot: RobotId(robot), schedule: schedule(), log: Arc::clone(log) };
    RobotSide::new(RobotId(robot), probe, map(), Some(schedule()), faults())
}

/// Where robot `robot` is: in cell `robot % 2`.
fn sample(robot: RobotId, tick: u64) -> Sample {
    let x = if robot.0.is_multiple_of(2) { 5.0 } else { 25.0 };
    Sample { robot, tick, t: tick as f64 * 0.1, pos: [x, 10.0], flow: [0.0, 1.0] }
}

/// A lane's robots, and what its robots' turns told it: (robot, whether a command was taken).
type ToldLane = (std::ops::Range<usize>, Vec<(usize, bool)>);

/// Play the world's script over `world`, whose robots are `side`s logging into `log`;
/// `deadline` bounds every wait (a watchdog: every robot should answer at once). Returns what
/// went wrong, if anything. The caller then checks that every robot ended.
pub fn play<W: WorldTransport>(world: &mut W, log: &Log, deadline: Duration) -> Result<(), String> {
    let n = ROBOTS as usize;
    let stop = AtomicBool::new(false);
    let mut waiting = vec![true; n];
    let mut hellos = vec![None; n];
    let hello = |_: RobotId, m: Option<&ToWorld>| match m {
        Some(ToWorld::Hello { robot, version }) => Some((robot.0, *version)),
        _ => None,
    };
    let fail = |e: crate::tick::TransportError| e.to_string();
    let missing = world.collect(&mut waiting, n, Instant::now() + deadline, &stop, &mut || {}, &mut hellos, hello).map_err(fail)?;
    let versions: Vec<(u32, u32)> = hellos.into_iter().flatten().collect();
    if missing > 0 || versions != (0..ROBOTS).map(|r| (r, PROTOCOL_VERSION)).collect::<Vec<_>>() {
        return Err(format!("hellos: {missing} missing, got {versions:?}"));
    }
    let schedule = schedule();
    for tick in 0..TICKS {
        let answer = |robot, _: Option<&ToWorld>| Some(ToRobot::Sample(sample(robot, tick)));
        let mut commands = vec![None; n];
        let take = |robot: RobotId, m: Option<&ToWorld>| match m {
            Some(ToWorld::Command(c)) if c.tick == tick && c.robot == robot => Some(()),
            _ => None,
        };
        let missing = if schedule.is_auction(tick) {
            let answered = world.answer_all(&mut waiting, answer).map_err(fail)?;
            if answered != n {
                return Err(format!("tick {tick}: {answered} robots answered, not {n}"));
            }
            // Ok(()) a ready robot, Err(()) one that sent something else before Go.
            let mut seen = vec![None; n];
            let ready = |_: RobotId, m: Option<&ToWorld>| match m {
                Some(ToWorld::Ready { tick: t, .. }) => (*t == tick).then_some(Ok(())),
                _ => Some(Err(())),
            };
            let missing = world.collect(&mut waiting, n, Instant::now() + deadline, &stop, &mut || {}, &mut seen, ready).map_err(fail)?;
            let early: Vec<usize> = seen.iter().enumerate().filter(|(_, s)| **s == Some(Err(()))).map(|(r, _)| r).collect();
            if missing > 0 || !early.is_empty() {
                return Err(format!("tick {tick}: {missing} robots not ready, {early:?} sent something else before Go"));
            }
            let go = world.answer_all(&mut waiting, |_, _: Option<&ToWorld>| Some(ToRobot::Go { tick })).map_err(fail)?;
            if go != n {
                return Err(format!("tick {tick}: {go} robots got Go, not {n}"));
            }
            world.collect(&mut waiting, n, Instant::now() + deadline, &stop, &mut || {}, &mut commands, take).map_err(fail)?
        } else if tick < STALE_TICK {
            // Between auctions, the answers and the replies in one call (one pass for a
            // transport whose robots answer at once).
            let (answered, missing) = world
                .answer_collect(&mut waiting, answer, Instant::now() + deadline, &stop, &mut || {}, &mut commands, take)
                .map_err(fail)?;
            if answered != n {
                return Err(format!("tick {tick}: {answered} robots answered, not {n}"));
            }
            missing
        } else {
            // From the stale tick on, with the caller's work for each robot in its lane:
            // answered from the robot's own lane, then told, in robot order, what was taken.
            let len = world.lane_len(n).unwrap_or(n).max(1);
            let mut lanes: Vec<ToldLane> = (0..n.div_ceil(len)).map(|c| (c * len..((c + 1) * len).min(n), Vec::new())).collect();
            let in_lane = |lane: &ToldLane, robot: RobotId, m: Option<&ToWorld>| {
                if lane.0.contains(&robot.index()) { answer(robot, m) } else { None }
            };
            let then = |lane: &mut ToldLane, robot: RobotId, taken: Option<&()>| {
                lane.1.push((robot.index(), taken.is_some()));
            };
            let (answered, missing) = world
                .answer_collect_then(
                    &mut waiting,
                    &mut lanes,
                    in_lane,
                    Instant::now() + deadline,
                    &stop,
                    &mut || {},
                    &mut commands,
                    take,
                    then,
                )
                .map_err(fail)?;
            if answered != n {
                return Err(format!("tick {tick}: {answered} robots answered from their lanes, not {n}"));
            }
            for (range, told) in &lanes {
                let expected: Vec<(usize, bool)> = range.clone().map(|r| (r, commands[r].is_some())).collect();
                if *told != expected {
                    return Err(format!("tick {tick}: the lane of robots {range:?} was told {told:?}, not {expected:?}"));
                }
            }
            missing
        };
        let taken: Vec<u32> = (0..ROBOTS).filter(|&r| commands[r as usize].is_some()).collect();
        let expected_missing = usize::from(tick == STALE_TICK);
        if missing != expected_missing || taken.contains(&STALE_ROBOT) == (tick == STALE_TICK) {
            return Err(format!("tick {tick}: {missing} commands missing (expected {expected_missing}), taken {taken:?}"));
        }
        world.end_tick();
    }
    // The sets: at the tick after each auction, every robot holds its cell's round.
    let log = log.lock().map_err(|_| "the log is poisoned".to_string())?;
    for tick in (1..TICKS).filter(|t| schedule.is_auction(t - 1)) {
        for robot in 0..ROBOTS {
            let Some((_, _, set)) = log.iter().find(|(r, t, _)| *r == robot && *t == tick) else {
                return Err(format!("robot {robot} did not decide at tick {tick}"));
            };
            let ids: Vec<u32> = set.iter().map(|b| b.robot.0).collect();
            let mates: Vec<u32> = (0..ROBOTS).filter(|r| r % 2 == robot % 2).collect();
            let round = schedule.round(tick - 1);
            if ids != mates || set.iter().any(|b| b.round != round || b.cell != CellId(robot % 2)) {
                return Err(format!("robot {robot} at tick {tick} decided with {set:?}, not round {round} of cell {}", robot % 2));
            }
        }
    }
    let mut all = vec![false; n];
    world.answer_all(&mut all, |_, _: Option<&ToWorld>| Some(ToRobot::Stop)).map_err(fail)?;
    Ok(())
}
