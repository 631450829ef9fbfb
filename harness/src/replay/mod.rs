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
//! (`--check`). `program` replays one robot in a program of the user's over iceoryx2.

mod program;

pub use program::replay_program;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use agent::Controller;
use anyhow::{Context, bail};
use cellbus::protocol::{Action, Event, ToRobot, ToWorld};
use cellbus::relay::RoundSet;
use cellbus::trace::Trace;
use cellbus::{Bid, CellId, RobotId, RobotSide, Sample};
use serde::Deserialize;

/// The exit code of a replay that found a difference (README, "Exit codes").
pub const DIFFERS: u8 = 3;

#[derive(Debug, Deserialize)]
struct SampleIn {
    #[serde(deserialize_with = "number")]
    t: f64,
    #[serde(deserialize_with = "number")]
    x: f64,
    #[serde(deserialize_with = "number")]
    y: f64,
    #[serde(deserialize_with = "number")]
    flow_x: f64,
    #[serde(deserialize_with = "number")]
    flow_y: f64,
    idle: bool,
}

#[derive(Debug, Deserialize)]
struct SetBidIn {
    robot: u32,
    #[serde(deserialize_with = "number")]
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
    #[serde(deserialize_with = "number")]
    distance: f64,
    fate: String,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
struct CommandIn {
    robot: u32,
    mode: String,
    #[serde(deserialize_with = "number")]
    ux: f64,
    #[serde(deserialize_with = "number")]
    uy: f64,
    fate: String,
    from: String,
}

/// A recorded number: JSON has no NaN or infinity, which `run.mcap` writes as `null`; read
/// back as NaN.
fn number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Two recorded numbers are the same: the same bits, or both not finite (what the recording
/// keeps of them).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (!a.is_finite() && !b.is_finite())
}

/// What one robot got and did at one tick, as recorded.
#[derive(Debug, Default)]
struct Tick {
    sample: Option<SampleIn>,
    sets: Vec<BidSetIn>,
    bids: Vec<BidIn>,
    command: Option<CommandIn>,
}

impl Tick {
    /// What the world said first at `tick` to robot `robot`: its sample, or idle (None: the
    /// robot had no sample recorded then).
    fn first(&self, robot: u32, tick: u64) -> Option<ToRobot> {
        let s = self.sample.as_ref()?;
        Some(match s.idle {
            true => ToRobot::Idle { tick },
            false => ToRobot::Sample(Sample { robot: RobotId(robot), tick, t: s.t, pos: [s.x, s.y], flow: [s.flow_x, s.flow_y] }),
        })
    }

    /// Whether the robot went past the barrier in the run: it decided at this tick (one that
    /// missed it decided nothing).
    fn went_on(&self) -> bool {
        self.command.as_ref().is_some_and(|c| c.from == "robot") || !self.bids.is_empty()
    }

    /// The sets delivered to the robot at this tick.
    fn delivered(&self) -> Vec<RoundSet> {
        self.sets
            .iter()
            .filter(|s| s.delivered)
            .map(|set| RoundSet {
                cell: CellId(set.cell),
                round: set.round,
                bids: set
                    .bids
                    .iter()
                    .map(|b| Bid { robot: RobotId(b.robot), cell: CellId(set.cell), tick: 0, round: set.round, distance: b.distance })
                    .collect(),
            })
            .collect()
    }
}

/// A bid or a command as compared: what the run did, or the replay.
#[derive(Debug, Clone)]
enum Out {
    Bid { bid_tick: u64, cell: u32, round: u64, distance: f64, fate: String },
    Command { mode: String, u: [f64; 2], fate: String },
}

impl PartialEq for Out {
    fn eq(&self, other: &Out) -> bool {
        match (self, other) {
            (
                Out::Bid { bid_tick: a, cell: b, round: c, distance: d, fate: e },
                Out::Bid { bid_tick: a2, cell: b2, round: c2, distance: d2, fate: e2 },
            ) => a == a2 && b == b2 && c == c2 && same(*d, *d2) && e == e2,
            (Out::Command { mode, u, fate }, Out::Command { mode: m2, u: u2, fate: f2 }) => {
                mode == m2 && same(u[0], u2[0]) && same(u[1], u2[1]) && fate == f2
            }
            _ => false,
        }
    }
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
    let Some(first) = t.first(robot, tick) else { return Ok(Vec::new()) };
    let went_on = t.went_on();
    let sets = t.delivered();
    let mut event = Event::World(first);
    loop {
        let actions = side.handle(event).map_err(|e| e.to_string())?;
        let mut next = None;
        for a in actions {
            match *a {
                Action::FetchSet { cell, round } => next = Some(Next::Set(sets.iter().position(|s| s.cell == cell && s.round == round))),
                Action::Send(ToWorld::Ready { .. }) if went_on => next = Some(Next::Go),
                _ => {}
            }
        }
        event = match next {
            Some(Next::Go) => Event::World(ToRobot::Go { tick }),
            Some(Next::Set(found)) => Event::Set(found.map(|i| &sets[i].bids[..])),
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
            // Every restart since its last sample: one new side.
            if entry.restarts.iter().any(|&at| at <= tick) {
                entry.restarts.retain(|&at| at > tick);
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

/// A recorded run, read for replay: its scenario (with the replay's changes), its summary
/// and its `run.mcap`.
pub struct Recorded {
    pub dir: std::path::PathBuf,
    pub scenario: scenario::Scenario,
    /// The run's control period, in ns (a `--set` may change the scenario's, not the
    /// recording's ticks).
    dt_ns: f64,
    pub summary: scenario::record::Summary,
    bytes: Vec<u8>,
}

impl std::fmt::Debug for Recorded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorded").field("dir", &self.dir).field("bytes", &self.bytes.len()).finish_non_exhaustive()
    }
}

impl Recorded {
    /// Read the run in `run_dir`, its scenario changed by `set` (`KEY=VALUE`, as `harness
    /// run --set`).
    pub fn read(run_dir: &Path, set: &[String]) -> anyhow::Result<Recorded> {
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
        let name = scenario_path.display().to_string();
        let dt_ns = scenario::parse(&name, &text, &scenario::Overrides::default())?.physics.control_dt() * 1e9;
        let scenario = scenario::parse(&name, &text, &overrides)?;
        scenario::validate(&scenario_path.display().to_string(), &scenario)?;
        let summary_path = run_dir.join("summary.json");
        let summary = serde_json::from_str(
            &std::fs::read_to_string(&summary_path).with_context(|| format!("cannot read `{}`", summary_path.display()))?,
        )
        .with_context(|| format!("cannot read `{}`", summary_path.display()))?;
        let bytes = std::fs::read(&mcap_path).with_context(|| format!("cannot read `{}`", mcap_path.display()))?;
        Ok(Recorded { dir: run_dir.to_path_buf(), scenario, dt_ns, summary, bytes })
    }

    /// The ticks at which each robot was restarted by a fault.
    fn restarts(&self) -> HashMap<u32, Vec<u64>> {
        let mut restarts: HashMap<u32, Vec<u64>> = HashMap::new();
        for f in self.summary.faults.iter().filter(|f| f.injected && f.kind == scenario::fault::FaultKind::Restart) {
            for &r in &f.robots {
                restarts.entry(r).or_default().push(f.tick);
            }
        }
        restarts
    }

    /// Hand `each` every tick's records of the robots `wanted` accepts, tick by tick, until it
    /// says stop (true). The robots whose commands the world alone recorded (no record of
    /// their own).
    fn ticks(
        &self,
        wanted: impl Fn(u32) -> bool,
        mut each: impl FnMut(u64, &mut BTreeMap<u32, Tick>) -> anyhow::Result<bool>,
    ) -> anyhow::Result<std::collections::BTreeSet<u32>> {
        let path = self.dir.join("run.mcap");
        let stream = mcap::MessageStream::new(&self.bytes).with_context(|| format!("`{}` is no MCAP file", path.display()))?;
        let read_err = |topic: &str| format!("`{}`: a message on {topic} is not what this build writes", path.display());
        let dt_ns = self.dt_ns;
        let mut from_world = std::collections::BTreeSet::new();
        let mut current: Option<u64> = None;
        let mut ticks: BTreeMap<u32, Tick> = BTreeMap::new();
        for message in stream {
            let message = message.with_context(|| format!("cannot read `{}`", path.display()))?;
            let topic = message.channel.topic.as_str();
            if !matches!(topic, "/robots/samples" | "/robots/bid_sets" | "/robots/bids" | "/robots/commands") {
                continue;
            }
            // Every message of a tick has the tick's log time, and ticks come in order.
            let tick = (message.log_time as f64 / dt_ns).round() as u64;
            if let Some(c) = current.filter(|&c| c != tick)
                && each(c, &mut ticks)?
            {
                return Ok(from_world);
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
        if let Some(tick) = current {
            each(tick, &mut ticks)?;
        }
        Ok(from_world)
    }
}

/// Replay `robots` (None: every robot with a record of its own) of `run` in this build's
/// controller. With `first_only`, stop at the first difference.
pub fn replay(run: &Recorded, robots: Option<&[u32]>, first_only: bool) -> anyhow::Result<Replayed> {
    let scenario = &run.scenario;
    if let Some(r) = robots.and_then(|r| r.iter().find(|&&r| r >= scenario.robots)) {
        bail!("--robot {r}: the run has robots 0..{} only", scenario.robots);
    }
    let setup = scenario.setup()?;
    let makers = crate::inproc::Robots::new(scenario, &setup.map, &setup.desired, &setup.world)?;
    let mut replay = Replay { makers, restarts: run.restarts(), sides: BTreeMap::new(), found: Replayed::default(), first_only };
    let from_world = run.ticks(|r| robots.is_none_or(|rs| rs.contains(&r)), |tick, ticks| replay.tick(tick, ticks))?;
    let mut found = replay.found;
    found.robots = replay.sides.len();
    let asked: Vec<u32> = match robots {
        Some(r) => r.to_vec(),
        None => from_world.into_iter().collect(),
    };
    found.unrecorded = asked.into_iter().filter(|r| !replay.sides.contains_key(r)).collect();
    Ok(found)
}
