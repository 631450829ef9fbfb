//! The cell buses of a run across machines: one auction per round for a cell whose members
//! are on several hosts.
//!
//! Each host's gateway holds every cell's auctioneer role on that host (`BidRelay`), so the
//! robots there publish their bids to it as they would to a cell-mate. After a tick's last
//! command the world's side gathers every host's bids, makes each cell's set of the round
//! (`round_sets`: as an auctioneer makes it) and hands each host the sets of the cells its
//! robots bid in, which its gateway publishes before the next tick's samples. Every member of
//! a cell, on whichever host, so decides on the same set: the one a single host's auctioneer
//! would have published.

use cellmap::CellId;

use crate::msg::Bid;
use crate::tick::TransportError;

/// One cell's bid set of one round: its bids sorted by robot id, one per robot.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RoundSet {
    pub cell: CellId,
    pub round: u64,
    pub bids: Vec<Bid>,
}

/// A host's cell buses as its gateway sees them.
pub trait BidRelay {
    /// Every bid this host's robots published since the last call, appended to `out`.
    fn drain_bids(&mut self, out: &mut Vec<Bid>) -> Result<(), TransportError>;
    /// Publish `sets` to this host's members of their cells.
    fn publish_sets(&mut self, sets: &[RoundSet]) -> Result<(), TransportError>;
}

/// The sets the auctioneers of `bids`' cells publish: for each cell with bids, in cell order,
/// the bids of its latest round (a bid held back by a delay fault carries an older round and
/// is left out, as an auctioneer leaves it out), sorted by robot id, a robot's first bid only.
pub fn round_sets(bids: &[Bid]) -> Vec<RoundSet> {
    let mut cells: Vec<CellId> = bids.iter().map(|b| b.cell).collect();
    cells.sort_unstable();
    cells.dedup();
    cells
        .into_iter()
        .filter_map(|cell| {
            let round = bids.iter().filter(|b| b.cell == cell).map(|b| b.round).max()?;
            let mut set: Vec<Bid> = bids.iter().filter(|b| b.cell == cell && b.round == round).copied().collect();
            // Stable: of a robot's bids (copies from a duplicate fault) the first is kept.
            set.sort_by_key(|b| b.robot);
            set.dedup_by_key(|b| b.robot);
            Some(RoundSet { cell, round, bids: set })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::RobotId;

    fn bid(robot: u32, cell: u32, round: u64, distance: f64) -> Bid {
        Bid { robot: RobotId(robot), cell: CellId(cell), tick: round * 10, round, distance }
    }

    #[test]
    fn each_cell_gets_its_latest_rounds_bids_sorted_one_per_robot() {
        // Two hosts' bids, each in the order its gateway drained them: robot 5's bid came
        // twice, robot 2's late bid of round 3 came with round 4's.
        let bids = [bid(7, 1, 4, 1.0), bid(5, 0, 4, 2.0), bid(2, 0, 3, 9.0), bid(5, 0, 4, 2.0), bid(1, 0, 4, 3.0), bid(2, 0, 4, 4.0)];
        let sets = round_sets(&bids);
        assert_eq!(
            sets,
            vec![
                RoundSet { cell: CellId(0), round: 4, bids: vec![bid(1, 0, 4, 3.0), bid(2, 0, 4, 4.0), bid(5, 0, 4, 2.0)] },
                RoundSet { cell: CellId(1), round: 4, bids: vec![bid(7, 1, 4, 1.0)] },
            ]
        );
        assert!(round_sets(&[]).is_empty());
    }
}
