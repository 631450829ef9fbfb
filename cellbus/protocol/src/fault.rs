//! Message faults: what happens to a robot's bids and commands while a fault of the
//! scenario's schedule is active. Every transport asks the same pure functions at the sender
//! (the in-process bus and the iceoryx2 one alike), and every chance is a hash of (seed,
//! fault, robot, tick), so the same seed loses the same messages in every mode and run.

use serde::{Deserialize, Serialize};

use crate::ids::RobotId;

/// What a message fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MessageFaultKind {
    /// A bid is not sent, with chance `p`.
    DropBids,
    /// A bid is sent `ticks` ticks late (it then belongs to a past round and is ignored).
    DelayBids,
    /// A bid is sent twice.
    DuplicateBids,
    /// The robot's previous bid is sent again after this one, out of order.
    ReorderBids,
    /// A command reaches the world unusable (it counts as a miss: u = 0), with chance `p`.
    DropCommands,
    /// A command is sent `ms` milliseconds late.
    DelayCommands,
    /// The robots in `cell` cannot hear each other: they send no bids and decide alone.
    Partition,
}

impl MessageFaultKind {
    /// Every kind, in the order the README lists them.
    pub const ALL: [MessageFaultKind; 7] = [
        MessageFaultKind::DropBids,
        MessageFaultKind::DelayBids,
        MessageFaultKind::DuplicateBids,
        MessageFaultKind::ReorderBids,
        MessageFaultKind::DropCommands,
        MessageFaultKind::DelayCommands,
        MessageFaultKind::Partition,
    ];

    /// Its name in a scenario and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            MessageFaultKind::DropBids => "drop-bids",
            MessageFaultKind::DelayBids => "delay-bids",
            MessageFaultKind::DuplicateBids => "duplicate-bids",
            MessageFaultKind::ReorderBids => "reorder-bids",
            MessageFaultKind::DropCommands => "drop-commands",
            MessageFaultKind::DelayCommands => "delay-commands",
            MessageFaultKind::Partition => "partition",
        }
    }
}

/// One message fault, resolved for the robots: active over ticks `[from, until)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MessageFault {
    pub kind: MessageFaultKind,
    /// Its place in the scenario's schedule (it seeds its chances).
    pub index: u32,
    pub from: u64,
    pub until: u64,
    /// The robots it hits (sorted); empty with `cell`: whoever is in that cell.
    pub robots: Vec<u32>,
    pub cell: Option<u32>,
    /// The chance a message is hit (drop-bids, drop-commands; 1 for the others).
    pub p: f64,
    /// Delay in ticks (delay-bids) or milliseconds (delay-commands).
    pub delay: u64,
}

/// The message faults of a run, with the seed their chances come from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MessageFaults {
    pub seed: u64,
    pub faults: Vec<MessageFault>,
}

/// What becomes of one bid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BidFate {
    Send,
    Drop,
    /// Send it this many ticks later.
    Delay(u64),
    Duplicate,
    /// Send it, then the previous bid again.
    Reorder,
}

/// What becomes of one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandFate {
    Send,
    /// Send it marked unusable (a past tick): the world counts a miss and answers next tick.
    Spoil,
    /// Send it this many milliseconds late.
    Delay(u64),
}

/// A uniform number in [0, 1) from (seed, fault, robot, tick): SplitMix64's finaliser.
fn chance(seed: u64, fault: u32, robot: RobotId, tick: u64) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let key = mix(mix(mix(mix(seed) ^ u64::from(fault)) ^ u64::from(robot.0)) ^ tick);
    (key >> 11) as f64 / (1u64 << 53) as f64
}

impl MessageFault {
    /// Whether it hits `robot`, in `cell`, at `tick`.
    fn hits(&self, robot: RobotId, cell: Option<u32>, tick: u64) -> bool {
        (self.from..self.until).contains(&tick)
            && match self.cell {
                Some(c) => cell == Some(c),
                None => self.robots.binary_search(&robot.0).is_ok(),
            }
    }
}

impl MessageFaults {
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Whether `cell` is cut off at `tick`: its robots neither send bids nor wait for a set.
    pub fn partitioned(&self, cell: u32, tick: u64) -> bool {
        self.faults.iter().any(|f| f.kind == MessageFaultKind::Partition && f.cell == Some(cell) && (f.from..f.until).contains(&tick))
    }

    /// The fate of `robot`'s bid in `cell` at `tick` (the first active fault that takes it).
    pub fn bid(&self, robot: RobotId, cell: u32, tick: u64) -> BidFate {
        for f in self.faults.iter().filter(|f| f.hits(robot, Some(cell), tick)) {
            let fate = match f.kind {
                MessageFaultKind::DropBids if chance(self.seed, f.index, robot, tick) < f.p => BidFate::Drop,
                MessageFaultKind::DelayBids if chance(self.seed, f.index, robot, tick) < f.p => BidFate::Delay(f.delay.max(1)),
                MessageFaultKind::DuplicateBids if chance(self.seed, f.index, robot, tick) < f.p => BidFate::Duplicate,
                MessageFaultKind::ReorderBids if chance(self.seed, f.index, robot, tick) < f.p => BidFate::Reorder,
                MessageFaultKind::Partition => BidFate::Drop,
                _ => continue,
            };
            return fate;
        }
        BidFate::Send
    }

    /// The fate of `robot`'s command at `tick`, sent from `cell`.
    pub fn command(&self, robot: RobotId, cell: Option<u32>, tick: u64) -> CommandFate {
        for f in self.faults.iter().filter(|f| f.hits(robot, cell, tick)) {
            match f.kind {
                MessageFaultKind::DropCommands if chance(self.seed, f.index, robot, tick) < f.p => return CommandFate::Spoil,
                MessageFaultKind::DelayCommands if chance(self.seed, f.index, robot, tick) < f.p => return CommandFate::Delay(f.delay),
                _ => {}
            }
        }
        CommandFate::Send
    }
}

/// Bids held back by `delay-bids`, per robot, with the tick they are due.
#[derive(Debug, Clone, Default)]
pub struct Held {
    due: Vec<(u64, crate::msg::Bid)>,
}

impl Held {
    pub fn hold(&mut self, bid: crate::msg::Bid, until: u64) {
        self.due.push((until, bid));
    }

    /// Whether no bid is held back.
    pub fn is_empty(&self) -> bool {
        self.due.is_empty()
    }

    /// The held bids due at `tick` or before, in the order they were held.
    pub fn take_due(&mut self, tick: u64) -> Vec<crate::msg::Bid> {
        // The hot path of a run without delay faults: nothing held, nothing to do.
        if self.due.is_empty() {
            return Vec::new();
        }
        let (due, later): (Vec<_>, Vec<_>) = self.due.drain(..).partition(|(t, _)| *t <= tick);
        self.due = later;
        due.into_iter().map(|(_, b)| b).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(kind: MessageFaultKind, p: f64) -> MessageFaults {
        MessageFaults {
            seed: 7,
            faults: vec![MessageFault { kind, index: 0, from: 10, until: 1010, robots: vec![1, 2], cell: None, p, delay: 3 }],
        }
    }

    #[test]
    fn drops_come_at_their_rate_only_in_their_window_and_for_their_robots() {
        let f = fault(MessageFaultKind::DropBids, 0.3);
        let dropped = (10..1010).filter(|&t| f.bid(RobotId(1), 0, t) == BidFate::Drop).count();
        assert!((250..350).contains(&dropped), "{dropped} of 1000 dropped at p = 0.3");
        assert_eq!(f.bid(RobotId(1), 0, 9), BidFate::Send, "before the window");
        assert_eq!(f.bid(RobotId(1), 0, 1010), BidFate::Send, "after the window");
        assert!((10..1010).all(|t| f.bid(RobotId(3), 0, t) == BidFate::Send), "robot 3 is not hit");
        // The same seed drops the same bids; another seed others.
        let again: Vec<BidFate> = (10..1010).map(|t| f.bid(RobotId(1), 0, t)).collect();
        assert_eq!(again, (10..1010).map(|t| f.bid(RobotId(1), 0, t)).collect::<Vec<_>>());
        let other = MessageFaults { seed: 8, ..f.clone() };
        assert_ne!(again, (10..1010).map(|t| other.bid(RobotId(1), 0, t)).collect::<Vec<_>>());
    }

    #[test]
    fn each_kind_gives_its_fate() {
        assert_eq!(fault(MessageFaultKind::DelayBids, 1.0).bid(RobotId(2), 0, 20), BidFate::Delay(3));
        assert_eq!(fault(MessageFaultKind::DuplicateBids, 1.0).bid(RobotId(2), 0, 20), BidFate::Duplicate);
        assert_eq!(fault(MessageFaultKind::ReorderBids, 1.0).bid(RobotId(2), 0, 20), BidFate::Reorder);
        assert_eq!(fault(MessageFaultKind::DropCommands, 1.0).command(RobotId(2), None, 20), CommandFate::Spoil);
        assert_eq!(fault(MessageFaultKind::DelayCommands, 1.0).command(RobotId(2), None, 20), CommandFate::Delay(3));
        assert_eq!(fault(MessageFaultKind::DropBids, 1.0).command(RobotId(2), None, 20), CommandFate::Send);
        let cut = MessageFaults {
            seed: 1,
            faults: vec![MessageFault {
                kind: MessageFaultKind::Partition,
                index: 0,
                from: 0,
                until: 5,
                robots: vec![],
                cell: Some(4),
                p: 1.0,
                delay: 0,
            }],
        };
        assert!(cut.partitioned(4, 4) && !cut.partitioned(4, 5) && !cut.partitioned(3, 4));
        assert_eq!(cut.bid(RobotId(9), 4, 2), BidFate::Drop);
        assert_eq!(cut.bid(RobotId(9), 3, 2), BidFate::Send);
    }

    #[test]
    fn held_bids_come_out_when_due_in_order() {
        let bid = |robot| crate::msg::Bid { tick: 0, robot: RobotId(robot), cell: cellmap::CellId(0), round: 0, distance: 1.0 };
        let mut held = Held::default();
        held.hold(bid(1), 5);
        held.hold(bid(2), 3);
        held.hold(bid(3), 5);
        assert!(held.take_due(2).is_empty());
        assert_eq!(held.take_due(3).iter().map(|b| b.robot.0).collect::<Vec<_>>(), [2]);
        assert_eq!(held.take_due(9).iter().map(|b| b.robot.0).collect::<Vec<_>>(), [1, 3]);
    }
}
