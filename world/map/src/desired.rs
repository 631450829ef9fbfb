//! The desired distribution N-bar: built-in patterns and largest-remainder scaling.
//!
//! The paper's Fig. 4 (the three patterns for N = 500 on the 4 x 4 gyre grid) is lost from the
//! source; these are our documented reconstruction. `ring` is the 12 border cells (41 or 42
//! each), `block` the central 2 x 2 (125 each), `l-shape` the left column plus the bottom row
//! (7 cells, 71 or 72 each), `uniform` every cell. For any other N the counts are scaled with
//! largest-remainder rounding, so they always sum to N.

use serde::{Deserialize, Serialize};

use crate::map::CellMap;

/// A built-in desired pattern, defined for any grid map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pattern {
    /// The border cells of the grid.
    Ring,
    /// The central cells: the middle two columns and rows (one when the count is odd).
    Block,
    /// The left column plus the bottom row.
    LShape,
    /// Every cell equally.
    Uniform,
}

impl Pattern {
    pub const ALL: [Pattern; 4] = [Pattern::Ring, Pattern::Block, Pattern::LShape, Pattern::Uniform];

    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Pattern::Ring => "ring",
            Pattern::Block => "block",
            Pattern::LShape => "l-shape",
            Pattern::Uniform => "uniform",
        }
    }

    /// Whether the cell at (col, row) of a `cols x rows` grid is part of the pattern.
    fn includes(self, col: u32, row: u32, cols: u32, rows: u32) -> bool {
        let middle = |i: u32, n: u32| if n.is_multiple_of(2) { i + 1 == n / 2 || i == n / 2 } else { i == n / 2 };
        match self {
            Pattern::Ring => col == 0 || row == 0 || col + 1 == cols || row + 1 == rows,
            Pattern::Block => middle(col, cols) && middle(row, rows),
            Pattern::LShape => col == 0 || row == 0,
            Pattern::Uniform => true,
        }
    }
}

/// Why a desired distribution could not be formed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DesiredError {
    /// Built-in patterns are defined on grid maps only.
    #[error("the built-in pattern `{0}` needs a grid cell map")]
    NotAGrid(&'static str),
    /// An explicit list has a different length than the map has cells.
    #[error("the desired counts list has {got} entries but the map has {cells} cells")]
    WrongLength { got: usize, cells: usize },
    /// An explicit list does not sum to the number of robots.
    #[error("the desired counts sum to {sum} but the swarm has {robots} robots")]
    WrongSum { sum: u64, robots: u32 },
    /// The weights are all zero, so nothing can be scaled.
    #[error("the desired counts are all zero, so they cannot be scaled to {robots} robots")]
    AllZero { robots: u32 },
}

/// The desired count per cell for `pattern` and `robots` robots.
pub fn desired_counts(pattern: Pattern, map: &CellMap, robots: u32) -> Result<Vec<u32>, DesiredError> {
    let (cols, rows) = map.grid_dims().ok_or(DesiredError::NotAGrid(pattern.name()))?;
    let weights: Vec<u32> = (0..rows)
        .flat_map(|row| (0..cols).map(move |col| (col, row)))
        .map(|(col, row)| u32::from(pattern.includes(col, row, cols, rows)))
        .collect();
    scale_counts(&weights, robots)
}

/// Scale `weights` to integer counts summing to `robots` by largest remainder (Hamilton's
/// method): each cell gets the floor of its quota, and the robots left over go one each to
/// the largest fractional parts, ties to the lowest cell id. Exact integer arithmetic, so the
/// result is the same on every machine.
pub fn scale_counts(weights: &[u32], robots: u32) -> Result<Vec<u32>, DesiredError> {
    let total: u64 = weights.iter().map(|&w| u64::from(w)).sum();
    if total == 0 {
        return Err(DesiredError::AllZero { robots });
    }
    let n = u64::from(robots);
    let mut counts: Vec<u32> = Vec::with_capacity(weights.len());
    let mut remainders: Vec<(u64, usize)> = Vec::with_capacity(weights.len());
    for (i, &w) in weights.iter().enumerate() {
        let q = u64::from(w) * n;
        // The floor of the quota is at most `robots`, so it fits in u32.
        counts.push(u32::try_from(q / total).unwrap_or(u32::MAX));
        remainders.push((q % total, i));
    }
    let assigned: u64 = counts.iter().map(|&c| u64::from(c)).sum();
    remainders.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    for &(_, i) in remainders.iter().take((n - assigned) as usize) {
        counts[i] += 1;
    }
    Ok(counts)
}

/// Check an explicit list of counts against the map and the swarm size.
pub fn check_counts(counts: &[u32], map: &CellMap, robots: u32) -> Result<(), DesiredError> {
    if counts.len() != map.len() {
        return Err(DesiredError::WrongLength { got: counts.len(), cells: map.len() });
    }
    let sum: u64 = counts.iter().map(|&c| u64::from(c)).sum();
    if sum != u64::from(robots) {
        return Err(DesiredError::WrongSum { sum, robots });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Rect;

    fn grid() -> CellMap {
        CellMap::grid(4, 4, Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 }).expect("valid grid")
    }

    fn members(counts: &[u32]) -> Vec<usize> {
        counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, _)| i).collect()
    }

    #[test]
    fn ring_is_the_twelve_border_cells_with_41_or_42() {
        let c = desired_counts(Pattern::Ring, &grid(), 500).expect("grid");
        assert_eq!(members(&c), vec![0, 1, 2, 3, 4, 7, 8, 11, 12, 13, 14, 15]);
        assert!(members(&c).iter().all(|&i| c[i] == 41 || c[i] == 42));
        assert_eq!(c.iter().sum::<u32>(), 500);
    }

    #[test]
    fn block_is_the_central_two_by_two_with_125() {
        let c = desired_counts(Pattern::Block, &grid(), 500).expect("grid");
        assert_eq!(members(&c), vec![5, 6, 9, 10]);
        assert!(members(&c).iter().all(|&i| c[i] == 125));
    }

    #[test]
    fn l_shape_is_the_left_column_and_bottom_row_with_71_or_72() {
        let c = desired_counts(Pattern::LShape, &grid(), 500).expect("grid");
        assert_eq!(members(&c), vec![0, 1, 2, 3, 4, 8, 12]);
        assert!(members(&c).iter().all(|&i| c[i] == 71 || c[i] == 72));
        assert_eq!(c.iter().sum::<u32>(), 500);
    }

    #[test]
    fn scaled_counts_always_sum_to_the_swarm_size() {
        for pattern in Pattern::ALL {
            for robots in [0, 1, 7, 40, 199, 200, 500, 2000] {
                let c = desired_counts(pattern, &grid(), robots).expect("grid");
                assert_eq!(c.iter().sum::<u32>(), robots, "{pattern:?} at {robots}");
            }
        }
    }

    #[test]
    fn largest_remainder_gives_leftovers_to_the_largest_fractions_then_lowest_ids() {
        assert_eq!(scale_counts(&[1, 1, 1], 10).expect("weights"), vec![4, 3, 3]);
        assert_eq!(scale_counts(&[1, 2, 0, 3], 7).expect("weights"), vec![1, 2, 0, 4]);
        assert_eq!(scale_counts(&[0, 0], 3), Err(DesiredError::AllZero { robots: 3 }));
    }

    #[test]
    fn explicit_counts_must_match_the_map_and_the_swarm() {
        let map = grid();
        assert!(check_counts(&[10; 16], &map, 160).is_ok());
        assert_eq!(check_counts(&[10; 15], &map, 150), Err(DesiredError::WrongLength { got: 15, cells: 16 }));
        assert_eq!(check_counts(&[10; 16], &map, 100), Err(DesiredError::WrongSum { sum: 160, robots: 100 }));
    }
}
