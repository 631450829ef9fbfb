//! The swarm's tick protocol, free of any transport: typed ids (`ids`), the messages as domain
//! types (`msg`), the auction schedule both sides share (`schedule`), message faults (`fault`),
//! the tick itself (`tick`: the robot's side as one state machine, the world's side as a
//! transport trait), the in-memory transport (`local`) and the conformance suite every
//! transport passes (`testing`), the cell buses across hosts (`relay`), with the latency histograms (`latency`) and process figures
//! (`procstat`) the transports report. The pure core (`world`) depends on this crate and on
//! nothing that touches iceoryx2; `cellbus` adds the iceoryx2 transport and re-exports all of
//! it.

pub mod fault;
pub mod ids;
pub mod latency;
pub mod local;
pub mod msg;
pub mod procstat;
pub mod relay;
pub mod schedule;
#[doc(hidden)]
pub mod testing;
pub mod tick;
pub mod trace;

pub use cellmap::CellId;
pub use ids::RobotId;
pub use msg::{Bid, Command, Mode, Order, Sample};
pub use schedule::{Schedule, ScheduleError};
pub use tick::{Decide, Decision, PROTOCOL_VERSION, RobotSide};
