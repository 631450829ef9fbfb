//! The baseline's plan, made before the run from the world's initial state: every robot's
//! target cell, so that each cell gets exactly N-bar_i robots and the total straight-line
//! distance to the cells' centres is least (`cellmap::assign`). Both modes make it the same
//! way from the same initial state, so their baseline runs agree too.

use cellmap::{AssignError, CellId};

use world::world::World;

/// The plan for `scenario`: robot i's target cell for the baseline when some robot runs it
/// (planned for the whole swarm, as if every robot did; each baseline robot takes its own),
/// nothing otherwise (a registered policy gets none: it plans nothing centrally).
pub fn targets(scenario: &crate::Scenario, world: &World, desired: &[u32]) -> Result<Vec<CellId>, AssignError> {
    if scenario.policies().any(|p| p == agent::Policy::Baseline) { baseline_targets(world, desired) } else { Ok(Vec::new()) }
}

/// Robot i's target cell, for the initial state of `world` and the desired counts `desired`.
pub fn baseline_targets(world: &World, desired: &[u32]) -> Result<Vec<CellId>, AssignError> {
    let map = world.map();
    let positions: Vec<cellmap::Point> = world.state().vehicles.iter().map(|v| cellmap::Point::new(v.pos[0], v.pos[1])).collect();
    let centres: Vec<cellmap::Point> = (0..map.len()).map(|c| map.centroid(CellId(c as u32))).collect();
    cellmap::assign(&positions, &centres, desired)
}
