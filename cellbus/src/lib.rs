//! The swarm's protocol boundary: typed ids (`ids`), the messages as domain types (`msg`),
//! the auction schedule both sides share (`schedule`), message faults (`fault`), and the tick
//! protocol itself (`protocol`: the robot's side as one state machine, the world's side as a
//! transport trait), with its two transports: in memory (`local`) for the in-process run and
//! iceoryx2 (`ipc`), the only place in the workspace that touches iceoryx2 and the only place
//! where messages take their fixed-size wire layout. Every transport honours the auction
//! semantics documented in `local`, so every mode gives the same answer.

pub mod fault;
pub mod ids;
pub mod ipc;
pub mod latency;
pub mod local;
pub mod msg;
pub mod procstat;
pub mod protocol;
pub mod schedule;
#[doc(hidden)]
pub mod testing;

pub use cellmap::CellId;
pub use ids::RobotId;
pub use msg::{Bid, Command, Mode, Sample};
pub use protocol::{Decide, Decision, PROTOCOL_VERSION, RobotSide};
pub use schedule::{Schedule, ScheduleError};
