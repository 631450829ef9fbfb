//! The message types: the protocol. Each is `#[repr(C)]`, fixed size and plain data, and
//! carries the control `tick` it belongs to and `sent_ns`, the sender's CLOCK_MONOTONIC time at
//! sending (0 in the in-process mode, which has no wall clock in its core). Changing a field
//! here is a protocol change.

use cellmap::CellId;
use iceoryx2::prelude::ZeroCopySend;

use crate::ids::RobotId;

/// "No cell": the robot is outside the workspace, used where a `u32` cell field must say so.
pub const NO_CELL: u32 = u32::MAX;

/// World -> one robot, once per control tick: the robot's own localisation and the fluid
/// velocity it measures at its own position. Nothing about any other robot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Sample/1")]
pub struct Sample {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    pub _pad: u32,
    /// Simulation time at this tick.
    pub t: f64,
    /// The robot's position.
    pub pos: [f64; 2],
    /// The measured fluid velocity at `pos` (noise-free F unless measurement noise is set).
    pub flow: [f64; 2],
}

impl Sample {
    pub fn robot_id(&self) -> RobotId {
        RobotId(self.robot)
    }
}

/// Robot -> the peers of its cell, once per auction round: its claim in the ranking.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Bid/1")]
pub struct Bid {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    /// The cell the robot is in when it bids; the bid is for this cell's auction.
    pub cell: u32,
    /// The auction round, `tick / ticks_per_auction`.
    pub round: u64,
    /// The robot's distance to its cell's boundary, d(q_k, dV_i).
    pub distance: f64,
}

impl Bid {
    pub fn robot_id(&self) -> RobotId {
        RobotId(self.robot)
    }

    pub fn cell_id(&self) -> CellId {
        CellId(self.cell)
    }
}

/// What a robot's controller is doing; carried in each command for the record and plots.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    /// A passive drifter: never actuates.
    Passive = 0,
    /// Tasked to stay and far enough from the boundary: U_SP, no control.
    StayPassive = 1,
    /// Tasked to stay and within d_min of the boundary: U_SA, pushing away from it.
    StayActive = 2,
    /// Tasked to leave its cell: U_L, pushing toward the boundary.
    Leave = 3,
    /// Outside the workspace: no cell, no control, no bid.
    Outside = 4,
    /// The baseline, on its way along its planned straight line to its target cell's centre.
    Transit = 5,
    /// The baseline, holding station at its target cell's centre.
    Hold = 6,
}

impl Mode {
    pub fn from_u32(v: u32) -> Option<Mode> {
        [Mode::Passive, Mode::StayPassive, Mode::StayActive, Mode::Leave, Mode::Outside, Mode::Transit, Mode::Hold]
            .into_iter()
            .find(|m| *m as u32 == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Passive => "passive",
            Mode::StayPassive => "stay-passive",
            Mode::StayActive => "stay-active",
            Mode::Leave => "leave",
            Mode::Outside => "outside",
            Mode::Transit => "transit",
            Mode::Hold => "hold",
        }
    }
}

/// Robot -> world, once per control tick: the control velocity to hold over the next control
/// period.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("gyreswarm::Command/1")]
pub struct Command {
    pub tick: u64,
    pub sent_ns: u64,
    pub robot: u32,
    /// `Mode as u32`.
    pub mode: u32,
    /// The control velocity u.
    pub u: [f64; 2],
}

impl Command {
    pub fn mode(&self) -> Option<Mode> {
        Mode::from_u32(self.mode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_have_fixed_sizes_without_hidden_padding() {
        assert_eq!(std::mem::size_of::<Sample>(), 64);
        assert_eq!(std::mem::size_of::<Bid>(), 40);
        assert_eq!(std::mem::size_of::<Command>(), 40);
    }

    #[test]
    fn modes_round_trip_through_their_wire_value() {
        for m in [Mode::Passive, Mode::StayPassive, Mode::StayActive, Mode::Leave, Mode::Outside, Mode::Transit, Mode::Hold] {
            assert_eq!(Mode::from_u32(m as u32), Some(m));
        }
        assert_eq!(Mode::from_u32(99), None);
    }
}
