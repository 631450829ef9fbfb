//! The in-memory cell bus of the in-process reference run.
//!
//! The auction's message semantics, which every transport honours: at auction round r each
//! robot sends one bid to the peers of its current cell i; at the next control tick it is
//! handed the set of round-r bids of cell i, its own included. Every robot of the cell thus
//! sees the same set and decides consistently, with no coordinator. Bids are delivered in
//! robot-id order, so even an order-sensitive consumer sees the same thing in every mode.

use cellmap::CellId;

use crate::msg::Bid;

/// Bids posted during one tick, grouped by cell, handed out at the next tick.
#[derive(Debug, Clone)]
pub struct LocalBus {
    posted: Vec<Vec<Bid>>,
    delivering: Vec<Vec<Bid>>,
}

impl LocalBus {
    pub fn new(cells: usize) -> LocalBus {
        LocalBus { posted: vec![Vec::new(); cells], delivering: vec![Vec::new(); cells] }
    }

    /// Post a bid to its cell's bus for delivery at the next tick. A bid for a cell that does
    /// not exist is dropped: a robot outside the workspace has no bus.
    pub fn post(&mut self, bid: Bid) {
        if let Some(cell) = self.posted.get_mut(bid.cell as usize) {
            cell.push(bid);
        }
    }

    /// End the tick: what was posted becomes what is delivered, sorted by robot id.
    pub fn advance(&mut self) {
        std::mem::swap(&mut self.posted, &mut self.delivering);
        for cell in &mut self.posted {
            cell.clear();
        }
        for cell in &mut self.delivering {
            cell.sort_by_key(|b| b.robot);
        }
    }

    /// The bids delivered this tick to the members of `cell`.
    pub fn delivered(&self, cell: CellId) -> &[Bid] {
        self.delivering.get(cell.index()).map_or(&[], Vec::as_slice)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bid(robot: u32, cell: u32) -> Bid {
        Bid { tick: 0, sent_ns: 0, robot, cell, round: 0, distance: 1.0 }
    }

    #[test]
    fn bids_posted_in_one_tick_are_delivered_at_the_next_to_their_cell_only() {
        let mut bus = LocalBus::new(2);
        bus.post(bid(3, 1));
        bus.post(bid(1, 1));
        bus.post(bid(2, 0));
        bus.post(bid(9, 7)); // no such cell: dropped
        assert!(bus.delivered(CellId(1)).is_empty());
        bus.advance();
        let robots: Vec<u32> = bus.delivered(CellId(1)).iter().map(|b| b.robot).collect();
        assert_eq!(robots, vec![1, 3]);
        assert_eq!(bus.delivered(CellId(0)).len(), 1);
        bus.advance();
        assert!(bus.delivered(CellId(1)).is_empty());
    }
}
