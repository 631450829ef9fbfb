//! The swarm's protocol boundary: the tick protocol (crate `protocol`, re-exported here
//! whole: ids, messages, the schedule, message faults, the robot's side and the world's
//! transport trait, the in-memory transport) and its iceoryx2 transport (`ipc`), the only place
//! in the workspace that touches iceoryx2 and the only place where messages take their
//! fixed-size wire layout. Every transport honours the auction semantics documented in
//! `local`, so every mode gives the same answer.

pub mod ipc;

pub use ::protocol::tick as protocol;
pub use ::protocol::{
    Bid, CellId, Command, Decide, Decision, Mode, Order, PROTOCOL_VERSION, RobotId, RobotSide, Sample, Schedule, ScheduleError,
};
pub use ::protocol::{fault, ids, latency, local, msg, procstat, relay, schedule, testing, trace};
