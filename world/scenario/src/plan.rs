//! The baseline's plan, made before the run from the world's initial state: every robot's
//! target cell, so that each cell gets exactly N-bar_i robots and the total straight-line
//! distance to the cells' centres is least (`cellmap::assign`). Both modes make it the same
//! way from the same initial state, so their baseline runs agree too.

use cellmap::{AssignError, CellId};

use world::world::World;

/// The plan for `policy`: robot i's target cell for the baseline, nothing for the others
/// (a registered policy gets none: it plans nothing centrally).
pub fn targets(policy: &agent::Policy, world: &World, desired: &[u32]) -> Result<Vec<CellId>, AssignError> {
    match policy {
        agent::Policy::Baseline => baseline_targets(world, desired),
        agent::Policy::Auction | agent::Policy::Passive | agent::Policy::Named(_) => Ok(Vec::new()),
    }
}

/// Robot i's target cell, for the initial state of `world` and the desired counts `desired`.
pub fn baseline_targets(world: &World, desired: &[u32]) -> Result<Vec<CellId>, AssignError> {
    let map = world.map();
    let positions: Vec<cellmap::Point> = world.state().vehicles.iter().map(|v| cellmap::Point::new(v.pos[0], v.pos[1])).collect();
    let centres: Vec<cellmap::Point> = (0..map.len()).map(|c| map.centroid(CellId(c as u32))).collect();
    cellmap::assign(&positions, &centres, desired)
}
