//! The envelopes of the world <-> robot link. Every tick is one exchange per robot: the robot's
//! request (`ToWorld`) carries its command, the world's response (`ToRobot`) the robot's next
//! sample. On auction ticks a second exchange (`Ready` / `Go`) is the barrier the cell bus
//! needs (see `cell`).

use iceoryx2::prelude::ZeroCopySend;

use crate::msg::{Command, Sample};

/// What a `ToRobot` says.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToRobotKind {
    /// Here is your sample for `sample.tick`: step and answer with a command.
    Sample = 1,
    /// Every robot has left the cells it no longer is in: bid now (auction ticks only).
    Go = 2,
    /// The run is over: exit cleanly.
    Stop = 3,
    /// You have no sample this tick (the world quarantined you): answer, do not step.
    Idle = 4,
}

/// World -> robot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::ToRobot/1")]
pub struct ToRobot {
    /// `ToRobotKind as u32`.
    pub kind: u32,
    pub _pad: u32,
    /// The sample (its `tick` is the tick of every kind).
    pub sample: Sample,
}

impl ToRobot {
    pub fn new(kind: ToRobotKind, sample: Sample) -> ToRobot {
        ToRobot { kind: kind as u32, _pad: 0, sample }
    }

    pub fn kind(&self) -> Option<ToRobotKind> {
        [ToRobotKind::Sample, ToRobotKind::Go, ToRobotKind::Stop, ToRobotKind::Idle].into_iter().find(|k| *k as u32 == self.kind)
    }
}

/// This process's id, asked of the kernel once (getpid is a system call, and every message
/// carries it).
fn own_pid() -> u32 {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *PID.get_or_init(std::process::id)
}

/// What a `ToWorld` says.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToWorldKind {
    /// The robot is connected and waits for its first sample.
    Hello = 1,
    /// The robot has let go of stale cell buses (auction ticks, before `Go`).
    Ready = 2,
    /// The robot's command for `command.tick`.
    Command = 3,
}

/// Robot -> world.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::ToWorld/2")]
pub struct ToWorld {
    /// `ToWorldKind as u32`.
    pub kind: u32,
    /// The sending process's id, so the world can tell a robot that died from one that is
    /// slow (see `WorldLink::collect`).
    pub pid: u32,
    /// The command (its `tick` and `robot` identify every kind).
    pub command: Command,
}

impl ToWorld {
    pub fn new(kind: ToWorldKind, command: Command) -> ToWorld {
        ToWorld { kind: kind as u32, pid: own_pid(), command }
    }

    pub fn kind(&self) -> Option<ToWorldKind> {
        [ToWorldKind::Hello, ToWorldKind::Ready, ToWorldKind::Command].into_iter().find(|k| *k as u32 == self.kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelopes_are_fixed_size_and_kinds_round_trip() {
        assert_eq!(std::mem::size_of::<ToRobot>(), 72);
        assert_eq!(std::mem::size_of::<ToWorld>(), 48);
        for k in [ToRobotKind::Sample, ToRobotKind::Go, ToRobotKind::Stop, ToRobotKind::Idle] {
            let m = ToRobot::new(k, Sample { tick: 0, sent_ns: 0, robot: 0, _pad: 0, t: 0.0, pos: [0.0; 2], flow: [0.0; 2] });
            assert_eq!(m.kind(), Some(k));
        }
        let c = Command { tick: 0, sent_ns: 0, robot: 0, mode: 0, u: [0.0; 2] };
        for k in [ToWorldKind::Hello, ToWorldKind::Ready, ToWorldKind::Command] {
            assert_eq!(ToWorld::new(k, c).kind(), Some(k));
        }
        assert_eq!(ToWorld { kind: 77, ..ToWorld::new(ToWorldKind::Hello, c) }.kind(), None);
    }
}
