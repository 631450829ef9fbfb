//! The integrator's parameters and its pieces: the noise discretisation and the wall policy.
//!
//! The paper's eq. (2) adds white noise eta with intensity I (standard deviation sqrt(2 I)) but
//! does not say how it was discretised. Two schemes are offered:
//! - `euler-maruyama`: `X += (F + u) dt + sqrt(2 I dt) N(0,1)`, the Ito SDE with diffusion I;
//! - `velocity`: eta is drawn each physics step as a velocity `sqrt(2 I) N(0,1)` and integrated
//!   like the flow, `X += (F + u + eta) dt`, as sampled-noise simulation codes do; its
//!   effective diffusion is `I dt`, so it depends on `dt_s`.
//!
//! `velocity` at `dt_s = 0.02` is the default: it reproduces the paper's Table 1, while
//! Euler-Maruyama at I = 35 swamps any reasonable control (see the README).

use cellmap::{Point, Rect};
use serde::{Deserialize, Serialize};

/// How the noise is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseScheme {
    EulerMaruyama,
    Velocity,
}

/// The scenario's `[noise]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Noise intensity I of eq. (2); eta has standard deviation sqrt(2 I). Default 35.
    #[serde(rename = "I")]
    pub intensity: f64,
    /// Discretisation, `velocity` (default) or `euler-maruyama`.
    pub scheme: NoiseScheme,
    /// Standard deviation of noise added to each robot's measured flow velocity, per
    /// component, in velocity units. Default 0: robots measure the noise-free F.
    pub measurement_std: f64,
}

impl Default for NoiseConfig {
    fn default() -> NoiseConfig {
        NoiseConfig { intensity: 35.0, scheme: NoiseScheme::Velocity, measurement_std: 0.0 }
    }
}

impl NoiseConfig {
    /// The factor k of one physics step's noise displacement `k N(0,1)`.
    pub fn step_scale(&self, dt: f64) -> f64 {
        let sigma = (2.0 * self.intensity).sqrt();
        match self.scheme {
            NoiseScheme::Velocity => sigma * dt,
            NoiseScheme::EulerMaruyama => sigma * dt.sqrt(),
        }
    }
}

/// What happens at the workspace's outer walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Boundary {
    /// Robots are mirrored back into the workspace.
    Reflect,
    /// Robots may leave; outside they count in no cell, and may drift back.
    Open,
}

/// The scenario's `[physics]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Physics time step, in time units. Default 0.02.
    pub dt_s: f64,
    /// Physics steps per control period; a robot's command is held over them. Default 5, so
    /// the control period is 0.1 (a vehicle controller at about 10 Hz).
    pub substeps: u32,
    /// Outer wall policy, `reflect` (default) or `open`.
    pub boundary: Boundary,
}

impl Default for PhysicsConfig {
    fn default() -> PhysicsConfig {
        PhysicsConfig { dt_s: 0.02, substeps: 5, boundary: Boundary::Reflect }
    }
}

impl PhysicsConfig {
    /// The control period: `dt_s * substeps`.
    pub fn control_dt(&self) -> f64 {
        self.dt_s * f64::from(self.substeps)
    }
}

/// Mirror `p` into `bounds`, coordinate by coordinate. Exact for points already inside, and
/// correct for any displacement, however large (folding with period twice the width).
pub fn reflect(p: Point, bounds: Rect) -> Point {
    Point::new(fold(p.x, bounds.x0, bounds.x1), fold(p.y, bounds.y0, bounds.y1))
}

fn fold(v: f64, lo: f64, hi: f64) -> f64 {
    if v >= lo && v <= hi {
        return v;
    }
    let w = hi - lo;
    let mut r = (v - lo).rem_euclid(2.0 * w);
    if r > w {
        r = 2.0 * w - r;
    }
    lo + r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflection_mirrors_at_the_walls_and_leaves_inner_points_alone() {
        let b = Rect { x0: 0.0, y0: 0.0, x1: 80.0, y1: 80.0 };
        assert_eq!(reflect(Point::new(12.5, 79.0), b), Point::new(12.5, 79.0));
        assert_eq!(reflect(Point::new(-1.5, 81.0), b), Point::new(1.5, 79.0));
        assert_eq!(reflect(Point::new(170.0, -200.0), b), Point::new(10.0, 40.0));
        assert_eq!(reflect(Point::new(0.0, 80.0), b), Point::new(0.0, 80.0));
    }

    #[test]
    fn the_two_schemes_scale_the_noise_as_documented() {
        let mut n = NoiseConfig { intensity: 8.0, ..NoiseConfig::default() };
        assert!((n.step_scale(0.25) - 4.0 * 0.25).abs() < 1e-15);
        n.scheme = NoiseScheme::EulerMaruyama;
        assert!((n.step_scale(0.25) - 4.0 * 0.5).abs() < 1e-15);
    }
}
