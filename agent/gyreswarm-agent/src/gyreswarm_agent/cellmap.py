"""The cell map a robot knows before the run: the grid of the spec (`cols` x `rows` over
`bounds`, or some of its cells), with `locate`, `locate_from`, `distance_to_boundary` and
`centroid` computed as `world/map/src/map.rs` computes them, operation for operation, so
that the same doubles give the same bits.
"""

_U32_MAX = (1 << 32) - 1


def rmin(a, b):
    """Rust's `f64::min`: the smaller, and the other one where one is NaN."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a < b else b


def _trunc_u32(x):
    """Rust's `x as u32`: truncation, saturating, NaN to 0."""
    if x != x or x <= 0.0:
        return 0
    if x >= 4294967296.0:
        return _U32_MAX
    return int(x)


class Rect:
    """`[x0, x1) x [y0, y1)`."""

    __slots__ = ("x0", "y0", "x1", "y1")

    def __init__(self, x0, y0, x1, y1):
        self.x0, self.y0, self.x1, self.y1 = x0, y0, x1, y1

    def width(self):
        return self.x1 - self.x0

    def height(self):
        return self.y1 - self.y0

    def centre(self):
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def contains_closed(self, x, y):
        return x >= self.x0 and x <= self.x1 and y >= self.y0 and y <= self.y1

    def signed_distance(self, x, y):
        return rmin(rmin(rmin(x - self.x0, self.x1 - x), y - self.y0), self.y1 - y)


class CellMap:
    """A grid of equal rectangles, or the kept cells of one (numbered 0.. in ascending order
    of their grid number; the rest of the grid is outside)."""

    def __init__(self, cols, rows, bounds, keep=None):
        if cols == 0 or rows == 0:
            raise ValueError(f"a cell grid needs at least one column and one row (got {cols} x {rows})")
        self.cols, self.rows, self.bounds = cols, rows, bounds
        w = bounds.width() / float(cols)
        h = bounds.height() / float(rows)
        self.rects = []
        for row in range(rows):
            for col in range(cols):
                self.rects.append(
                    Rect(
                        bounds.x0 + w * float(col),
                        bounds.y0 + h * float(row),
                        bounds.x1 if col + 1 == cols else bounds.x0 + w * float(col + 1),
                        bounds.y1 if row + 1 == rows else bounds.y0 + h * float(row + 1),
                    )
                )
        self.per_unit = (float(cols) / bounds.width(), float(rows) / bounds.height())
        self.to_kept = None
        if keep is not None:
            kept = sorted(set(keep))
            if not kept or len(kept) != len(keep) or kept[-1] >= cols * rows:
                raise ValueError(f"the workspace cells {keep} must be distinct cells of the {cols} x {rows} grid")
            self.to_kept = [None] * len(self.rects)
            for k, c in enumerate(kept):
                self.to_kept[c] = k
            self.grid_rects = self.rects
            self.rects = [self.grid_rects[c] for c in kept]
        self.centroids = [r.centre() for r in self.rects]

    def __len__(self):
        return len(self.rects)

    def centroid(self, cell):
        return self.centroids[cell]

    def _locate_grid(self, x, y):
        b = self.bounds
        if not b.contains_closed(x, y):
            return None
        cols, rows = self.cols, self.rows
        rects = self.grid_rects if self.to_kept is not None else self.rects
        fx, fy = (x - b.x0) * self.per_unit[0], (y - b.y0) * self.per_unit[1]
        col = min(_trunc_u32(fx), cols - 1)
        row = min(_trunc_u32(fy), rows - 1)
        r = rects[row * cols + col]
        if x < r.x0 and col > 0:
            col -= 1
        elif x >= r.x1 and col + 1 < cols:
            col += 1
        r = rects[row * cols + col]
        if y < r.y0 and row > 0:
            row -= 1
        elif y >= r.y1 and row + 1 < rows:
            row += 1
        return row * cols + col

    def locate(self, x, y):
        """The cell holding (x, y), or None outside the workspace."""
        c = self._locate_grid(x, y)
        if c is None or self.to_kept is None:
            return c
        return self.to_kept[c]

    def locate_from(self, x, y, last):
        """`locate`, first trying `last` (where the robot was a tick ago)."""
        if last is not None and last < len(self.rects):
            r = self.rects[last]
            if r.x0 <= x and x < r.x1 and r.y0 <= y and y < r.y1:
                return last
        return self.locate(x, y)

    def distance_to_boundary(self, x, y, cell):
        """Positive inside the cell, zero on its boundary, negative outside."""
        return self.rects[cell].signed_distance(x, y)


def from_spec(spec):
    """The cell map of an agent spec (its `cols`, `rows`, `bounds` and `cells`)."""
    b = spec["bounds"]
    return CellMap(spec["cols"], spec["rows"], Rect(b["x0"], b["y0"], b["x1"], b["y1"]), spec.get("cells"))
