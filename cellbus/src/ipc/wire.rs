//! The wire: the fixed-size `#[repr(C)]` layouts the iceoryx2 transport sends, with their
//! iceoryx2 type names, and their conversion from and to the protocol's domain types
//! (`crate::msg`, `crate::protocol`). Nothing outside `ipc` sees these. Changing a layout
//! here is a protocol change: its type name and `PROTOCOL_VERSION` change with it.
//!
//! Every tick is one exchange per robot: the robot's request (`ToWorldWire`, in its `up`
//! blackboard's `UpWire`) carries its command, the world's answer (`ToRobotWire`, in the
//! robot's `down` blackboard's `DownWire`) the robot's next sample. On auction ticks a
//! second exchange (`Ready` / `Go`) is the barrier the cell bus needs (see `cell`). Every
//! message carries `sent_ns`, the sender's CLOCK_MONOTONIC time at sending, for the latency
//! profile.

use cellmap::CellId;
use iceoryx2::prelude::ZeroCopySend;

use crate::ids::RobotId;
use crate::msg::{Bid, Command, Mode, Sample};
use crate::protocol::{PROTOCOL_VERSION, ToRobot, ToWorld};

/// `Sample` on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Sample/1")]
pub struct WireSample {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    pub _pad: u32,
    pub t: f64,
    pub pos: [f64; 2],
    pub flow: [f64; 2],
}

impl WireSample {
    pub fn new(s: &Sample, sent_ns: u64) -> WireSample {
        WireSample { tick: s.tick, sent_ns, robot: s.robot.0, _pad: 0, t: s.t, pos: s.pos, flow: s.flow }
    }

    /// A sample slot with only its tick and robot (the other kinds of `ToRobotWire`).
    pub fn bare(tick: u64, robot: RobotId, sent_ns: u64) -> WireSample {
        WireSample { tick, sent_ns, robot: robot.0, _pad: 0, t: 0.0, pos: [0.0; 2], flow: [0.0; 2] }
    }

    pub fn sample(&self) -> Sample {
        Sample { robot: RobotId(self.robot), tick: self.tick, t: self.t, pos: self.pos, flow: self.flow }
    }
}

/// `Bid` on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Bid/1")]
pub struct WireBid {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    pub cell: u32,
    pub round: u64,
    pub distance: f64,
}

impl WireBid {
    pub fn new(b: &Bid, sent_ns: u64) -> WireBid {
        WireBid { tick: b.tick, sent_ns, robot: b.robot.0, cell: b.cell.0, round: b.round, distance: b.distance }
    }

    pub fn bid(&self) -> Bid {
        Bid { robot: RobotId(self.robot), cell: CellId(self.cell), tick: self.tick, round: self.round, distance: self.distance }
    }
}

/// `Command` on the wire.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Command/1")]
pub struct WireCommand {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    /// `Mode as u32`.
    pub mode: u32,
    pub u: [f64; 2],
}

impl WireCommand {
    pub fn new(c: &Command, sent_ns: u64) -> WireCommand {
        WireCommand { tick: c.tick, sent_ns, robot: c.robot.0, mode: c.mode as u32, u: c.u }
    }

    /// The command, if its mode is one there is.
    pub fn command(&self) -> Option<Command> {
        Some(Command { robot: RobotId(self.robot), tick: self.tick, mode: Mode::from_u32(self.mode)?, u: self.u })
    }
}

/// What a `ToRobotWire` says.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToRobotKind {
    Sample = 1,
    Go = 2,
    Stop = 3,
    Idle = 4,
}

/// World -> robot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::ToRobot/1")]
pub struct ToRobotWire {
    /// `ToRobotKind as u32`.
    pub kind: u32,
    pub _pad: u32,
    /// The sample (its `tick` is the tick of every kind).
    pub sample: WireSample,
}

impl ToRobotWire {
    /// `message` for `robot`, stamped `sent_ns`.
    pub fn new(robot: RobotId, message: &ToRobot, sent_ns: u64) -> ToRobotWire {
        let (kind, sample) = match message {
            ToRobot::Sample(s) => (ToRobotKind::Sample, WireSample::new(s, sent_ns)),
            ToRobot::Idle { tick } => (ToRobotKind::Idle, WireSample::bare(*tick, robot, sent_ns)),
            ToRobot::Go { tick } => (ToRobotKind::Go, WireSample::bare(*tick, robot, sent_ns)),
            ToRobot::Stop => (ToRobotKind::Stop, WireSample::bare(0, robot, sent_ns)),
        };
        ToRobotWire { kind: kind as u32, _pad: 0, sample }
    }

    pub fn kind(&self) -> Option<ToRobotKind> {
        [ToRobotKind::Sample, ToRobotKind::Go, ToRobotKind::Stop, ToRobotKind::Idle].into_iter().find(|k| *k as u32 == self.kind)
    }

    /// The message, if its kind is one there is.
    pub fn message(&self) -> Option<ToRobot> {
        let tick = self.sample.tick;
        Some(match self.kind()? {
            ToRobotKind::Sample => ToRobot::Sample(self.sample.sample()),
            ToRobotKind::Go => ToRobot::Go { tick },
            ToRobotKind::Stop => ToRobot::Stop,
            ToRobotKind::Idle => ToRobot::Idle { tick },
        })
    }
}

/// This process's id, asked of the kernel once (getpid is a system call, and every message
/// carries it).
fn own_pid() -> u32 {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *PID.get_or_init(std::process::id)
}

/// What a `ToWorldWire` says.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToWorldKind {
    Hello = 1,
    Ready = 2,
    Command = 3,
}

/// Robot -> world.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::ToWorld/3")]
pub struct ToWorldWire {
    /// `ToWorldKind as u32`.
    pub kind: u32,
    /// The sending process's id, so the world can tell a robot that died from one that is
    /// slow (see `WorldLink::collect`).
    pub pid: u32,
    /// The sender's `PROTOCOL_VERSION`.
    pub version: u32,
    pub _pad: u32,
    /// The command (its `tick` and `robot` identify every kind).
    pub command: WireCommand,
}

impl ToWorldWire {
    /// `message`, stamped `sent_ns`, from this process.
    pub fn new(message: &ToWorld, sent_ns: u64) -> ToWorldWire {
        let (kind, command, version) = match message {
            ToWorld::Hello { robot, version } => (ToWorldKind::Hello, Command::quiet(*robot, 0), *version),
            ToWorld::Ready { robot, tick } => (ToWorldKind::Ready, Command::quiet(*robot, *tick), PROTOCOL_VERSION),
            ToWorld::Command(c) => (ToWorldKind::Command, *c, PROTOCOL_VERSION),
        };
        ToWorldWire { kind: kind as u32, pid: own_pid(), version, _pad: 0, command: WireCommand::new(&command, sent_ns) }
    }

    pub fn kind(&self) -> Option<ToWorldKind> {
        [ToWorldKind::Hello, ToWorldKind::Ready, ToWorldKind::Command].into_iter().find(|k| *k as u32 == self.kind)
    }

    /// The message, if it is one of the protocol's (a known kind; for a command, a known mode).
    pub fn message(&self) -> Option<ToWorld> {
        let robot = RobotId(self.command.robot);
        Some(match self.kind()? {
            ToWorldKind::Hello => ToWorld::Hello { robot, version: self.version },
            ToWorldKind::Ready => ToWorld::Ready { robot, tick: self.command.tick },
            ToWorldKind::Command => ToWorld::Command(self.command.command()?),
        })
    }
}

/// The value of a robot's `down` blackboard: the world's latest answer to that robot, with the
/// request it answers, and where the robot's current process writes its requests.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Down/1")]
pub struct DownWire {
    /// The `seq` of the request `message` answers (0: none yet).
    pub answers: u64,
    /// The incarnation whose `up` blackboard is open for the robot's next process
    /// (`names::robot_up`).
    pub up: u32,
    pub _pad: u32,
    pub message: ToRobotWire,
}

impl DownWire {
    /// No answer yet; requests go to incarnation `up`.
    pub fn empty(up: u32) -> DownWire {
        DownWire { answers: 0, up, _pad: 0, message: ToRobotWire { kind: 0, _pad: 0, sample: WireSample::bare(0, RobotId(0), 0) } }
    }
}

/// The value of a robot's `up` blackboard: its latest request, numbered.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Up/1")]
pub struct UpWire {
    /// Counts the requests of one incarnation, starting above `incarnation << 32`, so no
    /// number is ever used twice for one robot (0: no request yet).
    pub seq: u64,
    pub message: ToWorldWire,
}

impl UpWire {
    /// No request yet.
    pub fn empty() -> UpWire {
        UpWire {
            seq: 0,
            message: ToWorldWire { kind: 0, pid: 0, version: 0, _pad: 0, command: WireCommand::new(&Command::quiet(RobotId(0), 0), 0) },
        }
    }
}

/// One wire layout as another language must lay it out: its name, iceoryx2 type name, size,
/// alignment and fields (name, offset, size), for the Python agent's check
/// (`agent/gyreswarm-agent/tests/vectors/wire.json`, written by `agent/tests/python.rs`).
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub name: &'static str,
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<(&'static str, usize, usize)>,
}

macro_rules! layout {
    ($ty:ident, $type_name:literal, [$(($field:ident, $fty:ty)),* $(,)?]) => {
        Layout {
            name: stringify!($ty),
            type_name: $type_name,
            size: std::mem::size_of::<$ty>(),
            align: std::mem::align_of::<$ty>(),
            fields: vec![$((stringify!($field), std::mem::offset_of!($ty, $field), std::mem::size_of::<$fty>())),*],
        }
    };
}

/// Every wire layout, with the type name its `#[type_name]` gives it (a test checks the two
/// agree).
pub fn layouts() -> Vec<Layout> {
    vec![
        layout!(
            WireSample,
            "gyreswarm::Sample/1",
            [(tick, u64), (sent_ns, u64), (robot, u32), (_pad, u32), (t, f64), (pos, [f64; 2]), (flow, [f64; 2])]
        ),
        layout!(WireBid, "gyreswarm::Bid/1", [(tick, u64), (sent_ns, u64), (robot, u32), (cell, u32), (round, u64), (distance, f64)]),
        layout!(WireCommand, "gyreswarm::Command/1", [(tick, u64), (sent_ns, u64), (robot, u32), (mode, u32), (u, [f64; 2])]),
        layout!(ToRobotWire, "gyreswarm::ToRobot/1", [(kind, u32), (_pad, u32), (sample, WireSample)]),
        layout!(ToWorldWire, "gyreswarm::ToWorld/3", [(kind, u32), (pid, u32), (version, u32), (_pad, u32), (command, WireCommand)]),
        layout!(DownWire, "gyreswarm::Down/1", [(answers, u64), (up, u32), (_pad, u32), (message, ToRobotWire)]),
        layout!(UpWire, "gyreswarm::Up/1", [(seq, u64), (message, ToWorldWire)]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(unsafe_code)]
    fn the_layouts_name_the_type_names_the_types_carry() {
        // SAFETY: `type_name` only returns the string the derive was given; the layouts it
        // vouches for are these types' own.
        let carried = unsafe {
            use iceoryx2::prelude::ZeroCopySend as Z;
            [
                <WireSample as Z>::type_name(),
                <WireBid as Z>::type_name(),
                <WireCommand as Z>::type_name(),
                <ToRobotWire as Z>::type_name(),
                <ToWorldWire as Z>::type_name(),
                <DownWire as Z>::type_name(),
                <UpWire as Z>::type_name(),
            ]
        };
        let named: Vec<&str> = layouts().iter().map(|l| l.type_name).collect();
        assert_eq!(named, carried);
        for l in layouts() {
            let covered: usize = l.fields.iter().map(|f| f.2).sum();
            assert_eq!(covered, l.size, "{}: its fields cover it whole, with no hidden padding", l.name);
        }
    }

    #[test]
    fn wire_layouts_have_fixed_sizes_without_hidden_padding() {
        assert_eq!(std::mem::size_of::<WireSample>(), 64);
        assert_eq!(std::mem::size_of::<WireBid>(), 40);
        assert_eq!(std::mem::size_of::<WireCommand>(), 40);
        assert_eq!(std::mem::size_of::<ToRobotWire>(), 72);
        assert_eq!(std::mem::size_of::<ToWorldWire>(), 56);
        assert_eq!(std::mem::size_of::<DownWire>(), 88);
        assert_eq!(std::mem::size_of::<UpWire>(), 64);
    }

    #[test]
    fn every_message_survives_the_wire() {
        let robot = RobotId(7);
        let sample = Sample { robot, tick: 12, t: 1.2, pos: [3.0, 4.0], flow: [-0.5, 0.25] };
        for m in [ToRobot::Sample(sample), ToRobot::Idle { tick: 5 }, ToRobot::Go { tick: 9 }, ToRobot::Stop] {
            let wire = ToRobotWire::new(robot, &m, 77);
            assert_eq!(wire.message(), Some(m));
            assert_eq!(wire.sample.sent_ns, 77);
        }
        let command = Command { robot, tick: 3, mode: Mode::Leave, u: [1.5, -2.0] };
        for m in [ToWorld::Hello { robot, version: PROTOCOL_VERSION }, ToWorld::Ready { robot, tick: 100 }, ToWorld::Command(command)] {
            assert_eq!(ToWorldWire::new(&m, 1).message(), Some(m));
        }
        let bid = Bid { robot, cell: CellId(5), tick: 100, round: 1, distance: 2.5 };
        assert_eq!(WireBid::new(&bid, 9).bid(), bid);
        // Unknown kinds and modes are no messages.
        let mut w = ToWorldWire::new(&ToWorld::Command(command), 1);
        w.command.mode = 99;
        assert_eq!(w.message(), None);
        w.kind = 77;
        assert_eq!(w.kind(), None);
        let mut r = ToRobotWire::new(robot, &ToRobot::Stop, 0);
        r.kind = 0;
        assert_eq!(r.message(), None);
    }
}
