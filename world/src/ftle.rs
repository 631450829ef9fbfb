//! Finite-time Lyapunov exponents (FTLE) of a flow on a regular grid: the field whose ridges
//! are the Lagrangian coherent structures the paper cuts the workspace along (Section 2, Fig.
//! 1b and 12).
//!
//! For every node of an `nx` x `ny` grid over a rectangle, the flow map phi (the node carried
//! by the flow from `t0` to `t0 + T`, or to `t0 - T` backward) is integrated with classical
//! RK4 at a fixed step; its gradient F = d phi / d x0 is taken by central finite differences
//! between neighbouring nodes (one-sided on the grid's edges), and the FTLE is
//! `ln(sqrt(lambda_max(F^T F))) / |T|`. Forward fields show repelling structures, backward
//! fields attracting ones.
//!
//! Trajectories that leave the flow's bounds keep being integrated with the flow's own
//! velocity there: the analytic flows are defined everywhere, and a gridded flow decides for
//! itself what it returns outside its data. Nothing is clipped or stopped, so a node whose
//! neighbours leave the workspace still gets a value.
//!
//! This module owns the computation only: no files, clocks or plotting (`harness ftle` writes
//! and draws the field). Unlike the pure core it uses threads: the rows are split among
//! scoped threads, one per core unless told otherwise. Each node's trajectory is computed by
//! the same arithmetic whatever thread runs it, and time is `t0 + k h`, never accumulated, so
//! the field is bit-identical for any thread count.

use std::num::NonZeroUsize;

use cellmap::{Point, Rect};

use crate::Flow;

/// Steps per trajectory when the caller gives no step: `|T| / 200`.
pub const DEFAULT_STEPS: u32 = 200;

/// The most RK4 steps one trajectory may take; a smaller step is refused as a mistake.
pub const MAX_STEPS: u64 = 10_000_000;

/// Which way in time the flow map runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From `t0` to `t0 + T`: ridges are repelling structures.
    Forward,
    /// From `t0` to `t0 - T`: ridges are attracting structures.
    Backward,
}

impl Direction {
    /// `"forward"` or `"backward"`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Forward => "forward",
            Direction::Backward => "backward",
        }
    }
}

/// What to compute. `FtleParams::new` gives the defaults: the flow's bounds, forward, a step
/// of `|T| / 200`, one thread per core.
#[derive(Debug, Clone, PartialEq)]
pub struct FtleParams {
    /// Grid nodes along x, at least 3; the first and last lie on the region's edges.
    pub nx: usize,
    /// Grid nodes along y, at least 3.
    pub ny: usize,
    /// The rectangle the grid covers, in the flow's length units. `None`: the flow's bounds.
    pub region: Option<Rect>,
    /// Start time, in the flow's time units.
    pub t0: f64,
    /// Integration time |T| > 0, in the flow's time units; `direction` gives its sign.
    pub horizon: f64,
    pub direction: Direction,
    /// RK4 step (positive). `None`: `horizon / DEFAULT_STEPS`. Rounded down so that a whole
    /// number of steps spans the horizon exactly.
    pub step: Option<f64>,
    /// Worker threads. `None`: `std::thread::available_parallelism`. Never changes the result.
    pub threads: Option<NonZeroUsize>,
}

impl FtleParams {
    /// A forward field on an `nx` x `ny` grid over the flow's bounds from `t0` over `horizon`.
    pub fn new(nx: usize, ny: usize, t0: f64, horizon: f64) -> FtleParams {
        FtleParams { nx, ny, region: None, t0, horizon, direction: Direction::Forward, step: None, threads: None }
    }

    /// The number of RK4 steps and the step actually taken (`horizon / steps`, unsigned).
    pub fn steps(&self) -> Result<(u64, f64), FtleError> {
        if !(self.horizon.is_finite() && self.horizon > 0.0) {
            return Err(FtleError::Horizon(self.horizon));
        }
        let n = match self.step {
            None => u64::from(DEFAULT_STEPS),
            Some(h) if !(h.is_finite() && h > 0.0) => return Err(FtleError::Step(h)),
            Some(h) => {
                let n = (self.horizon / h).ceil();
                if n > MAX_STEPS as f64 {
                    return Err(FtleError::TooManySteps { step: h, steps: n });
                }
                // A step longer than the horizon is one step of the whole horizon.
                (n as u64).max(1)
            }
        };
        Ok((n, self.horizon / n as f64))
    }
}

/// Why an FTLE field cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FtleError {
    /// Finite differences need three nodes along each axis.
    #[error("the grid is {nx} x {ny}; it needs at least 3 nodes along each axis")]
    Grid { nx: usize, ny: usize },
    /// The horizon is zero, negative or not finite.
    #[error("the horizon is {0}; it must be a positive, finite time (choose the direction separately)")]
    Horizon(f64),
    /// The step is zero, negative or not finite.
    #[error("the step is {0}; it must be a positive, finite time")]
    Step(f64),
    /// The step is so small that one trajectory would take more than `MAX_STEPS` steps.
    #[error("a step of {step} takes {steps} steps per trajectory, more than {MAX_STEPS}; choose a larger step")]
    TooManySteps { step: f64, steps: f64 },
    /// The region is empty or not finite.
    #[error("the region [{}, {}] x [{}, {}] is empty or not finite", .0.x0, .0.x1, .0.y0, .0.y1)]
    Region(Rect),
    /// The start time is not finite.
    #[error("the start time is {0}; it must be finite")]
    Start(f64),
}

/// An FTLE field: `values[j * nx + i]` at node (`x(i)`, `y(j)`), rows from the bottom (y0)
/// up, in the flow's inverse time units.
#[derive(Debug, Clone, PartialEq)]
pub struct FtleField {
    pub nx: usize,
    pub ny: usize,
    pub region: Rect,
    pub t0: f64,
    pub horizon: f64,
    pub direction: Direction,
    /// The RK4 step taken (unsigned) and the number of steps.
    pub step: f64,
    pub steps: u64,
    /// The threads that integrated the flow map.
    pub threads: usize,
    pub values: Vec<f64>,
}

impl FtleField {
    /// The x of column `i`.
    pub fn x(&self, i: usize) -> f64 {
        node(self.region.x0, self.region.x1, self.nx, i)
    }

    /// The y of row `j`.
    pub fn y(&self, j: usize) -> f64 {
        node(self.region.y0, self.region.y1, self.ny, j)
    }

    /// The value at column `i`, row `j`.
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.values[j * self.nx + i]
    }

    /// The smallest and largest finite values (`None` if there is none).
    pub fn min_max(&self) -> Option<(f64, f64)> {
        let finite = || self.values.iter().copied().filter(|v| v.is_finite());
        let lo = finite().fold(f64::INFINITY, f64::min);
        let hi = finite().fold(f64::NEG_INFINITY, f64::max);
        lo.is_finite().then_some((lo, hi))
    }
}

/// Node `k` of `n` from `a` to `b`, both ends included.
fn node(a: f64, b: f64, n: usize, k: usize) -> f64 {
    if k + 1 == n { b } else { a + (b - a) * (k as f64 / (n - 1) as f64) }
}

/// The FTLE field of `flow` (generic so that a concrete flow is inlined into the RK4 loop; a
/// `&dyn Flow` works as well).
pub fn ftle<F: Flow + ?Sized>(flow: &F, params: &FtleParams) -> Result<FtleField, FtleError> {
    let (nx, ny) = (params.nx, params.ny);
    if nx < 3 || ny < 3 {
        return Err(FtleError::Grid { nx, ny });
    }
    if !params.t0.is_finite() {
        return Err(FtleError::Start(params.t0));
    }
    let (steps, step) = params.steps()?;
    let region = params.region.unwrap_or_else(|| flow.bounds());
    let finite = [region.x0, region.x1, region.y0, region.y1].iter().all(|v| v.is_finite());
    if !(finite && region.x1 > region.x0 && region.y1 > region.y0) {
        return Err(FtleError::Region(region));
    }
    let threads = params.threads.or_else(|| std::thread::available_parallelism().ok()).map_or(1, NonZeroUsize::get).min(ny);

    let xs: Vec<f64> = (0..nx).map(|i| node(region.x0, region.x1, nx, i)).collect();
    let ys: Vec<f64> = (0..ny).map(|j| node(region.y0, region.y1, ny, j)).collect();
    let h = match params.direction {
        Direction::Forward => step,
        Direction::Backward => -step,
    };

    // The flow map, row by row: each thread takes a contiguous block of rows.
    let mut map = vec![[0.0f64; 2]; nx * ny];
    let rows_per_thread = ny.div_ceil(threads);
    std::thread::scope(|scope| {
        for (block, rows) in map.chunks_mut(rows_per_thread * nx).enumerate() {
            let (xs, ys) = (&xs, &ys);
            scope.spawn(move || {
                for (r, row) in rows.chunks_mut(nx).enumerate() {
                    let y = ys[block * rows_per_thread + r];
                    for (out, &x) in row.iter_mut().zip(xs) {
                        *out = flow_map(flow, x, y, params.t0, h, steps);
                    }
                }
            });
        }
    });

    let mut values = vec![0.0; nx * ny];
    let horizon = step * steps as f64;
    for j in 0..ny {
        let (jm, jp) = (j.saturating_sub(1), (j + 1).min(ny - 1));
        let dy = ys[jp] - ys[jm];
        for i in 0..nx {
            let (im, ip) = (i.saturating_sub(1), (i + 1).min(nx - 1));
            let dx = xs[ip] - xs[im];
            let (e, w) = (map[j * nx + ip], map[j * nx + im]);
            let (n, s) = (map[jp * nx + i], map[jm * nx + i]);
            // F = [[a, b], [c, d]] = d(phi_x, phi_y) / d(x, y).
            let (a, c) = ((e[0] - w[0]) / dx, (e[1] - w[1]) / dx);
            let (b, d) = ((n[0] - s[0]) / dy, (n[1] - s[1]) / dy);
            values[j * nx + i] = exponent(a, b, c, d, horizon);
        }
    }
    Ok(FtleField { nx, ny, region, t0: params.t0, horizon: params.horizon, direction: params.direction, step, steps, threads, values })
}

/// `ln(sqrt(lambda_max(F^T F))) / |T|` for F = [[a, b], [c, d]].
fn exponent(a: f64, b: f64, c: f64, d: f64, horizon: f64) -> f64 {
    // C = F^T F is symmetric: lambda_max = mean + sqrt(half-difference^2 + off-diagonal^2),
    // which stays accurate when the two eigenvalues are far apart (no cancellation in the
    // discriminant as in `tr^2 / 4 - det`).
    let c11 = a * a + c * c;
    let c22 = b * b + d * d;
    let c12 = a * b + c * d;
    let lambda_max = 0.5 * (c11 + c22) + (0.5 * (c11 - c22)).hypot(c12);
    0.5 * lambda_max.ln() / horizon
}

/// The point (x, y) carried by `flow` from `t0` over `steps` RK4 steps of signed size `h`.
#[inline]
fn flow_map<F: Flow + ?Sized>(flow: &F, x: f64, y: f64, t0: f64, h: f64, steps: u64) -> [f64; 2] {
    let (mut x, mut y) = (x, y);
    let half = 0.5 * h;
    let sixth = h / 6.0;
    for k in 0..steps {
        let t = t0 + k as f64 * h;
        let k1 = flow.velocity(Point::new(x, y), t);
        let k2 = flow.velocity(Point::new(x + half * k1.x, y + half * k1.y), t + half);
        let k3 = flow.velocity(Point::new(x + half * k2.x, y + half * k2.y), t + half);
        let k4 = flow.velocity(Point::new(x + h * k3.x, y + h * k3.y), t + h);
        x += sixth * (k1.x + 2.0 * (k2.x + k3.x) + k4.x);
        y += sixth * (k1.y + 2.0 * (k2.y + k3.y) + k4.y);
    }
    [x, y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Gyres, MultiGyre};

    /// u = lambda x, v = -lambda y: phi = (x e^{lambda T}, y e^{-lambda T}), so the FTLE is
    /// lambda at every point, forward and backward.
    #[derive(Debug)]
    struct Saddle {
        lambda: f64,
    }

    impl Flow for Saddle {
        fn velocity(&self, p: Point, _t: f64) -> Point {
            Point::new(self.lambda * p.x, -self.lambda * p.y)
        }

        fn bounds(&self) -> Rect {
            Rect { x0: -1.0, y0: -1.0, x1: 1.0, y1: 1.0 }
        }
    }

    fn steady_gyres() -> MultiGyre {
        MultiGyre::new(Gyres { mu: 0.0, eps: 0.0, ..Gyres::default() })
    }

    fn threads(n: usize) -> Option<NonZeroUsize> {
        NonZeroUsize::new(n)
    }

    #[test]
    fn a_linear_saddle_has_its_rate_as_ftle_everywhere_both_ways() {
        let flow = Saddle { lambda: 0.7 };
        for direction in [Direction::Forward, Direction::Backward] {
            let params = FtleParams { direction, ..FtleParams::new(11, 7, 0.0, 5.0) };
            let field = ftle(&flow, &params).expect("ftle");
            assert_eq!(field.values.len(), 11 * 7);
            for (k, v) in field.values.iter().enumerate() {
                assert!((v - 0.7).abs() <= 1e-6 * 0.7, "{direction:?} node {k}: {v}");
            }
        }
    }

    #[test]
    fn a_user_step_is_rounded_down_to_span_the_horizon() {
        let params = FtleParams { step: Some(0.3), ..FtleParams::new(3, 3, 0.0, 1.0) };
        let (n, h) = params.steps().expect("steps");
        assert_eq!(n, 4);
        assert!((h - 0.25).abs() < 1e-15);
        let long = FtleParams { step: Some(7.0), ..FtleParams::new(3, 3, 0.0, 1.0) };
        assert_eq!(long.steps().expect("steps"), (1, 1.0));
        // With a step of 0.25 the saddle's FTLE is still lambda to RK4's accuracy.
        let field = ftle(&Saddle { lambda: 0.5 }, &params).expect("ftle");
        assert!(field.values.iter().all(|v| (v - 0.5).abs() < 1e-5), "{:?}", field.values);
    }

    #[test]
    fn steady_gyres_have_their_ridges_on_the_separatrices() {
        // 81 x 81 nodes over [0, 80]^2: a node every length unit, so x = 20, 40, 60 are nodes.
        let field = ftle(&steady_gyres(), &FtleParams::new(81, 81, 0.0, 20.0)).expect("ftle");
        let (lo, hi) = field.min_max().expect("finite values");
        assert!(lo < hi);
        for j in [10, 30, 50, 70] {
            // Along the horizontal line through a row of gyre centres, the largest value
            // between two centres sits on the separatrix between them.
            for wall in [20usize, 40, 60] {
                let peak = (wall - 9..=wall + 9).max_by(|&a, &b| field.at(a, j).total_cmp(&field.at(b, j))).expect("a range");
                assert!(peak.abs_diff(wall) <= 1, "row y = {j}: peak at x = {peak}, not at {wall}");
            }
            // Same for vertical lines through a column of centres.
            for wall in [20usize, 40, 60] {
                let peak = (wall - 9..=wall + 9).max_by(|&a, &b| field.at(j, a).total_cmp(&field.at(j, b))).expect("a range");
                assert!(peak.abs_diff(wall) <= 1, "column x = {j}: peak at y = {peak}, not at {wall}");
            }
        }
        // Gyre centres are far below the ridges.
        let ridge = (0..81).map(|j| field.at(40, j)).fold(f64::INFINITY, f64::min);
        for (ci, cj) in [(10, 10), (30, 50), (50, 30), (70, 70)] {
            let centre = field.at(ci, cj);
            assert!(centre < 0.25 * ridge, "centre ({ci}, {cj}) {centre} against the ridge's lowest {ridge}");
        }
    }

    #[test]
    fn the_thread_count_does_not_change_a_bit() {
        let flow = MultiGyre::new(Gyres { eps: 4.0, omega: 0.3, psi: 0.2, ..Gyres::default() });
        let base = FtleParams { direction: Direction::Backward, threads: threads(1), ..FtleParams::new(23, 17, 1.5, 12.0) };
        let one = ftle(&flow, &base).expect("ftle");
        assert_eq!(one.threads, 1);
        for n in [2, 3, 5, 17, 64] {
            let many = ftle(&flow, &FtleParams { threads: threads(n), ..base.clone() }).expect("ftle");
            assert_eq!(many.threads, n.min(17));
            let same = one.values.iter().zip(&many.values).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{n} threads changed the field");
        }
        // Through `&dyn Flow` as well.
        let dynamic: &dyn Flow = &flow;
        let again = ftle(dynamic, &FtleParams { threads: threads(2), ..base }).expect("ftle");
        assert!(one.values.iter().zip(&again.values).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn bad_parameters_are_refused_with_the_reason() {
        let flow = steady_gyres();
        let bad = |p: FtleParams| ftle(&flow, &p).expect_err("refused");
        assert_eq!(bad(FtleParams::new(2, 5, 0.0, 1.0)), FtleError::Grid { nx: 2, ny: 5 });
        assert_eq!(bad(FtleParams::new(5, 5, 0.0, 0.0)), FtleError::Horizon(0.0));
        assert_eq!(bad(FtleParams::new(5, 5, 0.0, -1.0)), FtleError::Horizon(-1.0));
        assert_eq!(bad(FtleParams { step: Some(0.0), ..FtleParams::new(5, 5, 0.0, 1.0) }), FtleError::Step(0.0));
        assert!(matches!(bad(FtleParams { step: Some(1e-9), ..FtleParams::new(5, 5, 0.0, 1.0) }), FtleError::TooManySteps { .. }));
        assert_eq!(bad(FtleParams::new(5, 5, f64::NAN, 1.0)).to_string(), "the start time is NaN; it must be finite");
        let empty = Rect { x0: 1.0, y0: 0.0, x1: 1.0, y1: 1.0 };
        assert_eq!(bad(FtleParams { region: Some(empty), ..FtleParams::new(5, 5, 0.0, 1.0) }), FtleError::Region(empty));
    }
}
