//! Cells, their shapes and adjacency, point location and the distance to a cell's boundary.
//!
//! Cells are rectangles today (the gyre grid of Case I and II); `Shape` is an enum so polygonal
//! cells traced from FTLE ridges can be added without changing any caller. Point location uses
//! the grid's arithmetic when the map is a grid and falls back to a scan of the shapes otherwise.

use serde::{Deserialize, Serialize};

/// A position in the workspace, in the flow's length units.
pub type Point = nalgebra::Vector2<f64>;

/// Index of a cell in its map, `0..map.len()`. For a grid, `row * cols + col`, with row 0 at the
/// bottom (smallest y) and column 0 at the left (smallest x).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct CellId(pub u32);

impl CellId {
    /// The id as an index into per-cell vectors.
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl std::fmt::Display for CellId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// An axis-aligned rectangle `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }

    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }

    pub fn centre(&self) -> Point {
        Point::new(0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))
    }

    /// Closed containment: points on any edge count as inside.
    pub fn contains_closed(&self, p: Point) -> bool {
        p.x >= self.x0 && p.x <= self.x1 && p.y >= self.y0 && p.y <= self.y1
    }

    /// Signed distance to the nearest edge: positive inside, negative outside (then it is the
    /// distance to the nearest edge line, which is what ranking needs near a boundary).
    #[inline]
    fn signed_distance(&self, p: Point) -> f64 {
        (p.x - self.x0).min(self.x1 - p.x).min(p.y - self.y0).min(self.y1 - p.y)
    }
}

/// The shape of one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    Rect(Rect),
}

/// One cell of the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub id: CellId,
    pub shape: Shape,
    /// The centroid; the controller's "away from the centroid" direction is taken from it.
    pub centroid: Point,
}

/// How a map was built, kept for fast point location.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct Grid {
    cols: u32,
    rows: u32,
    /// Columns and rows per unit of length, so that `locate` estimates a point's cell with
    /// two multiplications instead of two divisions (it corrects the estimate against the
    /// cells' own edges either way). Zero in a map read back from its serialised form, which
    /// then divides.
    #[serde(skip)]
    per_unit: [f64; 2],
}

impl PartialEq for Grid {
    fn eq(&self, other: &Grid) -> bool {
        (self.cols, self.rows) == (other.cols, other.rows)
    }
}

/// The workspace's cells and their adjacency graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellMap {
    bounds: Rect,
    cells: Vec<Cell>,
    neighbours: Vec<Vec<CellId>>,
    grid: Option<Grid>,
    /// For a map of some cells of a grid: the whole grid, and each grid cell's id here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    subset: Option<Box<Subset>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Subset {
    full: CellMap,
    to_kept: Vec<Option<CellId>>,
}

/// Why a cell map could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    /// The grid has no columns or no rows.
    #[error("a cell grid needs at least one column and one row (got {cols} x {rows})")]
    EmptyGrid { cols: u32, rows: u32 },
    /// More cells than a `CellId` can number.
    #[error("a {cols} x {rows} grid has more cells than can be numbered (at most 2^32 - 1)")]
    TooManyCells { cols: u32, rows: u32 },
    /// The workspace rectangle has no area or a non-finite corner.
    #[error("the workspace [{x0}, {x1}] x [{y0}, {y1}] must be finite with x1 > x0 and y1 > y0")]
    BadBounds { x0: f64, y0: f64, x1: f64, y1: f64 },
    /// A kept cell is not in the grid, or is listed twice, or none is.
    #[error("the workspace cells {keep:?} must be distinct cells of the {cols} x {rows} grid (0..{}), at least one", cols * rows)]
    BadSubset { keep: Vec<u32>, cols: u32, rows: u32 },
}

impl CellMap {
    /// A `cols x rows` grid of equal rectangles over `bounds`, adjacent by 4-neighbourhood (the
    /// tessellation of the paper's Fig. 2a, one cell per gyre).
    pub fn grid(cols: u32, rows: u32, bounds: Rect) -> Result<CellMap, MapError> {
        if cols == 0 || rows == 0 {
            return Err(MapError::EmptyGrid { cols, rows });
        }
        if cols.checked_mul(rows).is_none() {
            return Err(MapError::TooManyCells { cols, rows });
        }
        let finite = [bounds.x0, bounds.y0, bounds.x1, bounds.y1].iter().all(|v| v.is_finite());
        if !finite || bounds.x1 <= bounds.x0 || bounds.y1 <= bounds.y0 {
            let Rect { x0, y0, x1, y1 } = bounds;
            return Err(MapError::BadBounds { x0, y0, x1, y1 });
        }
        let w = bounds.width() / f64::from(cols);
        let h = bounds.height() / f64::from(rows);
        let mut cells = Vec::with_capacity((cols * rows) as usize);
        let mut neighbours = Vec::with_capacity(cells.capacity());
        for row in 0..rows {
            for col in 0..cols {
                let id = CellId(row * cols + col);
                // Edges are computed from the bounds, not by accumulating widths, so shared
                // edges of neighbouring cells are the same floating-point number.
                let rect = Rect {
                    x0: bounds.x0 + w * f64::from(col),
                    y0: bounds.y0 + h * f64::from(row),
                    x1: if col + 1 == cols { bounds.x1 } else { bounds.x0 + w * f64::from(col + 1) },
                    y1: if row + 1 == rows { bounds.y1 } else { bounds.y0 + h * f64::from(row + 1) },
                };
                cells.push(Cell { id, shape: Shape::Rect(rect), centroid: rect.centre() });
                let mut near = Vec::with_capacity(4);
                if row > 0 {
                    near.push(CellId(id.0 - cols));
                }
                if col > 0 {
                    near.push(CellId(id.0 - 1));
                }
                if col + 1 < cols {
                    near.push(CellId(id.0 + 1));
                }
                if row + 1 < rows {
                    near.push(CellId(id.0 + cols));
                }
                neighbours.push(near);
            }
        }
        let per_unit = [f64::from(cols) / bounds.width(), f64::from(rows) / bounds.height()];
        Ok(CellMap { bounds, cells, neighbours, grid: Some(Grid { cols, rows, per_unit }), subset: None })
    }

    /// Only the cells `keep` of a `cols x rows` grid over `bounds` (the paper's Case III: two
    /// centre cells of twelve), numbered 0.. in ascending order of their grid number, with the
    /// grid's adjacency among them. The rest of the grid is outside: `locate` gives None
    /// there, as outside the bounds. `bounds` stays the whole grid's (the walls).
    pub fn grid_subset(cols: u32, rows: u32, bounds: Rect, keep: &[u32]) -> Result<CellMap, MapError> {
        let full = CellMap::grid(cols, rows, bounds)?;
        let mut sorted = keep.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        let total = u64::from(cols) * u64::from(rows);
        if sorted.is_empty() || sorted.len() != keep.len() || sorted.iter().any(|&c| u64::from(c) >= total) {
            return Err(MapError::BadSubset { keep: keep.to_vec(), cols, rows });
        }
        let mut to_kept = vec![None; full.cells.len()];
        for (k, &c) in sorted.iter().enumerate() {
            to_kept[c as usize] = Some(CellId(k as u32));
        }
        let cells = sorted.iter().enumerate().map(|(k, &c)| Cell { id: CellId(k as u32), ..full.cells[c as usize].clone() }).collect();
        let neighbours = sorted.iter().map(|&c| full.neighbours[c as usize].iter().filter_map(|n| to_kept[n.index()]).collect()).collect();
        Ok(CellMap { bounds, cells, neighbours, grid: None, subset: Some(Box::new(Subset { full, to_kept })) })
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// A map always has at least one cell; provided for API completeness.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The workspace rectangle.
    pub fn bounds(&self) -> Rect {
        self.bounds
    }

    /// Grid dimensions `(cols, rows)` if this map is a regular grid.
    pub fn grid_dims(&self) -> Option<(u32, u32)> {
        self.grid.map(|g| (g.cols, g.rows))
    }

    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    pub fn cell(&self, id: CellId) -> &Cell {
        &self.cells[id.index()]
    }

    pub fn centroid(&self, id: CellId) -> Point {
        self.cells[id.index()].centroid
    }

    /// The cells sharing a boundary with `id` (edges of the graph G).
    pub fn neighbours(&self, id: CellId) -> &[CellId] {
        &self.neighbours[id.index()]
    }

    /// The cell containing `p`, or `None` outside the workspace (or for a non-finite point).
    ///
    /// Cells are half-open `[x0, x1) x [y0, y1)`, so a point on a shared edge belongs to the
    /// cell on its right or above; the workspace's own top and right edges belong to the last
    /// row and column, so the closed workspace is covered exactly once.
    pub fn locate(&self, p: Point) -> Option<CellId> {
        if let Some(sub) = &self.subset {
            return sub.full.locate(p).and_then(|c| sub.to_kept[c.index()]);
        }
        if !self.bounds.contains_closed(p) {
            return None;
        }
        match self.grid {
            Some(Grid { cols, rows, per_unit }) => {
                // Non-negative inside the bounds, so truncation is the floor (`floor` is a
                // libm call on baseline x86-64).
                let (fx, fy) = if per_unit[0] > 0.0 && per_unit[1] > 0.0 {
                    ((p.x - self.bounds.x0) * per_unit[0], (p.y - self.bounds.y0) * per_unit[1])
                } else {
                    (
                        (p.x - self.bounds.x0) / self.bounds.width() * f64::from(cols),
                        (p.y - self.bounds.y0) / self.bounds.height() * f64::from(rows),
                    )
                };
                let mut col = (fx as u32).min(cols - 1);
                let mut row = (fy as u32).min(rows - 1);
                // The division above may round across an edge; the cell rectangles are the
                // truth, so step to the neighbour when it disagrees.
                let rect = |c: u32, r: u32| match self.cells[(r * cols + c) as usize].shape {
                    Shape::Rect(rect) => rect,
                };
                if p.x < rect(col, row).x0 && col > 0 {
                    col -= 1;
                } else if p.x >= rect(col, row).x1 && col + 1 < cols {
                    col += 1;
                }
                if p.y < rect(col, row).y0 && row > 0 {
                    row -= 1;
                } else if p.y >= rect(col, row).y1 && row + 1 < rows {
                    row += 1;
                }
                Some(CellId(row * cols + col))
            }
            None => self.cells.iter().find(|c| c.contains(p)).map(|c| c.id),
        }
    }

    /// `locate(p)` for a point that is probably still in cell `last` (where a robot was a
    /// tick ago): the same answer, found with four comparisons when `p` is inside `last`'s
    /// half-open rectangle (the cell `locate` gives it, as cells of a grid tile the workspace
    /// half-open), else by `locate`. Every robot and the world locate every tick, and nearly
    /// always nothing moved across an edge.
    #[inline]
    pub fn locate_from(&self, p: Point, last: Option<CellId>) -> Option<CellId> {
        if let Some(c) = last
            && (self.grid.is_some() || self.subset.is_some())
            && let Some(Cell { shape: Shape::Rect(r), .. }) = self.cells.get(c.index())
            && r.x0 <= p.x
            && p.x < r.x1
            && r.y0 <= p.y
            && p.y < r.y1
        {
            return Some(c);
        }
        self.locate(p)
    }

    /// The distance from `p` to the boundary of cell `id`: positive inside the cell, zero on
    /// it, negative outside. The paper's d(q_k, dV_i), used to rank bids and for d_min.
    #[inline]
    pub fn distance_to_boundary(&self, p: Point, id: CellId) -> f64 {
        match &self.cells[id.index()].shape {
            Shape::Rect(rect) => rect.signed_distance(p),
        }
    }
}

impl Cell {
    fn contains(&self, p: Point) -> bool {
        match &self.shape {
            Shape::Rect(r) => r.contains_closed(p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn four_by_four() -> CellMap {
        CellMap::grid(4, 4, Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 }).expect("valid grid")
    }

    #[test]
    fn grid_cells_are_numbered_row_major_from_the_bottom_left() {
        let map = four_by_four();
        assert_eq!(map.len(), 16);
        assert_eq!(map.locate(Point::new(10.0, 10.0)), Some(CellId(0)));
        assert_eq!(map.locate(Point::new(70.0, 10.0)), Some(CellId(3)));
        assert_eq!(map.locate(Point::new(10.0, 30.0)), Some(CellId(4)));
        assert_eq!(map.locate(Point::new(79.0, 79.0)), Some(CellId(15)));
        assert_eq!(map.centroid(CellId(5)), Point::new(30.0, 30.0));
    }

    #[test]
    fn locate_agrees_with_the_cells_own_rectangles_everywhere() {
        // Edges that are not representable (thirds, sevenths) and points on and next to them.
        for (cols, rows, bounds) in [
            (4, 4, Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 }),
            (3, 7, Rect { x0: -1.0, y0: 0.1, x1: 1.0, y1: 0.4 }),
            (13, 5, Rect { x0: 0.3, y0: -7.7, x1: 9.1, y1: 2.2 }),
        ] {
            let map = CellMap::grid(cols, rows, bounds).expect("grid");
            let slow = CellMap { grid: map.grid.map(|g| Grid { per_unit: [0.0; 2], ..g }), ..map.clone() };
            let mut xs: Vec<f64> = Vec::new();
            let mut ys: Vec<f64> = Vec::new();
            for c in &map.cells {
                let Shape::Rect(r) = c.shape;
                let near = |v: f64| [v, v.next_down(), v.next_up(), v + 1e-9, v - 1e-9];
                xs.extend(near(r.x0).into_iter().chain(near(r.x1)));
                ys.extend(near(r.y0).into_iter().chain(near(r.y1)));
            }
            xs.extend((0..50).map(|k| bounds.x0 + bounds.width() * f64::from(k) / 49.0));
            ys.extend((0..50).map(|k| bounds.y0 + bounds.height() * f64::from(k) / 49.0));
            for &x in &xs {
                for &y in &ys {
                    let p = Point::new(x, y);
                    // Half-open cells, closed at the workspace's own top and right edges.
                    let holds = |c: &&Cell| {
                        let Shape::Rect(r) = c.shape;
                        let xin = (r.x0..r.x1).contains(&x) || (x == r.x1 && r.x1 == bounds.x1);
                        let yin = (r.y0..r.y1).contains(&y) || (y == r.y1 && r.y1 == bounds.y1);
                        xin && yin
                    };
                    let truth = map.cells.iter().find(holds).map(|c| c.id);
                    let located = map.locate(p);
                    assert_eq!(located, truth, "{p:?}");
                    assert_eq!(slow.locate(p), located, "{p:?}: the dividing path agrees");
                    let hints = map.cells.iter().map(|c| Some(c.id)).chain([None, Some(CellId(u32::MAX))]);
                    for hint in hints {
                        assert_eq!(map.locate_from(p, hint), located, "{p:?} from {hint:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn points_on_shared_edges_belong_to_the_cell_right_or_above() {
        let map = four_by_four();
        assert_eq!(map.locate(Point::new(20.0, 10.0)), Some(CellId(1)));
        assert_eq!(map.locate(Point::new(10.0, 20.0)), Some(CellId(4)));
        assert_eq!(map.locate(Point::new(20.0, 20.0)), Some(CellId(5)));
    }

    #[test]
    fn the_closed_workspace_is_covered_and_nothing_outside_it() {
        let map = four_by_four();
        assert_eq!(map.locate(Point::new(0.0, 0.0)), Some(CellId(0)));
        assert_eq!(map.locate(Point::new(80.0, 80.0)), Some(CellId(15)));
        assert_eq!(map.locate(Point::new(80.0, 0.0)), Some(CellId(3)));
        assert_eq!(map.locate(Point::new(-1e-12, 5.0)), None);
        assert_eq!(map.locate(Point::new(5.0, 80.000001)), None);
        assert_eq!(map.locate(Point::new(f64::NAN, 5.0)), None);
    }

    #[test]
    fn boundary_distance_at_centre_edges_and_corners() {
        let map = four_by_four();
        let c = CellId(5); // [20, 40) x [20, 40)
        assert_eq!(map.distance_to_boundary(Point::new(30.0, 30.0), c), 10.0);
        assert_eq!(map.distance_to_boundary(Point::new(21.0, 30.0), c), 1.0);
        assert_eq!(map.distance_to_boundary(Point::new(30.0, 39.5), c), 0.5);
        assert_eq!(map.distance_to_boundary(Point::new(20.0, 20.0), c), 0.0);
        assert_eq!(map.distance_to_boundary(Point::new(22.0, 23.0), c), 2.0);
        assert_eq!(map.distance_to_boundary(Point::new(18.0, 30.0), c), -2.0);
    }

    #[test]
    fn adjacency_is_the_four_neighbourhood() {
        let map = four_by_four();
        assert_eq!(map.neighbours(CellId(0)), &[CellId(1), CellId(4)]);
        assert_eq!(map.neighbours(CellId(5)), &[CellId(1), CellId(4), CellId(6), CellId(9)]);
        assert_eq!(map.neighbours(CellId(15)), &[CellId(11), CellId(14)]);
        // Undirected: every edge appears from both ends.
        for cell in map.cells() {
            for &n in map.neighbours(cell.id) {
                assert!(map.neighbours(n).contains(&cell.id));
            }
        }
    }

    #[test]
    fn a_degenerate_grid_is_an_error() {
        let b = Rect { x0: 0.0, y0: 0.0, x1: 1.0, y1: 1.0 };
        assert!(matches!(CellMap::grid(0, 4, b), Err(MapError::EmptyGrid { .. })));
        assert!(matches!(CellMap::grid(100_000, 100_000, b), Err(MapError::TooManyCells { .. })));
        let flat = Rect { x0: 0.0, y0: 0.0, x1: 1.0, y1: 0.0 };
        assert!(matches!(CellMap::grid(2, 2, flat), Err(MapError::BadBounds { .. })));
    }

    #[test]
    fn a_subset_of_a_grid_keeps_its_cells_renumbered_and_the_rest_is_outside() {
        let bounds = Rect { x0: 0.0, y0: 0.0, x1: 0.6, y1: 0.6 };
        let map = CellMap::grid_subset(3, 4, bounds, &[7, 4]).expect("subset");
        assert_eq!(map.len(), 2);
        assert_eq!(map.bounds(), bounds);
        let full = CellMap::grid(3, 4, bounds).expect("grid");
        assert_eq!(map.cell(CellId(0)).shape, full.cell(CellId(4)).shape, "ascending grid order");
        assert_eq!(map.cell(CellId(1)).shape, full.cell(CellId(7)).shape);
        assert_eq!(map.neighbours(CellId(0)), &[CellId(1)]);
        assert_eq!(map.neighbours(CellId(1)), &[CellId(0)]);
        assert_eq!(map.locate(Point::new(0.3, 0.2)), Some(CellId(0)));
        assert_eq!(map.locate(Point::new(0.3, 0.4)), Some(CellId(1)));
        assert_eq!(map.locate(Point::new(0.3, 0.3)), Some(CellId(1)), "a shared edge belongs to the cell above");
        assert_eq!(map.locate(Point::new(0.1, 0.2)), None, "an outer cell is outside");
        assert_eq!(map.locate(Point::new(0.7, 0.2)), None);
        assert!((map.distance_to_boundary(Point::new(0.3, 0.2), CellId(0)) - 0.05).abs() < 1e-12);
        for (x, y) in [(0.3, 0.2), (0.3, 0.4), (0.3, 0.3), (0.1, 0.2), (0.7, 0.2), (0.2, 0.15), (0.4, 0.45)] {
            let p = Point::new(x, y);
            for hint in [None, Some(CellId(0)), Some(CellId(1)), Some(CellId(2))] {
                assert_eq!(map.locate_from(p, hint), map.locate(p), "{p:?} from {hint:?}");
            }
        }
        assert_eq!(map.grid_dims(), None, "not a whole grid: patterns do not apply");
        for bad in [&[][..], &[4, 4], &[12]] {
            assert!(matches!(CellMap::grid_subset(3, 4, bounds, bad), Err(MapError::BadSubset { .. })), "{bad:?}");
        }
    }
}
