//! Flow models: the fluid velocity F at a point and time.
//!
//! `MultiGyre` is the paper's wind-driven multi-gyre model, eq. (2) without its noise terms
//! (noise belongs to the integrator). The `Flow` trait is what a gridded-data flow implements
//! to stand in for it. Its sines and cosines are `trig`'s, not libm's: faster, and the same
//! bits on every x86-64 machine.

use std::f64::consts::PI;

use cellmap::{Point, Rect};

use crate::trig::{self, sin_cos_pi};

/// A deterministic velocity field.
pub trait Flow: Send + Sync + std::fmt::Debug {
    /// The fluid velocity at `p` and time `t`.
    fn velocity(&self, p: Point, t: f64) -> Point;

    /// The workspace the flow is defined on.
    fn bounds(&self) -> Rect;
}

/// Eq. (2)'s parameters and the gyre grid (the multi-gyre fields of the scenario's `[flow]`
/// table). Defaults are Case I.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gyres {
    /// Velocity amplitude A.
    pub a: f64,
    /// Gyre size s, in length units; the workspace is `[0, cols*s] x [0, rows*s]`.
    pub s: f64,
    /// Dissipation mu, per time unit.
    pub mu: f64,
    /// Amplitude eps of the separatrices' left-right oscillation, in length units.
    pub eps: f64,
    /// Angular frequency omega of the oscillation, in radians per time unit.
    pub omega: f64,
    /// Phase psi of the oscillation, in radians.
    pub psi: f64,
    /// Gyre columns.
    pub cols: u32,
    /// Gyre rows.
    pub rows: u32,
}

impl Default for Gyres {
    fn default() -> Gyres {
        Gyres { a: 0.5, s: 20.0, mu: 0.005, eps: 0.0, omega: 0.0, psi: 0.0, cols: 4, rows: 4 }
    }
}

impl Gyres {
    /// The workspace rectangle of the gyre grid.
    pub fn bounds(&self) -> Rect {
        Rect { x0: 0.0, y0: 0.0, x1: f64::from(self.cols) * self.s, y1: f64::from(self.rows) * self.s }
    }
}

/// The paper's eq. (2):
///
/// ```text
/// dx/dt = -pi A sin(pi f/s) cos(pi y/s) - mu x
/// dy/dt =  pi A cos(pi f/s) sin(pi y/s) df/dx - mu y
/// f(x, t) = x + eps sin(pi x / (2 s)) sin(omega t + psi)
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct MultiGyre {
    config: Gyres,
    pi_a: f64,
    /// pi / s, in df/dx.
    k: f64,
    /// 1 / s: the arguments are taken in units of pi (`sin_cos_pi(x / s)` is `sin(pi x / s)`).
    inv_s: f64,
}

impl MultiGyre {
    pub fn new(config: Gyres) -> MultiGyre {
        let pi_a = PI * config.a;
        let k = PI / config.s;
        MultiGyre { config, pi_a, k, inv_s: 1.0 / config.s }
    }

    /// f(x, t) and its analytic derivative df/dx.
    #[inline]
    pub fn f_and_dfdx(&self, x: f64, t: f64) -> (f64, f64) {
        let c = &self.config;
        if c.eps == 0.0 {
            return (x, 1.0);
        }
        let wave = trig::sin(c.omega * t + c.psi);
        let (s, co) = sin_cos_pi(0.5 * x * self.inv_s);
        (x + c.eps * s * wave, 1.0 + c.eps * 0.5 * self.k * co * wave)
    }
}

impl Flow for MultiGyre {
    #[inline]
    fn velocity(&self, p: Point, t: f64) -> Point {
        let (f, dfdx) = self.f_and_dfdx(p.x, t);
        let (sf, cf) = sin_cos_pi(f * self.inv_s);
        let (sy, cy) = sin_cos_pi(p.y * self.inv_s);
        let mu = self.config.mu;
        Point::new(-self.pi_a * sf * cy - mu * p.x, self.pi_a * cf * sy * dfdx - mu * p.y)
    }

    fn bounds(&self) -> Rect {
        self.config.bounds()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gyre(eps: f64, mu: f64) -> MultiGyre {
        MultiGyre::new(Gyres { eps, mu, omega: PI / 5.0, psi: 0.3, ..Gyres::default() })
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn velocity_matches_hand_computed_values() {
        let g = gyre(0.0, 0.005);
        // (5, 5): sin(pi/4) cos(pi/4) = 1/2 in both terms.
        let v = g.velocity(Point::new(5.0, 5.0), 0.0);
        assert!(close(v.x, -PI * 0.5 * 0.5 - 0.025, 1e-12), "{v:?}");
        assert!(close(v.y, PI * 0.5 * 0.5 - 0.025, 1e-12), "{v:?}");
        // Centre of the first gyre (10, 10): only the dissipation is left.
        let v = g.velocity(Point::new(10.0, 10.0), 0.0);
        assert!(close(v.x, -0.05, 1e-12) && close(v.y, -0.05, 1e-12), "{v:?}");
        // (10, 0): bottom edge of the first gyre, flow goes left at full speed pi A.
        let v = MultiGyre::new(Gyres { mu: 0.0, ..Gyres::default() }).velocity(Point::new(10.0, 0.0), 0.0);
        assert!(close(v.x, -PI * 0.5, 1e-12) && close(v.y, 0.0, 1e-12), "{v:?}");
    }

    #[test]
    fn the_time_dependent_term_follows_f() {
        let g = MultiGyre::new(Gyres { eps: 5.0, omega: PI / 8.0, psi: 0.0, mu: 0.0, ..Gyres::default() });
        // t = 4: sin(omega t) = 1. x = 10: sin(pi x / 2s) = sin(pi/4) = cos(pi/4) = r, so
        // f = 10 + 5 r and df/dx = 1 + 5 (pi/40) r.
        let r = std::f64::consts::FRAC_1_SQRT_2;
        let (f, dfdx) = g.f_and_dfdx(10.0, 4.0);
        assert!(close(f, 10.0 + 5.0 * r, 1e-12) && close(dfdx, 1.0 + 5.0 * PI / 40.0 * r, 1e-12), "f {f} df/dx {dfdx}");
        let v = g.velocity(Point::new(10.0, 5.0), 4.0);
        let expect_x = -PI * 0.5 * (PI * f / 20.0).sin() * (PI * 5.0 / 20.0).cos();
        let expect_y = PI * 0.5 * (PI * f / 20.0).cos() * (PI * 5.0 / 20.0).sin() * (1.0 + 5.0 * PI / 40.0 * r);
        assert!(close(v.x, expect_x, 1e-12) && close(v.y, expect_y, 1e-12), "{v:?}");
        // Half a period later sin(omega t) = -1: the shift reverses.
        assert!(close(g.f_and_dfdx(10.0, 12.0).0, 10.0 - 5.0 * r, 1e-12));
    }

    #[test]
    fn dfdx_matches_finite_differences() {
        let g = gyre(3.0, 0.0);
        for &x in &[0.0, 7.3, 20.0, 41.0, 79.9] {
            for &t in &[0.0, 1.7, 12.0] {
                let h = 1e-5;
                let fd = (g.f_and_dfdx(x + h, t).0 - g.f_and_dfdx(x - h, t).0) / (2.0 * h);
                assert!(close(g.f_and_dfdx(x, t).1, fd, 1e-8), "x {x} t {t}");
            }
        }
    }

    #[test]
    fn without_dissipation_the_flow_is_divergence_free() {
        for eps in [0.0, 4.0] {
            let g = gyre(eps, 0.0);
            let h = 1e-5;
            for &(x, y, t) in &[(3.0, 4.0, 0.0), (25.0, 61.0, 2.5), (79.0, 11.0, 9.0), (40.0, 40.0, 1.0)] {
                let dudx = (g.velocity(Point::new(x + h, y), t).x - g.velocity(Point::new(x - h, y), t).x) / (2.0 * h);
                let dvdy = (g.velocity(Point::new(x, y + h), t).y - g.velocity(Point::new(x, y - h), t).y) / (2.0 * h);
                assert!((dudx + dvdy).abs() < 1e-7, "div at ({x}, {y}, {t}) = {}", dudx + dvdy);
            }
        }
    }

    #[test]
    fn without_dissipation_the_steady_flow_is_tangential_on_cell_walls() {
        let g = gyre(0.0, 0.0);
        for i in 0..=4 {
            let wall = 20.0 * f64::from(i);
            for j in 0..=40 {
                let along = 2.0 * f64::from(j);
                // Vertical walls x = 20 i: no x velocity. Horizontal walls y = 20 i: no y velocity.
                assert!(g.velocity(Point::new(wall, along), 0.0).x.abs() < 1e-12);
                assert!(g.velocity(Point::new(along, wall), 0.0).y.abs() < 1e-12);
            }
        }
    }

    #[test]
    fn neighbouring_gyres_turn_opposite_ways() {
        let g = gyre(0.0, 0.0);
        // Below the centre of gyre 0 the flow goes left (clockwise); below that of gyre 1, right.
        assert!(g.velocity(Point::new(10.0, 5.0), 0.0).x < 0.0);
        assert!(g.velocity(Point::new(30.0, 5.0), 0.0).x > 0.0);
    }
}
