//! `harness replay`: a recorded robot's inputs fed back into a controller, and the first tick
//! whose command or bid differs from what the robot did in the run.
//!
//! From `run.mcap` (`crate::record`) each replayed robot gets, tick by tick, what it got in
//! the run: its sample (or the world's idle answer), the world's `Go` where it went on past
//! the barrier, and at a `FetchSet` the bid set the recording says was delivered (none where
//! none was). Its side is this build's, with the run's scenario and any `--set` changes, and
//! traces what it decides (`RobotSide::tracing`); its bids and command, with what the message
//! faults made of them, are compared with the recorded ones bit for bit. A robot restarted by
//! a fault gets a new side at its first sample after the fault, as its new process did. The
//! recording is read once, tick by tick, so every robot of a run replays in one pass
//! (`--check`).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use agent::Controller;
use anyhow::{Context, bail};
use cellbus::protocol::{Action, Event, ToRobot, ToWorld};
use cellbus::trace::Trace;
use cellbus::{Bid, CellId, RobotId, RobotSide, Sample};
use serde::Deserialize;

/// The exit code of a replay that found a difference (README, "Exit codes").
pub const DIFFERS: u8 = 3;

#[derive(Debug, Deserialize)]
struct SampleIn {
    t: f64,
    x: f64,
    y: f64,
    flow_x: f64,
    flow_y: f64,
    idle: bool,
}

#[derive(Debug, Deserialize)]
struct SetBidIn {
    robot: u32,
    distance: f64,
}

#[derive(Debug, Deserialize)]
struct BidSetIn {
    cell: u32,
    round: u64,
    delivered: bool,
    bids: Vec<SetBidIn>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
struct BidIn {
    robot: u32,
    cell: u32,
    round: u64,
    bid_tick: u64,
    distance: f64,
    fate: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
struct CommandIn {
    robot: u32,
    mode: String,
    ux: f64,
    uy: f64,
    fate: String,
    from: String,
}

/// What one robot got and did at one tick, as recorded.
#[derive(Debug, Default)]
struct Tick {
    sample: Option<SampleIn>,
    sets: Vec<BidSetIn>,
    bids: Vec<BidIn>,
    command: Option<CommandIn>,
}

/// A bid or a command as compared: what the run did, or the replay.
#[derive(Debug, Clone, PartialEq)]
enum Out {
    Bid { bid_tick: u64, cell: u32, round: u64, distance: f64, fate: String },
    Command { mode: String, u: [f64; 2], fate: String },
}

impl std::fmt::Display for Out {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Out::Bid { bid_tick, cell, round, distance, fate } => {
                write!(f, "bid for cell {cell} round {round} (made at tick {bid_tick}) at distance {distance:?}, {fate}")
            }
            Out::Command { mode, u, fate } => write!(f, "command {mode} u = ({:?}, {:?}), {fate}", u[0], u[1]),
        }
    }
}

/// Where a replayed robot first did otherwise than in the run.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub robot: u32,
    pub tick: u64,
    /// What the run did and what the replay did, in words.
    pub recorded: String,
    pub replayed: String,
}

/// What a replay found.
#[derive(Debug, Clone, Default)]
pub struct Replayed {
    /// Robots replayed (those with a record of their own among those asked for).
    pub robots: usize,
    /// Ticks replayed, summed over the robots.
    pub robot_ticks: u64,
    /// The first difference of each robot that differs, by robot.
    pub differences: Vec<Difference>,
    /// Robots asked for that keep no record of their own (a program of a user's).
    pub unrecorded: Vec<u32>,
}

struct Replaying {
    side: RobotSide<Controller>,
    /// Restart faults' ticks still ahead: a new side at the first sample at or after each.
    restarts: Vec<u64>,
    done: bool,
}

fn outs_recorded(t: &Tick) -> Vec<Out> {
    let mut outs: Vec<Out> = t
        .bids
        .iter()
        .map(|b| Out::Bid { bid_tick: b.bid_tick, cell: b.cell, round: b.round, distance: b.distance, fate: b.fate.clone() })
        .collect();
    outs.extend(t.command.iter().filter(|c| c.from == "robot").map(|c| Out::Command {
        mode: c.mode.clone(),
        u: [c.ux, c.uy],
        fate: c.fate.clone(),
    }));
    outs
}

fn outs_replayed(traces: impl Iterator<Item = Trace>) -> Vec<Out> {
    let mut bids = Vec::new();
    let mut command = Vec::new();
    for t in traces {
        match t {
            Trace::Bid { bid, fate, .. } => bids.push(Out::Bid {
                bid_tick: bid.tick,
                cell: bid.cell.0,
                round: bid.round,
                distance: bid.distance,
                fate: fate.name().to_string(),
            }),
            Trace::Command { command: c, fate } => {
                command.push(Out::Command { mode: c.mode.name().to_string(), u: c.u, fate: fate.name().to_string() })
            }
            _ => {}
        }
    }
    bids.extend(command);
    bids
}

fn describe(outs: &[Out]) -> String {
    if outs.is_empty() { "nothing".to_string() } else { outs.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ") }
}

/// What a robot's side does next in a tick, as the recording says.
enum Next {
    /// The world's `Go`: the robot went past the barrier in the run.
    Go,
    /// The set it asked for: the index of the delivered one, or None (none was).
    Set(Option<usize>),
}

/// Step `side` through robot `robot`'s recorded tick `tick`: the sample (or idle), the sets
/// it asks for, `Go` if the robot went past the barrier in the run; what it decided.
fn step(side: &mut RobotSide<Controller>, robot: u32, tick: u64, t: &Tick) -> Result<Vec<Out>, String> {
    let Some(s) = &t.sample else { return Ok(Vec::new()) };
    let first = match s.idle {
        true => ToRobot::Idle { tick },
        false => ToRobot::Sample(Sample { robot: RobotId(robot), tick, t: s.t, pos: [s.x, s.y], flow: [s.flow_x, s.flow_y] }),
    };
    // A robot that missed the barrier in the run decided nothing at this tick.
    let went_on = t.command.as_ref().is_some_and(|c| c.from == "robot") || !t.bids.is_empty();
    let sets: Vec<(CellId, u64, Vec<Bid>)> = t
        .sets
        .iter()
        .filter(|s| s.delivered)
        .map(|set| {
            let bids = set
                .bids
                .iter()
                .map(|b| Bid { robot: RobotId(b.robot), cell: CellId(set.cell), tick: 0, round: set.round, distance: b.distance })
                .collect();
            (CellId(set.cell), set.round, bids)
        })
        .collect();
    let mut event = Event::World(first);
    loop {
        let actions = side.handle(event).map_err(|e| e.to_string())?;
        let mut next = None;
        for a in actions {
            match *a {
                Action::FetchSet { cell, round } => next = Some(Next::Set(sets.iter().position(|(c, r, _)| *c == cell && *r == round))),
                Action::Send(ToWorld::Ready { .. }) if went_on => next = Some(Next::Go),
                _ => {}
            }
        }
        event = match next {
            Some(Next::Go) => Event::World(ToRobot::Go { tick }),
            Some(Next::Set(found)) => Event::Set(found.map(|i| &sets[i].2[..])),
            None => break,
        };
    }
    Ok(outs_replayed(side.drain_trace()))
}

/// The robots being replayed, fed one recorded tick at a time.
struct Replay<'a> {
    makers: crate::inproc::Robots<'a>,
    restarts: HashMap<u32, Vec<u64>>,
    sides: BTreeMap<u32, Replaying>,
    found: Replayed,
    first_only: bool,
}

impl Replay<'_> {
    /// Replay tick `tick` of every robot in `ticks`; true once a difference ends the replay.
    fn tick(&mut self, tick: u64, ticks: &mut BTreeMap<u32, Tick>) -> anyhow::Result<bool> {
        for (robot, t) in std::mem::take(ticks) {
            if t.sample.is_none() {
                continue;
            }
            let entry = match self.sides.entry(robot) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(v) => v.insert(Replaying {
                    side: self.makers.side(RobotId(robot))?.tracing(),
                    restarts: self.restarts.get(&robot).cloned().unwrap_or_default(),
                    done: false,
                }),
            };
            if entry.done {
                continue;
            }
            if let Some(pos) = entry.restarts.iter().position(|&at| at <= tick) {
                entry.restarts.remove(pos);
                entry.side = self.makers.side(RobotId(robot))?.tracing();
            }
            self.found.robot_ticks += 1;
            let want = outs_recorded(&t);
            let differs = match step(&mut entry.side, robot, tick, &t) {
                Ok(got) => (got != want).then(|| describe(&got)),
                Err(e) => Some(format!("a protocol error: {e}")),
            };
            if let Some(replayed) = differs {
                entry.done = true;
                self.found.differences.push(Difference { robot, tick, recorded: describe(&want), replayed });
                if self.first_only {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }
}

/// Replay `robots` (None: every robot with a record of its own) of the run in `run_dir`
/// with the run's scenario changed by `set` (`KEY=VALUE`, as `harness run --set`). With
/// `first_only`, stop at the first difference.
pub fn replay(run_dir: &Path, robots: Option<&[u32]>, set: &[String], first_only: bool) -> anyhow::Result<Replayed> {
    let mcap_path = run_dir.join("run.mcap");
    if !mcap_path.is_file() {
        bail!(
            "`{}` has no run.mcap: replay needs a recorded run (`harness run --record`){}",
            run_dir.display(),
            if run_dir.join("record/world.rec").is_file() { "; its raw recording is in record/ but was not merged" } else { "" }
        );
    }
    let scenario_path = run_dir.join("scenario.toml");
    let text = std::fs::read_to_string(&scenario_path).with_context(|| format!("cannot read `{}`", scenario_path.display()))?;
    let overrides = scenario::Overrides { set: set.to_vec(), ..Default::default() };
    let scenario = scenario::parse(&scenario_path.display().to_string(), &text, &overrides)?;
    scenario::validate(&scenario_path.display().to_string(), &scenario)?;
    let summary_path = run_dir.join("summary.json");
    let summary: scenario::record::Summary =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).with_context(|| format!("cannot read `{}`", summary_path.display()))?)
            .with_context(|| format!("cannot read `{}`", summary_path.display()))?;
    let setup = scenario.setup()?;
    let makers = crate::inproc::Robots::new(&scenario, &setup.map, &setup.desired, &setup.world)?;
    if let Some(r) = robots.and_then(|r| r.iter().find(|&&r| r >= scenario.robots)) {
        bail!("--robot {r}: the run has robots 0..{} only", scenario.robots);
    }
    let mut restarts: HashMap<u32, Vec<u64>> = HashMap::new();
    for f in summary.faults.iter().filter(|f| f.injected && f.kind == scenario::fault::FaultKind::Restart) {
        for &r in &f.robots {
            restarts.entry(r).or_default().push(f.tick);
        }
    }
    let bytes = std::fs::read(&mcap_path).with_context(|| format!("cannot read `{}`", mcap_path.display()))?;
    let stream = mcap::MessageStream::new(&bytes).with_context(|| format!("`{}` is no MCAP file", mcap_path.display()))?;

    let wanted = |r: u32| robots.is_none_or(|rs| rs.contains(&r));
    let mut replay = Replay { makers, restarts, sides: BTreeMap::new(), found: Replayed::default(), first_only };
    let mut from_world = std::collections::BTreeSet::new();
    let mut current: Option<u64> = None;
    let mut ticks: BTreeMap<u32, Tick> = BTreeMap::new();
    let read_err = |topic: &str| format!("`{}`: a message on {topic} is not what this build writes", mcap_path.display());
    let dt_ns = scenario.physics.control_dt() * 1e9;
    let mut ended = false;
    for message in stream {
        let message = message.with_context(|| format!("cannot read `{}`", mcap_path.display()))?;
        let topic = message.channel.topic.as_str();
        if !matches!(topic, "/robots/samples" | "/robots/bid_sets" | "/robots/bids" | "/robots/commands") {
            continue;
        }
        // Every message of a tick has the tick's log time, and ticks come in order.
        let tick = (message.log_time as f64 / dt_ns).round() as u64;
        if let Some(c) = current.filter(|&c| c != tick)
            && replay.tick(c, &mut ticks)?
        {
            ended = true;
            break;
        }
        current = Some(tick);
        let value: serde_json::Value = serde_json::from_slice(&message.data).with_context(|| read_err(topic))?;
        let Some(robot) = value["robot"].as_u64().map(|r| r as u32).filter(|&r| wanted(r)) else { continue };
        let t = ticks.entry(robot).or_default();
        match topic {
            "/robots/samples" => t.sample = Some(serde_json::from_value(value).with_context(|| read_err(topic))?),
            "/robots/bid_sets" => t.sets.push(serde_json::from_value(value).with_context(|| read_err(topic))?),
            "/robots/bids" => t.bids.push(serde_json::from_value(value).with_context(|| read_err(topic))?),
            _ => {
                let c: CommandIn = serde_json::from_value(value).with_context(|| read_err(topic))?;
                if c.from == "world" {
                    from_world.insert(robot);
                }
                t.command = Some(c);
            }
        }
    }
    if let (Some(tick), false) = (current, ended) {
        replay.tick(tick, &mut ticks)?;
    }
    let mut found = replay.found;
    found.robots = replay.sides.len();
    let asked: Vec<u32> = match robots {
        Some(r) => r.to_vec(),
        None => from_world.into_iter().collect(),
    };
    found.unrecorded = asked.into_iter().filter(|r| !replay.sides.contains_key(r)).collect();
    Ok(found)
}
