//! The swarm's protocol boundary: typed ids, the message types that cross between the world
//! and the robots and between the robots of a cell, and the transports that carry them.
//!
//! Today it holds the messages and the in-memory transport (`local`) used by the in-process
//! reference run. The iceoryx2 transport joins here and only here; every transport honours the
//! auction semantics documented in `local`, so both modes give the same answer.

pub mod fault;
pub mod ids;
pub mod ipc;
pub mod latency;
pub mod local;
pub mod msg;
pub mod procstat;
pub mod schedule;

pub use cellmap::CellId;
pub use ids::RobotId;
pub use msg::{Bid, Command, Mode, Sample};
pub use schedule::{Schedule, ScheduleError};
