//! `run.mcap`: a run's recording (`harness run --record`) as one MCAP file that Foxglove and
//! Lichtblick open, with JSON messages and JSON schemas (`schema`).
//!
//! While the run goes, its processes write `record/*.rec` in the run directory
//! (`cellbus::trace`): the world `world.rec` (the commands it took each tick, its state every
//! record period), each robot what it took and sent (`robot-<id>-<pid>.rec` in a process run,
//! `robots.rec` for all of them in-process). After the run `write_mcap` merges them tick by
//! tick into `run.mcap` and the raw files go. A robot that keeps no record (a program of a
//! user's, the Python agent) has its commands from the world's side only.
//!
//! Topics (every message's log time is its tick's simulated time, tick x control period, in
//! ns; its publish time the sender's CLOCK_MONOTONIC stamp where there is one):
//! `/robots/samples`, `/robots/commands`, `/robots/bids`, `/robots/bid_sets`, `/world/state`,
//! `/scene/swarm` and `/scene/cells` (`foxglove.SceneUpdate`), `/faults` (`foxglove.Log`).

pub mod schema;

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use cellbus::Mode;
use cellbus::trace::{Reader, Record, RobotEntry, Trace, TraceError, WorldEntry, WorldState};
use mcap::records::MessageHeader;
use serde::Serialize;

use schema::{Rgba, Time};

/// What `write_mcap` wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub path: PathBuf,
    pub bytes: u64,
    /// Messages per topic.
    pub messages: BTreeMap<&'static str, u64>,
    /// Robot-ticks recorded (samples, and ticks the world answered a quarantined robot idle).
    pub robot_ticks: u64,
    /// Robots with a record of their own, of all.
    pub recorded_robots: usize,
    pub robots: u32,
    /// Recording files that ended inside a record (a process killed mid-write).
    pub cut: Vec<PathBuf>,
}

/// Why `run.mcap` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("`{}` holds no recording (no `record/world.rec`): run with --record", .0.display())]
    Missing(PathBuf),
    #[error("cannot read `{}`", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: TraceError,
    },
    #[error("cannot read the run's `{}`", path.display())]
    Run {
        path: PathBuf,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("cannot write `{}`", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
}

/// One recording file, read a record ahead.
struct Source {
    path: PathBuf,
    reader: Reader<BufReader<File>>,
    next: Option<Record>,
}

impl Source {
    fn open(path: PathBuf) -> Result<Source, RecordError> {
        let read = |source| RecordError::Read { path: path.clone(), source };
        let file = File::open(&path).map_err(|e| read(e.into()))?;
        let mut reader = Reader::new(BufReader::with_capacity(16 << 10, file)).map_err(read)?;
        let next = reader.next_record().map_err(read)?;
        Ok(Source { path, reader, next })
    }

    fn tick(&self) -> Option<u64> {
        self.next.as_ref().map(|r| match r {
            Record::Robot(e) => e.trace.tick(),
            Record::World(WorldEntry::Commands { tick, .. }) => *tick,
            Record::World(WorldEntry::State(s)) => s.tick,
            Record::World(WorldEntry::Note { tick, .. }) => *tick,
        })
    }

    /// The next record if it belongs to `tick`.
    fn take_at(&mut self, tick: u64) -> Result<Option<Record>, RecordError> {
        if self.tick() != Some(tick) {
            return Ok(None);
        }
        let next = self.reader.next_record().map_err(|source| RecordError::Read { path: self.path.clone(), source })?;
        Ok(std::mem::replace(&mut self.next, next))
    }
}

/// The colour of a robot in the scene, by the mode of its last command.
pub fn mode_colour(mode: Option<Mode>, quarantined: bool) -> Rgba {
    if quarantined {
        return [0.85, 0.0, 0.85, 1.0];
    }
    match mode {
        None => [0.6, 0.6, 0.6, 1.0],
        Some(Mode::Passive) => [0.45, 0.45, 0.45, 1.0],
        Some(Mode::StayPassive) => [0.12, 0.47, 0.71, 1.0],
        Some(Mode::StayActive) => [0.17, 0.63, 0.17, 1.0],
        Some(Mode::Leave) => [0.84, 0.15, 0.16, 1.0],
        Some(Mode::Outside) => [0.0, 0.0, 0.0, 1.0],
        Some(Mode::Transit) => [1.0, 0.5, 0.05, 1.0],
        Some(Mode::Hold) => [0.58, 0.4, 0.74, 1.0],
    }
}

fn mode_name(mode: Option<Mode>) -> &'static str {
    mode.map_or("none", Mode::name)
}

#[derive(Serialize)]
struct SampleMsg {
    tick: u64,
    robot: u32,
    t: f64,
    x: f64,
    y: f64,
    flow_x: f64,
    flow_y: f64,
    idle: bool,
    sent_ns: u64,
    received_ns: u64,
}

#[derive(Serialize)]
struct CommandMsg {
    tick: u64,
    robot: u32,
    mode: &'static str,
    ux: f64,
    uy: f64,
    fate: &'static str,
    delay_ms: u64,
    delivered: &'static str,
    from: &'static str,
    sent_ns: u64,
}

#[derive(Serialize)]
struct BidMsg {
    tick: u64,
    robot: u32,
    cell: u32,
    round: u64,
    bid_tick: u64,
    distance: f64,
    fate: &'static str,
    copies: u32,
    delay_ticks: u64,
    sent_ns: u64,
}

#[derive(Serialize)]
struct SetBid {
    robot: u32,
    distance: f64,
}

#[derive(Serialize)]
struct BidSetMsg {
    tick: u64,
    robot: u32,
    cell: u32,
    round: u64,
    delivered: bool,
    bids: Vec<SetBid>,
    received_ns: u64,
}

#[derive(Serialize)]
struct StateMsg<'a> {
    tick: u64,
    t: f64,
    rmse: f64,
    population: &'a [u32],
    desired: &'a [u32],
    outside: u32,
    quarantined: u32,
    x: Vec<f64>,
    y: Vec<f64>,
    mode: Vec<&'static str>,
}

/// The MCAP writer with the file's channels, by topic.
struct Out {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, (u16, u32)>,
    buf: Vec<u8>,
}

impl Out {
    fn fail(&self, source: mcap::McapError) -> RecordError {
        RecordError::Write { path: self.path.clone(), source }
    }

    fn put<T: Serialize>(&mut self, topic: &'static str, log_time: u64, publish_time: u64, message: &T) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message).map_err(|e| self.fail(mcap::McapError::Io(e.into())))?;
        let Some((channel_id, sequence)) = self.channels.get_mut(topic) else {
            unreachable!("every topic written has its channel: {topic}")
        };
        *sequence += 1;
        let header = MessageHeader { channel_id: *channel_id, sequence: *sequence, log_time, publish_time };
        let written = self.writer.write_to_known_channel(&header, &self.buf);
        written.map_err(|e| self.fail(e))
    }
}

/// Merge the recording in `run_dir/record/` into `run_dir/run.mcap` (written to a temporary
/// name and renamed when whole), and remove the raw files once it is written.
pub fn write_mcap(run_dir: &Path) -> Result<Written, RecordError> {
    let dir = run_dir.join("record");
    let world_path = dir.join("world.rec");
    if !world_path.is_file() {
        return Err(RecordError::Missing(run_dir.to_path_buf()));
    }
    let run_err = |path: PathBuf| move |source: Box<dyn std::error::Error + Send + Sync>| RecordError::Run { path: path.clone(), source };
    let scenario_path = run_dir.join("scenario.toml");
    let text = std::fs::read_to_string(&scenario_path).map_err(|e| run_err(scenario_path.clone())(e.into()))?;
    let scenario = scenario::parse(&scenario_path.display().to_string(), &text, &scenario::Overrides::default())
        .map_err(|e| run_err(scenario_path.clone())(e.into()))?;
    let map = scenario.cell_map().map_err(|e| run_err(scenario_path.clone())(e.into()))?;
    let summary_path = run_dir.join("summary.json");
    let summary: scenario::record::Summary = std::fs::read_to_string(&summary_path)
        .map_err(|e| run_err(summary_path.clone())(e.into()))
        .and_then(|t| serde_json::from_str(&t).map_err(|e| run_err(summary_path.clone())(e.into())))?;
    let dt_ns = scenario.physics.control_dt() * 1e9;
    let log_time = |tick: u64| (tick as f64 * dt_ns).round() as u64;

    // The robots' files, by robot id (a restarted robot's incarnations in name order).
    let mut robot_files: Vec<(u32, PathBuf)> = Vec::new();
    let read_dir = |e: std::io::Error| RecordError::Read { path: dir.clone(), source: e.into() };
    for entry in std::fs::read_dir(&dir).map_err(read_dir)? {
        let path = entry.map_err(read_dir)?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        if name == "robots.rec" {
            robot_files.push((0, path));
        } else if let Some(id) = name.strip_prefix("robot-").and_then(|r| r.split('-').next()).and_then(|r| r.parse().ok()) {
            robot_files.push((id, path));
        }
    }
    robot_files.sort();
    let in_process = robot_files.iter().any(|(_, p)| p.ends_with("robots.rec"));
    let mut world = Source::open(world_path.clone())?;
    let mut robots: Vec<Source> = robot_files.iter().map(|(_, p)| Source::open(p.clone())).collect::<Result<_, _>>()?;
    let mut recorded: BTreeSet<u32> =
        if in_process { (0..scenario.robots).collect() } else { robot_files.iter().map(|(r, _)| *r).collect() };

    let path = run_dir.join("run.mcap");
    let tmp = run_dir.join("run.mcap.tmp");
    let write_err = |source: mcap::McapError| RecordError::Write { path: path.clone(), source };
    let file = File::create(&tmp).map_err(|e| write_err(e.into()))?;
    let writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        // zstd's own threads stall single writes for tens of ms on a 2-core machine.
        .compression_threads(0)
        .library(format!("gyreswarm {}", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::with_capacity(1 << 20, file))
        .map_err(write_err)?;
    let mut out = Out { path: path.clone(), writer, channels: BTreeMap::new(), buf: Vec::with_capacity(1 << 16) };
    for (topic, name, schema) in schema::channels() {
        let bytes = serde_json::to_vec(&schema).map_err(|e| write_err(mcap::McapError::Io(e.into())))?;
        let schema_id = out.writer.add_schema(name, "jsonschema", &bytes).map_err(write_err)?;
        let channel = out.writer.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(write_err)?;
        out.channels.insert(topic, (channel, 0));
    }
    let metadata = BTreeMap::from([
        ("scenario".to_string(), summary.scenario.clone()),
        ("source".to_string(), summary.source.clone()),
        ("seed".to_string(), summary.seed.to_string()),
        ("robots".to_string(), summary.robots.to_string()),
        ("control_dt".to_string(), scenario.physics.control_dt().to_string()),
        ("mode".to_string(), if in_process { "in-process" } else { "multi-process" }.to_string()),
    ]);
    out.writer.write_metadata(&mcap::records::Metadata { name: "gyreswarm".into(), metadata }).map_err(write_err)?;
    out.writer
        .attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: "scenario.toml".into(),
            media_type: "application/toml".into(),
            data: std::borrow::Cow::Borrowed(text.as_bytes()),
        })
        .map_err(write_err)?;

    // The cells, once: their rectangles' edges.
    let mut segments = Vec::new();
    for cell in map.cells() {
        let cellmap::Shape::Rect(r) = cell.shape;
        segments.extend([
            ([r.x0, r.y0], [r.x1, r.y0]),
            ([r.x1, r.y0], [r.x1, r.y1]),
            ([r.x1, r.y1], [r.x0, r.y1]),
            ([r.x0, r.y1], [r.x0, r.y0]),
        ]);
    }
    let bounds = map.bounds();
    let span = (bounds.x1 - bounds.x0).max(bounds.y1 - bounds.y0);
    out.put("/scene/cells", 0, 0, &schema::cells(Time::of_ns(0), &segments, span / 400.0))?;

    let mut written = Written {
        path: path.clone(),
        bytes: 0,
        messages: BTreeMap::new(),
        robot_ticks: 0,
        recorded_robots: 0,
        robots: scenario.robots,
        cut: Vec::new(),
    };
    let mut entries: Vec<RobotEntry> = Vec::new();
    let mut state: Option<WorldState> = None;
    let mut orders: Option<Vec<Option<cellbus::Order>>> = None;
    let mut commanded: Vec<bool> = vec![false; scenario.robots as usize];
    while let Some(tick) = std::iter::once(&world).chain(&robots).filter_map(Source::tick).min() {
        entries.clear();
        for source in &mut robots {
            while let Some(r) = source.take_at(tick)? {
                if let Record::Robot(e) = r {
                    entries.push(e);
                }
            }
        }
        let mut notes = Vec::new();
        while let Some(r) = world.take_at(tick)? {
            match r {
                Record::World(WorldEntry::State(s)) => state = Some(s),
                Record::World(WorldEntry::Commands { orders: o, .. }) => orders = Some(o),
                Record::World(WorldEntry::Note { level, text, .. }) => notes.push((level, text)),
                Record::Robot(_) => {}
            }
        }
        // The same order in every mode: samples, sets, bids, commands; robot by robot.
        let rank = |t: &Trace| match t {
            Trace::Sample(_) | Trace::Idle { .. } => 0,
            Trace::Set { .. } => 1,
            Trace::Bid { .. } => 2,
            Trace::Command { .. } => 3,
        };
        entries.sort_by_key(|e| (rank(&e.trace), e.robot));
        let at = log_time(tick);
        if let Some(s) = state.take() {
            let quarantined = s.robots.iter().filter(|r| r.2).count() as u32;
            let msg = StateMsg {
                tick: s.tick,
                t: s.t,
                rmse: s.rmse,
                population: &s.population,
                desired: &summary.desired,
                outside: s.outside,
                quarantined,
                x: s.robots.iter().map(|r| r.0[0]).collect(),
                y: s.robots.iter().map(|r| r.0[1]).collect(),
                mode: s.robots.iter().map(|r| if r.2 { "quarantined" } else { mode_name(r.1) }).collect(),
            };
            out.put("/world/state", at, 0, &msg)?;
            let swarm = schema::swarm(Time::of_ns(at), s.robots.iter().map(|r| (r.0, mode_colour(r.1, r.2))), span / 100.0);
            out.put("/scene/swarm", at, 0, &swarm)?;
        }
        for (level, message) in notes {
            out.put("/faults", at, 0, &schema::log_message(Time::of_ns(at), level, &message))?;
        }
        commanded.fill(false);
        let orders_now = orders.take();
        for e in &entries {
            let robot = e.robot.0;
            recorded.insert(robot);
            match &e.trace {
                Trace::Sample(s) => {
                    written.robot_ticks += 1;
                    let msg = SampleMsg {
                        tick: s.tick,
                        robot,
                        t: s.t,
                        x: s.pos[0],
                        y: s.pos[1],
                        flow_x: s.flow[0],
                        flow_y: s.flow[1],
                        idle: false,
                        sent_ns: e.sent_ns,
                        received_ns: e.at_ns,
                    };
                    out.put("/robots/samples", at, e.sent_ns, &msg)?;
                }
                Trace::Idle { tick } => {
                    written.robot_ticks += 1;
                    let msg = SampleMsg {
                        tick: *tick,
                        robot,
                        t: *tick as f64 * scenario.physics.control_dt(),
                        x: 0.0,
                        y: 0.0,
                        flow_x: 0.0,
                        flow_y: 0.0,
                        idle: true,
                        sent_ns: e.sent_ns,
                        received_ns: e.at_ns,
                    };
                    out.put("/robots/samples", at, e.sent_ns, &msg)?;
                }
                Trace::Set { tick, cell, round, bids } => {
                    let msg = BidSetMsg {
                        tick: *tick,
                        robot,
                        cell: cell.0,
                        round: *round,
                        delivered: bids.is_some(),
                        bids: bids.iter().flatten().map(|b| SetBid { robot: b.robot.0, distance: b.distance }).collect(),
                        received_ns: e.at_ns,
                    };
                    out.put("/robots/bid_sets", at, e.at_ns, &msg)?;
                }
                Trace::Bid { tick, bid, fate } => {
                    let msg = BidMsg {
                        tick: *tick,
                        robot,
                        cell: bid.cell.0,
                        round: bid.round,
                        bid_tick: bid.tick,
                        distance: bid.distance,
                        fate: fate.name(),
                        copies: fate.copies(),
                        delay_ticks: match fate {
                            cellbus::trace::BidOut::Delayed(k) => *k,
                            _ => 0,
                        },
                        sent_ns: e.at_ns,
                    };
                    out.put("/robots/bids", at, e.at_ns, &msg)?;
                }
                Trace::Command { command, fate } => {
                    let took = orders_now.as_ref().and_then(|o| o.get(robot as usize)).map(Option::is_some);
                    if let Some(c) = commanded.get_mut(robot as usize) {
                        *c = true;
                    }
                    let msg = CommandMsg {
                        tick: command.tick,
                        robot,
                        mode: command.mode.name(),
                        ux: command.u[0],
                        uy: command.u[1],
                        fate: fate.name(),
                        delay_ms: match fate {
                            cellbus::trace::CommandOut::Delayed(ms) => *ms,
                            _ => 0,
                        },
                        delivered: match took {
                            Some(true) => "in-time",
                            Some(false) => "missed",
                            None => "unknown",
                        },
                        from: "robot",
                        sent_ns: e.at_ns,
                    };
                    out.put("/robots/commands", at, e.at_ns, &msg)?;
                }
            }
        }
        // Commands the world took that no robot's record has: of robots that keep none, and
        // of a robot killed before it wrote its last ticks.
        if let Some(o) = &orders_now {
            for (robot, order) in o.iter().enumerate() {
                let (Some(order), false) = (order, commanded.get(robot).copied().unwrap_or(true)) else { continue };
                let msg = CommandMsg {
                    tick,
                    robot: robot as u32,
                    mode: order.mode.name(),
                    ux: order.u[0],
                    uy: order.u[1],
                    fate: "unknown",
                    delay_ms: 0,
                    delivered: "in-time",
                    from: "world",
                    sent_ns: 0,
                };
                out.put("/robots/commands", at, 0, &msg)?;
            }
        }
    }
    written.cut = std::iter::once(&world).chain(&robots).filter(|s| s.reader.cut).map(|s| s.path.clone()).collect();
    written.recorded_robots = recorded.len();
    written.messages = out.channels.iter().map(|(topic, (_, n))| (*topic, u64::from(*n))).collect();
    out.writer.finish().map_err(write_err)?;
    drop(out);
    std::fs::rename(&tmp, &path).map_err(|e| write_err(e.into()))?;
    written.bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    // The raw files are in the MCAP now.
    for p in std::iter::once(world_path).chain(robot_files.into_iter().map(|(_, p)| p)) {
        if let Err(e) = std::fs::remove_file(&p) {
            tracing::warn!(path = %p.display(), error = %e, "cannot remove a raw recording file");
        }
    }
    let _ = std::fs::remove_dir(&dir);
    Ok(written)
}
