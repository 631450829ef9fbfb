//! A run's recording, as its processes write it while it runs (`harness run --record`): what
//! each robot got and did, message by message, and what the world took and was like. The
//! harness turns these files into `run.mcap` after the run, and `harness replay` feeds a
//! robot's inputs back into a controller.
//!
//! A robot's side notes a `Trace` for every message it takes or sends, with what the message
//! faults made of it (`RobotSide::tracing`), so both transports record the same entries; the
//! transport stamps each with its clock and writes it. The world notes the commands it took
//! each tick (`WorldEntry::Commands`) and its state every record period (`WorldEntry::State`).
//!
//! The encoding is fixed-size little-endian fields after a one-byte kind; a file starts with
//! `MAGIC`. A file cut short (a robot killed mid-write) reads up to its last whole record.

use std::io::{self, Read};

use cellmap::CellId;

use crate::ids::RobotId;
use crate::msg::{Bid, Command, Mode, Order, Sample};

/// The first bytes of every recording file; the last byte is the format's version.
pub const MAGIC: [u8; 8] = *b"GSWREC\0\x01";

/// `CLOCK_MONOTONIC` in nanoseconds: comparable across the processes of one machine (every
/// message's `sent_ns`, every trace entry's stamp).
pub fn now_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    (t.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(t.tv_nsec as u64)
}

/// What became of a bid the controller decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BidOut {
    /// Sent once.
    Sent,
    /// Not sent (drop-bids).
    Dropped,
    /// Held back this many ticks (delay-bids); sent then as `Late`.
    Delayed(u64),
    /// Sent twice (duplicate-bids).
    Duplicated,
    /// Sent, and the previous bid sent again after it (reorder-bids).
    Reordered,
    /// The robot's previous bid, sent again after this tick's (reorder-bids).
    Again,
    /// A bid held back by delay-bids, sent now (it belongs to a past round).
    Late,
    /// Not sent: the cell is cut off (partition).
    Partitioned,
}

impl BidOut {
    pub fn name(self) -> &'static str {
        match self {
            BidOut::Sent => "sent",
            BidOut::Dropped => "dropped",
            BidOut::Delayed(_) => "delayed",
            BidOut::Duplicated => "duplicated",
            BidOut::Reordered => "reordered",
            BidOut::Again => "again",
            BidOut::Late => "late",
            BidOut::Partitioned => "partitioned",
        }
    }

    /// How many copies of the bid went out at its tick.
    pub fn copies(self) -> u32 {
        match self {
            BidOut::Dropped | BidOut::Delayed(_) | BidOut::Partitioned => 0,
            BidOut::Duplicated => 2,
            BidOut::Sent | BidOut::Reordered | BidOut::Again | BidOut::Late => 1,
        }
    }

    fn code(self) -> (u8, u64) {
        match self {
            BidOut::Sent => (0, 0),
            BidOut::Dropped => (1, 0),
            BidOut::Delayed(k) => (2, k),
            BidOut::Duplicated => (3, 0),
            BidOut::Reordered => (4, 0),
            BidOut::Again => (5, 0),
            BidOut::Late => (6, 0),
            BidOut::Partitioned => (7, 0),
        }
    }

    fn from_code(code: u8, k: u64) -> Option<BidOut> {
        Some(match code {
            0 => BidOut::Sent,
            1 => BidOut::Dropped,
            2 => BidOut::Delayed(k),
            3 => BidOut::Duplicated,
            4 => BidOut::Reordered,
            5 => BidOut::Again,
            6 => BidOut::Late,
            7 => BidOut::Partitioned,
            _ => return None,
        })
    }
}

/// What became of a command the robot sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOut {
    Sent,
    /// Sent marked unusable (drop-commands): the world counts a miss.
    Spoiled,
    /// Sent this many milliseconds late (delay-commands).
    Delayed(u64),
}

impl CommandOut {
    pub fn name(self) -> &'static str {
        match self {
            CommandOut::Sent => "sent",
            CommandOut::Spoiled => "dropped",
            CommandOut::Delayed(_) => "delayed",
        }
    }

    fn code(self) -> (u8, u64) {
        match self {
            CommandOut::Sent => (0, 0),
            CommandOut::Spoiled => (1, 0),
            CommandOut::Delayed(ms) => (2, ms),
        }
    }

    fn from_code(code: u8, ms: u64) -> Option<CommandOut> {
        Some(match code {
            0 => CommandOut::Sent,
            1 => CommandOut::Spoiled,
            2 => CommandOut::Delayed(ms),
            _ => return None,
        })
    }
}

/// One thing a robot's side took or sent, at tick `tick` of its own.
#[derive(Debug, Clone, PartialEq)]
pub enum Trace {
    /// The world's sample, as delivered.
    Sample(Sample),
    /// The world quarantined the robot: no sample at `tick`.
    Idle { tick: u64 },
    /// The bid set of `cell`'s round `round`, asked for at `tick`: the bids delivered, or
    /// None when none came in time or it was empty (the robot decided alone).
    Set { tick: u64, cell: CellId, round: u64, bids: Option<Vec<Bid>> },
    /// A bid the controller decided (or sent again, or late), and its fate, at `tick`.
    Bid { tick: u64, bid: Bid, fate: BidOut },
    /// The command the controller decided for its tick (before a fault spoiled it), and its
    /// fate.
    Command { command: Command, fate: CommandOut },
}

impl Trace {
    /// The tick of the robot's it belongs to.
    pub fn tick(&self) -> u64 {
        match self {
            Trace::Sample(s) => s.tick,
            Trace::Idle { tick } | Trace::Set { tick, .. } | Trace::Bid { tick, .. } => *tick,
            Trace::Command { command, .. } => command.tick,
        }
    }
}

/// A robot's trace entry as written: whose, and when by the writer's clock (CLOCK_MONOTONIC
/// ns; for a sample also the world's stamp, `sent_ns`, where the transport has one, else 0).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotEntry {
    pub robot: RobotId,
    pub at_ns: u64,
    pub sent_ns: u64,
    pub trace: Trace,
}

/// What the world process records.
#[derive(Debug, Clone, PartialEq)]
pub enum WorldEntry {
    /// The commands the world took at `tick`, robot by robot (None: none in time).
    Commands { tick: u64, orders: Vec<Option<Order>> },
    /// The world after the control period that ended at `tick`.
    State(WorldState),
    /// Something that happened at `tick`, in words: a fault, a robot lost or quarantined;
    /// `level` as `foxglove.Log`'s (3 warning, 4 error).
    Note { tick: u64, level: u8, text: String },
}

/// The world at a record tick: what `run.mcap` shows as the swarm and the cells.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldState {
    pub tick: u64,
    pub t: f64,
    pub rmse: f64,
    /// Robots per cell, and outside the workspace.
    pub population: Vec<u32>,
    pub outside: u32,
    /// Each robot's position, the mode of its last command (None: none taken), and whether
    /// it is quarantined.
    pub robots: Vec<([f64; 2], Option<Mode>, bool)>,
}

const SAMPLE: u8 = 1;
const IDLE: u8 = 2;
const SET: u8 = 3;
const BID: u8 = 4;
const COMMAND: u8 = 5;
const COMMANDS: u8 = 16;
const STATE: u8 = 17;
const NOTE: u8 = 18;
const NO_MODE: u8 = u8::MAX;

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_f64(out: &mut Vec<u8>, v: f64) {
    out.extend_from_slice(&v.to_bits().to_le_bytes());
}
fn put_bid(out: &mut Vec<u8>, b: &Bid) {
    put_u32(out, b.robot.0);
    put_u32(out, b.cell.0);
    put_u64(out, b.tick);
    put_u64(out, b.round);
    put_f64(out, b.distance);
}
fn mode_code(m: Option<Mode>) -> u8 {
    m.map_or(NO_MODE, |m| m as u8)
}

/// A record of fixed size built on the stack and appended at once (a robot writes two of
/// them every tick: its sample and its command).
struct Fixed {
    b: [u8; 96],
    n: usize,
}

impl Fixed {
    #[inline(always)]
    fn new(kind: u8, robot: RobotId, at_ns: u64) -> Fixed {
        let mut f = Fixed { b: [0; 96], n: 0 };
        f.bytes(&[kind]);
        f.bytes(&robot.0.to_le_bytes());
        f.bytes(&at_ns.to_le_bytes());
        f
    }
    #[inline(always)]
    fn bytes(&mut self, v: &[u8]) {
        self.b[self.n..self.n + v.len()].copy_from_slice(v);
        self.n += v.len();
    }
    #[inline(always)]
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    #[inline(always)]
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_bits().to_le_bytes());
    }
    #[inline(always)]
    fn bid(&mut self, b: &Bid) {
        self.bytes(&b.robot.0.to_le_bytes());
        self.bytes(&b.cell.0.to_le_bytes());
        self.u64(b.tick);
        self.u64(b.round);
        self.f64(b.distance);
    }
    #[inline(always)]
    fn done(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.b[..self.n]);
    }
}

/// Append robot `robot`'s `trace`, stamped `at_ns` (and `sent_ns` for a sample), to `out`.
pub fn encode(robot: RobotId, at_ns: u64, sent_ns: u64, trace: &Trace, out: &mut Vec<u8>) {
    match trace {
        Trace::Sample(s) => {
            let mut f = Fixed::new(SAMPLE, robot, at_ns);
            f.u64(sent_ns);
            f.u64(s.tick);
            f.f64(s.t);
            s.pos.iter().chain(&s.flow).for_each(|&v| f.f64(v));
            f.done(out);
        }
        Trace::Idle { tick } => {
            let mut f = Fixed::new(IDLE, robot, at_ns);
            f.u64(*tick);
            f.done(out);
        }
        Trace::Set { tick, cell, round, bids } => {
            Fixed::new(SET, robot, at_ns).done(out);
            put_u64(out, *tick);
            put_u32(out, cell.0);
            put_u64(out, *round);
            out.push(u8::from(bids.is_some()));
            let bids = bids.as_deref().unwrap_or_default();
            put_u32(out, bids.len() as u32);
            bids.iter().for_each(|b| put_bid(out, b));
        }
        Trace::Bid { tick, bid, fate } => {
            let mut f = Fixed::new(BID, robot, at_ns);
            f.u64(*tick);
            let (code, k) = fate.code();
            f.bytes(&[code]);
            f.u64(k);
            f.bid(bid);
            f.done(out);
        }
        Trace::Command { command, fate } => {
            let mut f = Fixed::new(COMMAND, robot, at_ns);
            f.u64(command.tick);
            let (code, ms) = fate.code();
            f.bytes(&[code]);
            f.u64(ms);
            f.bytes(&[command.mode as u8]);
            command.u.iter().for_each(|&v| f.f64(v));
            f.done(out);
        }
    }
}

/// Append the world's commands of `tick` to `out` (`WorldEntry::Commands`, from the world's
/// own array: no copy of it every tick).
pub fn encode_commands(tick: u64, orders: &[Option<Order>], out: &mut Vec<u8>) {
    out.push(COMMANDS);
    put_u64(out, tick);
    put_u32(out, orders.len() as u32);
    for o in orders {
        out.push(mode_code(o.map(|o| o.mode)));
        let u = o.map_or([0.0; 2], |o| o.u);
        u.iter().for_each(|&v| put_f64(out, v));
    }
}

/// Append the world's `entry` to `out`.
pub fn encode_world(entry: &WorldEntry, out: &mut Vec<u8>) {
    match entry {
        WorldEntry::Commands { tick, orders } => encode_commands(*tick, orders, out),
        WorldEntry::State(s) => {
            out.push(STATE);
            put_u64(out, s.tick);
            put_f64(out, s.t);
            put_f64(out, s.rmse);
            put_u32(out, s.outside);
            put_u32(out, s.population.len() as u32);
            s.population.iter().for_each(|&p| put_u32(out, p));
            put_u32(out, s.robots.len() as u32);
            for (pos, mode, quarantined) in &s.robots {
                put_f64(out, pos[0]);
                put_f64(out, pos[1]);
                out.push(mode_code(*mode));
                out.push(u8::from(*quarantined));
            }
        }
        WorldEntry::Note { tick, level, text } => {
            out.push(NOTE);
            put_u64(out, *tick);
            out.push(*level);
            put_u32(out, text.len() as u32);
            out.extend_from_slice(text.as_bytes());
        }
    }
}

/// Why a recording file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("cannot read the recording")]
    Io(#[from] io::Error),
    #[error("it is no gyreswarm recording of this version (its first bytes are not {MAGIC:?})")]
    Magic,
    #[error("record {index} has unknown kind {kind} (the file is damaged or of another version)")]
    Kind { index: u64, kind: u8 },
    #[error("record {index} holds a value no {what} has ({value})")]
    Value { index: u64, what: &'static str, value: u64 },
}

/// A record read back: a robot's or the world's.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Robot(RobotEntry),
    World(WorldEntry),
}

/// Reads the records of one recording file in order.
#[derive(Debug)]
pub struct Reader<R> {
    inner: R,
    index: u64,
    /// The file ended inside a record (its writer was killed mid-write).
    pub cut: bool,
}

impl<R: Read> Reader<R> {
    /// Read and check the file's magic.
    pub fn new(mut inner: R) -> Result<Reader<R>, TraceError> {
        let mut magic = [0u8; 8];
        inner.read_exact(&mut magic).map_err(|e| if e.kind() == io::ErrorKind::UnexpectedEof { TraceError::Magic } else { e.into() })?;
        if magic != MAGIC {
            return Err(TraceError::Magic);
        }
        Ok(Reader { inner, index: 0, cut: false })
    }

    /// A reader of records from `inner`, whose magic was read and checked already (a file
    /// read as it grows).
    pub fn after_magic(inner: R) -> Reader<R> {
        Reader { inner, index: 0, cut: false }
    }

    /// What it reads from (a `Cursor`'s position tells how far whole records went).
    pub fn get_ref(&self) -> &R {
        &self.inner
    }

    /// The next record, None at the end (also at a record cut short, noted in `cut`).
    pub fn next_record(&mut self) -> Result<Option<Record>, TraceError> {
        let mut kind = [0u8; 1];
        if self.inner.read(&mut kind)? == 0 {
            return Ok(None);
        }
        match self.record(kind[0]) {
            Ok(r) => {
                self.index += 1;
                Ok(Some(r))
            }
            Err(TraceError::Io(e)) if e.kind() == io::ErrorKind::UnexpectedEof => {
                self.cut = true;
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    fn u8(&mut self) -> io::Result<u8> {
        let mut b = [0u8; 1];
        self.inner.read_exact(&mut b)?;
        Ok(b[0])
    }
    fn u32(&mut self) -> io::Result<u32> {
        let mut b = [0u8; 4];
        self.inner.read_exact(&mut b)?;
        Ok(u32::from_le_bytes(b))
    }
    fn u64(&mut self) -> io::Result<u64> {
        let mut b = [0u8; 8];
        self.inner.read_exact(&mut b)?;
        Ok(u64::from_le_bytes(b))
    }
    fn f64(&mut self) -> io::Result<f64> {
        self.u64().map(f64::from_bits)
    }
    fn bid(&mut self) -> io::Result<Bid> {
        Ok(Bid { robot: RobotId(self.u32()?), cell: CellId(self.u32()?), tick: self.u64()?, round: self.u64()?, distance: self.f64()? })
    }
    fn mode(&mut self) -> Result<Option<Mode>, TraceError> {
        let code = self.u8()?;
        if code == NO_MODE {
            return Ok(None);
        }
        Mode::from_u32(u32::from(code)).map(Some).ok_or(TraceError::Value { index: self.index, what: "mode", value: u64::from(code) })
    }
    /// A count of items of at least `size` bytes each, refused when absurd (a damaged file).
    fn count(&mut self, what: &'static str) -> Result<usize, TraceError> {
        let n = self.u32()?;
        if n > 1 << 24 {
            return Err(TraceError::Value { index: self.index, what, value: u64::from(n) });
        }
        Ok(n as usize)
    }

    fn record(&mut self, kind: u8) -> Result<Record, TraceError> {
        if kind >= COMMANDS {
            return self.world(kind).map(Record::World);
        }
        let robot = RobotId(self.u32()?);
        let at_ns = self.u64()?;
        let mut sent_ns = 0;
        let trace = match kind {
            SAMPLE => {
                sent_ns = self.u64()?;
                let tick = self.u64()?;
                let t = self.f64()?;
                let pos = [self.f64()?, self.f64()?];
                let flow = [self.f64()?, self.f64()?];
                Trace::Sample(Sample { robot, tick, t, pos, flow })
            }
            IDLE => Trace::Idle { tick: self.u64()? },
            SET => {
                let tick = self.u64()?;
                let cell = CellId(self.u32()?);
                let round = self.u64()?;
                let delivered = self.u8()? != 0;
                let n = self.count("bid set")?;
                let bids = (0..n).map(|_| self.bid()).collect::<io::Result<Vec<_>>>()?;
                Trace::Set { tick, cell, round, bids: delivered.then_some(bids) }
            }
            BID => {
                let tick = self.u64()?;
                let (code, k) = (self.u8()?, self.u64()?);
                let bid = self.bid()?;
                let fate =
                    BidOut::from_code(code, k).ok_or(TraceError::Value { index: self.index, what: "bid fate", value: u64::from(code) })?;
                Trace::Bid { tick, bid, fate }
            }
            COMMAND => {
                let tick = self.u64()?;
                let (code, ms) = (self.u8()?, self.u64()?);
                let fate = CommandOut::from_code(code, ms).ok_or(TraceError::Value {
                    index: self.index,
                    what: "command fate",
                    value: u64::from(code),
                })?;
                let mode = self.mode()?.unwrap_or(Mode::Passive);
                let u = [self.f64()?, self.f64()?];
                Trace::Command { command: Command { robot, tick, mode, u }, fate }
            }
            other => return Err(TraceError::Kind { index: self.index, kind: other }),
        };
        Ok(Record::Robot(RobotEntry { robot, at_ns, sent_ns, trace }))
    }

    fn world(&mut self, kind: u8) -> Result<WorldEntry, TraceError> {
        match kind {
            COMMANDS => {
                let tick = self.u64()?;
                let n = self.count("robot count")?;
                // Grown as read: a damaged count allocates nothing before it fails.
                let mut orders = Vec::new();
                for _ in 0..n {
                    let mode = self.mode()?;
                    let u = [self.f64()?, self.f64()?];
                    orders.push(mode.map(|mode| Order { u, mode }));
                }
                Ok(WorldEntry::Commands { tick, orders })
            }
            STATE => {
                let tick = self.u64()?;
                let t = self.f64()?;
                let rmse = self.f64()?;
                let outside = self.u32()?;
                let k = self.count("cell count")?;
                let population = (0..k).map(|_| self.u32()).collect::<io::Result<Vec<_>>>()?;
                let n = self.count("robot count")?;
                let mut robots = Vec::new();
                for _ in 0..n {
                    let pos = [self.f64()?, self.f64()?];
                    let mode = self.mode()?;
                    robots.push((pos, mode, self.u8()? != 0));
                }
                Ok(WorldEntry::State(WorldState { tick, t, rmse, population, outside, robots }))
            }
            NOTE => {
                let tick = self.u64()?;
                let level = self.u8()?;
                let n = self.count("note length")?;
                let mut text = vec![0u8; n];
                self.inner.read_exact(&mut text)?;
                Ok(WorldEntry::Note { tick, level, text: String::from_utf8_lossy(&text).into_owned() })
            }
            other => Err(TraceError::Kind { index: self.index, kind: other }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bid(robot: u32, distance: f64) -> Bid {
        Bid { robot: RobotId(robot), cell: CellId(3), tick: 20, round: 2, distance }
    }

    fn entries() -> Vec<RobotEntry> {
        let r = RobotId(7);
        let e = |at_ns, sent_ns, trace| RobotEntry { robot: r, at_ns, sent_ns, trace };
        vec![
            e(10, 9, Trace::Sample(Sample { robot: r, tick: 21, t: 2.1, pos: [1.5, -0.25], flow: [f64::MIN_POSITIVE, 3.0] })),
            e(11, 0, Trace::Set { tick: 21, cell: CellId(3), round: 2, bids: Some(vec![bid(1, 0.5), bid(7, 1.25)]) }),
            e(12, 0, Trace::Set { tick: 31, cell: CellId(3), round: 3, bids: None }),
            e(13, 0, Trace::Bid { tick: 30, bid: bid(7, 2.0), fate: BidOut::Delayed(4) }),
            e(
                14,
                0,
                Trace::Command { command: Command { robot: r, tick: 21, mode: Mode::Leave, u: [0.1, -0.2] }, fate: CommandOut::Delayed(5) },
            ),
            e(15, 0, Trace::Idle { tick: 22 }),
        ]
    }

    #[test]
    fn every_record_reads_back_as_written_bit_for_bit() {
        let mut bytes = MAGIC.to_vec();
        for e in entries() {
            encode(e.robot, e.at_ns, e.sent_ns, &e.trace, &mut bytes);
        }
        let state = WorldState {
            tick: 30,
            t: 3.0,
            rmse: 1.75,
            population: vec![4, 0, 9],
            outside: 1,
            robots: vec![([1.0, 2.0], Some(Mode::StayActive), false), ([3.0, 4.0], None, true)],
        };
        let commands = WorldEntry::Commands { tick: 30, orders: vec![Some(Order { u: [0.5, 0.25], mode: Mode::Hold }), None] };
        encode_world(&commands, &mut bytes);
        encode_world(&WorldEntry::State(state.clone()), &mut bytes);
        let note = WorldEntry::Note { tick: 31, level: 4, text: "robot 1 lost at tick 31".into() };
        encode_world(&note, &mut bytes);
        let mut reader = Reader::new(&bytes[..]).expect("magic");
        let mut got = Vec::new();
        while let Some(r) = reader.next_record().expect("a record") {
            got.push(r);
        }
        let mut want: Vec<Record> = entries().into_iter().map(Record::Robot).collect();
        want.push(Record::World(commands));
        want.push(Record::World(WorldEntry::State(state)));
        want.push(Record::World(note));
        assert_eq!(got, want);
        assert!(!reader.cut);
    }

    #[test]
    fn a_file_cut_inside_a_record_reads_up_to_it_and_says_so() {
        let mut bytes = MAGIC.to_vec();
        for e in entries() {
            encode(e.robot, e.at_ns, e.sent_ns, &e.trace, &mut bytes);
        }
        bytes.truncate(bytes.len() - 3);
        let mut reader = Reader::new(&bytes[..]).expect("magic");
        let mut n = 0;
        while reader.next_record().expect("a record").is_some() {
            n += 1;
        }
        assert_eq!(n, entries().len() - 1);
        assert!(reader.cut);
    }

    #[test]
    fn another_file_or_a_damaged_one_is_refused_with_a_reason() {
        assert!(matches!(Reader::new(&b"GSWREC\0\x02"[..]), Err(TraceError::Magic)));
        assert!(matches!(Reader::new(&b"GS"[..]), Err(TraceError::Magic)));
        let mut bytes = MAGIC.to_vec();
        bytes.push(99);
        bytes.extend_from_slice(&[0; 12]);
        let mut reader = Reader::new(&bytes[..]).expect("magic");
        assert!(matches!(reader.next_record(), Err(TraceError::Kind { kind: 99, .. })));
    }
}
