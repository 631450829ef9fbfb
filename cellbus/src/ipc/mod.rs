//! The iceoryx2 transport of the multi-process swarm: the only place the project uses
//! iceoryx2.
//!
//! - `run`: a run's namespace (a private root under `/dev/shm` and a file prefix) and the
//!   iceoryx2 configuration derived from it and from N; `RunNamespace::remove` wipes it.
//! - `names`: every service name, from typed ids, in one place.
//! - `wire`: the fixed-size layouts of the messages and the envelopes the world and a robot
//!   exchange (`ToRobotWire`, `ToWorldWire`), converted from and to the protocol's types.
//! - `link`: the world <-> robot tick link. Each robot has two blackboards of its own: `down`,
//!   which the world writes (the robot's next sample or other answer) and `up`, which the
//!   robot writes (its command or other request), each one value written in place. Only the
//!   world and that robot map them. The tick clock (`clock`, one futex each way) wakes the
//!   robots and tells the world how many have answered.
//! - `robot`: a robot's loop, carrying out its `protocol::RobotSide`'s actions on its link
//!   and its cell's bus.
//! - `cell`: the cell bus, where the robots of a cell exchange their bids peer to peer through
//!   an auctioneer role held by one of them (see `cell` for the protocol and its cost).

pub mod cell;
pub mod clock;
pub mod inspect;
pub mod link;
pub mod names;
pub mod robot;
pub mod run;
pub mod wire;

pub use cell::{CellBus, CellError, Membership};
pub use link::{LinkError, RobotLink, WorldLink};
pub use run::{Limits, ProcessWatch, RunNamespace, init_logging, now_ns, process_alive, process_running};
pub use wire::{ToRobotKind, ToRobotWire, ToWorldKind, ToWorldWire};

#[cfg(test)]
pub(crate) mod testutil {
    use super::RunNamespace;

    /// A namespace of a test's own, removed on drop (also when the test fails).
    pub(crate) struct Scratch(pub RunNamespace);

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = self.0.remove();
        }
    }

    /// A fresh namespace for `robots` robots in `cells` cells, named by the test's `tag`.
    pub(crate) fn scratch(tag: &str, robots: u32, cells: u32) -> Scratch {
        let ns = RunNamespace::new(&format!("cbt{}{tag}", std::process::id()), robots, cells);
        let _ = ns.remove();
        ns.create_root().expect("root");
        Scratch(ns)
    }
}
