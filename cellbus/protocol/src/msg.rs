//! The messages of the protocol as domain types: what the world tells a robot (`Sample`),
//! what a robot answers (`Command`) and what it tells the peers of its cell (`Bid`). Ids are
//! typed, a mode is a `Mode`. These are what the controller, the world and every transport's
//! API work on; the fixed-size `#[repr(C)]` layouts that cross process boundaries are the
//! iceoryx2 transport's business (`ipc::wire`), converted at its edge and nowhere else.

use cellmap::CellId;

use crate::ids::RobotId;

/// World -> one robot, once per control tick: the robot's own localisation and the fluid
/// velocity it measures at its own position. Nothing about any other robot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sample {
    pub robot: RobotId,
    /// The control tick it belongs to.
    pub tick: u64,
    /// Simulation time at this tick.
    pub t: f64,
    /// The robot's position.
    pub pos: [f64; 2],
    /// The measured fluid velocity at `pos` (noise-free F unless measurement noise is set).
    pub flow: [f64; 2],
}

/// Robot -> the peers of its cell, once per auction round: its claim in the ranking.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bid {
    pub robot: RobotId,
    /// The cell the robot is in when it bids; the bid is for this cell's auction.
    pub cell: CellId,
    /// The tick it was made at (an auction tick).
    pub tick: u64,
    /// The auction round, `tick / ticks_per_auction`.
    pub round: u64,
    /// The robot's distance to its cell's boundary, d(q_k, dV_i).
    pub distance: f64,
}

/// What a robot's controller is doing; carried in each command for the record and plots.
/// The discriminants are the wire values (`ipc::wire`).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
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
    pub const ALL: [Mode; 7] = [Mode::Passive, Mode::StayPassive, Mode::StayActive, Mode::Leave, Mode::Outside, Mode::Transit, Mode::Hold];

    /// The mode a wire value stands for (None for a value no mode has).
    pub fn from_u32(v: u32) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| *m as u32 == v)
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
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Command {
    pub robot: RobotId,
    /// The control tick it answers.
    pub tick: u64,
    pub mode: Mode,
    /// The control velocity u.
    pub u: [f64; 2],
}

/// What the world keeps of a robot's command for its tick: the control velocity and the
/// mode (24 bytes, aligned, so that the world's array of them is cheap to write and scan).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Order {
    pub u: [f64; 2],
    pub mode: Mode,
}

impl Command {
    /// The control and the mode.
    pub fn order(&self) -> Order {
        Order { u: self.u, mode: self.mode }
    }

    /// No control: what a robot with nothing to do (quarantined, or before its first step)
    /// answers.
    pub fn quiet(robot: RobotId, tick: u64) -> Command {
        Command { robot, tick, mode: Mode::Passive, u: [0.0; 2] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_through_their_wire_value() {
        for m in Mode::ALL {
            assert_eq!(Mode::from_u32(m as u32), Some(m));
        }
        assert_eq!(Mode::from_u32(99), None);
    }
}
