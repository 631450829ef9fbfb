//! A flow given as data: velocity (u, v) on a regular grid, one or many frames at given times,
//! as a PIV system or an ocean model delivers it.
//!
//! - **In space**, bilinear between the four grid nodes around a point. Nodes need not be
//!   evenly spaced, only strictly increasing along each axis.
//! - **Outside the grid** (beyond the outermost nodes), `Outside::Zero` gives still water and
//!   `Outside::Clamp` the velocity at the nearest point of the grid's edge.
//! - **In time**, linear between the two frames around `t`. Before the first frame the first
//!   holds. After the last, `After::Hold` keeps the last frame and `After::Loop` repeats the
//!   record as a periodic flow of period `last - first + one frame step` (so the last frame
//!   is followed by the first one frame step later, as a record of a periodic flow is taken).
//! - **Units**: positions in metres, velocities in metres per second, times in seconds, with
//!   x to the east (right) and y to the north (up). Readers convert to these (`piv`).
//!
//! Every velocity must be finite: readers fill missing vectors (flagged, NaN, fill values)
//! from their neighbours and report how many, so nothing non-finite ever reaches a robot.

use cellmap::{Point, Rect};

use crate::Flow;

/// What the flow is outside the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outside {
    /// Still water.
    #[default]
    Zero,
    /// The velocity at the nearest point of the grid's edge.
    Clamp,
}

/// What the flow is after the last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum After {
    /// The last frame holds.
    #[default]
    Hold,
    /// The record repeats as a periodic flow.
    Loop,
}

/// One frame: u and v at every node, row by row from the lowest y (index `j * nx + i` for
/// node (x[i], y[j])).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub t: f64,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
}

/// Why a grid cannot be a flow.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("the grid needs at least 2 nodes along each axis (it has {nx} x {ny})")]
    TooSmall { nx: usize, ny: usize },
    #[error("the {axis} coordinates are not strictly increasing (at index {index}: {value} after {previous})")]
    NotMonotone { axis: &'static str, index: usize, previous: f64, value: f64 },
    #[error("the {axis} coordinate at index {index} is not finite ({value})")]
    NonFiniteCoordinate { axis: &'static str, index: usize, value: f64 },
    #[error("the record has no frames")]
    NoFrames,
    #[error("frame {frame} has {got} values of {component} where the {nx} x {ny} grid needs {}", nx * ny)]
    Shape { frame: usize, component: &'static str, got: usize, nx: usize, ny: usize },
    #[error("frame {frame}'s time {t} does not come after frame {}'s ({previous})", frame - 1)]
    TimesNotIncreasing { frame: usize, t: f64, previous: f64 },
    #[error("frame {frame} has a non-finite {component} at node ({i}, {j}); fill missing vectors before building the flow")]
    NonFinite { frame: usize, component: &'static str, i: usize, j: usize },
}

/// A gridded flow (see the module's documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct GriddedFlow {
    x: Vec<f64>,
    y: Vec<f64>,
    frames: Vec<Frame>,
    outside: Outside,
    after: After,
    /// The period of a looped record.
    period: f64,
}

impl GriddedFlow {
    pub fn new(x: Vec<f64>, y: Vec<f64>, frames: Vec<Frame>, outside: Outside, after: After) -> Result<GriddedFlow, GridError> {
        let (nx, ny) = (x.len(), y.len());
        if nx < 2 || ny < 2 {
            return Err(GridError::TooSmall { nx, ny });
        }
        for (axis, c) in [("x", &x), ("y", &y)] {
            for (index, &value) in c.iter().enumerate() {
                if !value.is_finite() {
                    return Err(GridError::NonFiniteCoordinate { axis, index, value });
                }
                if index > 0 && value <= c[index - 1] {
                    return Err(GridError::NotMonotone { axis, index, previous: c[index - 1], value });
                }
            }
        }
        if frames.is_empty() {
            return Err(GridError::NoFrames);
        }
        for (k, f) in frames.iter().enumerate() {
            for (component, values) in [("u", &f.u), ("v", &f.v)] {
                if values.len() != nx * ny {
                    return Err(GridError::Shape { frame: k, component, got: values.len(), nx, ny });
                }
                if let Some(n) = values.iter().position(|v| !v.is_finite()) {
                    return Err(GridError::NonFinite { frame: k, component, i: n % nx, j: n / nx });
                }
            }
            if k > 0 && f.t.partial_cmp(&frames[k - 1].t) != Some(std::cmp::Ordering::Greater) {
                return Err(GridError::TimesNotIncreasing { frame: k, t: f.t, previous: frames[k - 1].t });
            }
        }
        let first = frames[0].t;
        let last = frames[frames.len() - 1].t;
        let step = if frames.len() > 1 { (last - first) / (frames.len() - 1) as f64 } else { 1.0 };
        Ok(GriddedFlow { x, y, frames, outside, after, period: last - first + step })
    }

    pub fn x(&self) -> &[f64] {
        &self.x
    }

    pub fn y(&self) -> &[f64] {
        &self.y
    }

    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The temporal mean of the record: one frame at the first frame's time (the paper's
    /// Case III takes its cells from the FTLE of this).
    pub fn mean(&self) -> GriddedFlow {
        let n = self.x.len() * self.y.len();
        let k = self.frames.len() as f64;
        let mut u = vec![0.0; n];
        let mut v = vec![0.0; n];
        for f in &self.frames {
            for i in 0..n {
                u[i] += f.u[i] / k;
                v[i] += f.v[i] / k;
            }
        }
        let frames = vec![Frame { t: self.frames[0].t, u, v }];
        // Built field by field: cloning `self` would copy every frame only to drop them.
        GriddedFlow { x: self.x.clone(), y: self.y.clone(), frames, outside: self.outside, after: self.after, period: self.period }
    }

    /// The index i of the grid interval [c[i], c[i+1]] holding `p` and the fraction along it;
    /// None outside [c[0], c[last]].
    fn locate(c: &[f64], p: f64) -> Option<(usize, f64)> {
        let last = c.len() - 1;
        if !(p >= c[0] && p <= c[last]) {
            return None;
        }
        // The first node above p, minus one; p == c[last] falls in the last interval.
        let i = c.partition_point(|&v| v <= p).saturating_sub(1).min(last - 1);
        Some((i, (p - c[i]) / (c[i + 1] - c[i])))
    }

    /// Bilinear (u, v) of frame `f` at a point inside the grid.
    fn at(&self, f: &Frame, (i, fx): (usize, f64), (j, fy): (usize, f64)) -> Point {
        let nx = self.x.len();
        let k = j * nx + i;
        let mix = |a: &[f64]| {
            let bottom = a[k] * (1.0 - fx) + a[k + 1] * fx;
            let top = a[k + nx] * (1.0 - fx) + a[k + nx + 1] * fx;
            bottom * (1.0 - fy) + top * fy
        };
        Point::new(mix(&f.u), mix(&f.v))
    }

    /// The two frames around `t` and the weight of the second.
    fn bracket(&self, t: f64) -> (&Frame, &Frame, f64) {
        let first = self.frames[0].t;
        let last = self.frames[self.frames.len() - 1].t;
        let t = match self.after {
            After::Loop if t > last || t < first => first + (t - first).rem_euclid(self.period),
            _ => t,
        };
        if self.frames.len() == 1 || t <= first {
            return (&self.frames[0], &self.frames[0], 0.0);
        }
        if t >= last {
            let end = &self.frames[self.frames.len() - 1];
            return match self.after {
                // Between the last frame and the first one period on.
                After::Loop => {
                    let w = (t - last) / (self.period - (last - first));
                    (end, &self.frames[0], w.clamp(0.0, 1.0))
                }
                After::Hold => (end, end, 0.0),
            };
        }
        let k = self.frames.partition_point(|f| f.t <= t).clamp(1, self.frames.len() - 1);
        let (a, b) = (&self.frames[k - 1], &self.frames[k]);
        (a, b, (t - a.t) / (b.t - a.t))
    }
}

impl Flow for GriddedFlow {
    fn velocity(&self, p: Point, t: f64) -> Point {
        let (cx, cy) = match (Self::locate(&self.x, p.x), Self::locate(&self.y, p.y)) {
            (Some(cx), Some(cy)) => (cx, cy),
            _ => match self.outside {
                Outside::Zero => return Point::zeros(),
                Outside::Clamp => {
                    let clamp = |c: &[f64], v: f64| Self::locate(c, v.clamp(c[0], c[c.len() - 1])).unwrap_or((0, 0.0));
                    (clamp(&self.x, p.x), clamp(&self.y, p.y))
                }
            },
        };
        let (a, b, w) = self.bracket(t);
        let va = self.at(a, cx, cy);
        if w == 0.0 {
            return va;
        }
        va * (1.0 - w) + self.at(b, cx, cy) * w
    }

    fn bounds(&self) -> Rect {
        Rect { x0: self.x[0], y0: self.y[0], x1: self.x[self.x.len() - 1], y1: self.y[self.y.len() - 1] }
    }
}

impl Flow for std::sync::Arc<GriddedFlow> {
    fn velocity(&self, p: Point, t: f64) -> Point {
        self.as_ref().velocity(p, t)
    }

    fn bounds(&self) -> Rect {
        self.as_ref().bounds()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid with uneven spacing and a frame of the linear field u = a + b x + c y,
    /// v = d - x + 2 y (scaled by `k`) at time `t`.
    fn linear(t: f64, k: f64) -> (Vec<f64>, Vec<f64>, Frame) {
        let x = vec![0.0, 0.5, 1.5, 3.0];
        let y = vec![-1.0, 0.0, 2.0];
        let mut u = Vec::new();
        let mut v = Vec::new();
        for &yj in &y {
            for &xi in &x {
                u.push(k * (0.3 + 2.0 * xi - 0.7 * yj));
                v.push(k * (1.0 - xi + 2.0 * yj));
            }
        }
        (x, y, Frame { t, u, v })
    }

    fn close(a: Point, b: Point) -> bool {
        (a - b).norm() <= 1e-12 * (1.0 + b.norm())
    }

    #[test]
    fn interpolation_is_exact_on_linear_fields_and_at_nodes() {
        let (x, y, f) = linear(0.0, 1.0);
        let g = GriddedFlow::new(x.clone(), y.clone(), vec![f.clone()], Outside::Zero, After::Hold).expect("grid");
        for (j, &yj) in y.iter().enumerate() {
            for (i, &xi) in x.iter().enumerate() {
                let k = j * x.len() + i;
                assert_eq!(g.velocity(Point::new(xi, yj), 0.0), Point::new(f.u[k], f.v[k]), "node ({i}, {j})");
            }
        }
        // Bilinear interpolation reproduces any field linear in x and y exactly.
        for &(px, py) in &[(0.2, -0.4), (1.0, 1.0), (2.9, 1.99), (0.5, 0.0), (3.0, 2.0)] {
            let want = Point::new(0.3 + 2.0 * px - 0.7 * py, 1.0 - px + 2.0 * py);
            assert!(close(g.velocity(Point::new(px, py), 0.0), want), "({px}, {py})");
        }
        assert_eq!(g.bounds(), Rect { x0: 0.0, y0: -1.0, x1: 3.0, y1: 2.0 });
    }

    #[test]
    fn outside_the_grid_the_water_is_still_or_the_edge_holds() {
        let (x, y, f) = linear(0.0, 1.0);
        let zero = GriddedFlow::new(x.clone(), y.clone(), vec![f.clone()], Outside::Zero, After::Hold).expect("grid");
        let clamp = GriddedFlow::new(x, y, vec![f], Outside::Clamp, After::Hold).expect("grid");
        assert_eq!(zero.velocity(Point::new(3.5, 1.0), 0.0), Point::zeros());
        assert_eq!(zero.velocity(Point::new(1.0, -1.01), 0.0), Point::zeros());
        assert_eq!(clamp.velocity(Point::new(3.5, 1.0), 0.0), clamp.velocity(Point::new(3.0, 1.0), 0.0));
        assert_eq!(clamp.velocity(Point::new(-7.0, 9.0), 0.0), clamp.velocity(Point::new(0.0, 2.0), 0.0));
    }

    #[test]
    fn time_interpolates_between_frames_then_holds_or_loops() {
        let (x, y, a) = linear(10.0, 1.0);
        let (_, _, b) = linear(12.0, 3.0);
        let (_, _, c) = linear(14.0, -1.0);
        let p = Point::new(1.0, 0.5);
        let base = Point::new(0.3 + 2.0 - 0.35, 1.0 - 1.0 + 1.0);
        let hold = GriddedFlow::new(x.clone(), y.clone(), vec![a.clone(), b.clone(), c.clone()], Outside::Zero, After::Hold).expect("grid");
        assert!(close(hold.velocity(p, 10.0), base));
        assert!(close(hold.velocity(p, 11.0), base * 2.0), "halfway from k = 1 to k = 3");
        assert!(close(hold.velocity(p, 12.5), base * 2.0), "a quarter from k = 3 to k = -1");
        assert!(close(hold.velocity(p, 5.0), base), "before the record: the first frame");
        assert!(close(hold.velocity(p, 100.0), -base), "after it: the last frame holds");
        // Looped: period 14 - 10 + 2 = 6; t = 15 is halfway from the last frame back to the first.
        let looped = GriddedFlow::new(x, y, vec![a, b, c], Outside::Zero, After::Loop).expect("grid");
        assert!(close(looped.velocity(p, 15.0), Point::zeros()), "halfway between k = -1 and k = 1");
        assert!(close(looped.velocity(p, 17.0), looped.velocity(p, 11.0)), "one period on");
        assert!(close(looped.velocity(p, 5.0), looped.velocity(p, 11.0)), "and one before");
    }

    #[test]
    fn the_mean_of_a_record_averages_its_frames() {
        let (x, y, a) = linear(0.0, 1.0);
        let (_, _, b) = linear(1.0, 3.0);
        let g = GriddedFlow::new(x, y, vec![a, b], Outside::Zero, After::Hold).expect("grid");
        let m = g.mean();
        assert_eq!(m.frames().len(), 1);
        let p = Point::new(2.0, 1.0);
        assert!(close(m.velocity(p, 0.0), g.velocity(p, 0.5)));
    }

    #[test]
    fn bad_grids_are_refused_with_what_is_wrong() {
        let (x, y, f) = linear(0.0, 1.0);
        let build = |x: Vec<f64>, y: Vec<f64>, frames: Vec<Frame>| GriddedFlow::new(x, y, frames, Outside::Zero, After::Hold);
        let e = build(vec![0.0, 2.0, 1.0, 3.0], y.clone(), vec![f.clone()]).expect_err("not monotone");
        assert!(matches!(e, GridError::NotMonotone { axis: "x", index: 2, .. }), "{e}");
        assert!(matches!(build(vec![0.0], y.clone(), vec![]), Err(GridError::TooSmall { .. })));
        assert_eq!(build(x.clone(), y.clone(), vec![]), Err(GridError::NoFrames));
        let mut short = f.clone();
        short.v.pop();
        assert!(matches!(build(x.clone(), y.clone(), vec![short]), Err(GridError::Shape { component: "v", got: 11, .. })));
        let mut nan = f.clone();
        nan.u[5] = f64::NAN;
        let e = build(x.clone(), y.clone(), vec![nan]).expect_err("NaN");
        assert_eq!(e, GridError::NonFinite { frame: 0, component: "u", i: 1, j: 1 });
        assert!(e.to_string().contains("fill missing vectors"), "{e}");
        let mut late = f.clone();
        late.t = 0.0;
        assert!(matches!(build(x, y, vec![f, late]), Err(GridError::TimesNotIncreasing { frame: 1, .. })));
    }
}
