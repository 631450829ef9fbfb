//! A SYNTHETIC stand-in for the paper's Case III tank data, which is not public: the surface
//! flow of a 0.6 m x 0.6 m tank driven by a 3 x 4 array of cylinders (3 columns, 4 rows),
//! one counter-rotating gyre per cylinder, as PIV would measure it on a 39 x 39 grid at
//! 7.5 Hz for 60 s. Nothing here is measured; every file it writes says so.
//!
//! The model (every parameter in `TankParams`, defaults in brackets):
//! - stream function psi = A(t) sin(pi f(x, t) / a) sin(pi y / b), with u = -dpsi/dy and
//!   v = dpsi/dx, gyre width a = L / cols [0.2 m] and height b = L / rows [0.15 m];
//!   neighbouring gyres turn opposite ways;
//! - slow fluctuation: A(t) = A0 (1 + delta sin(2 pi t / T_mod)) [delta 0.1, T_mod 30 s], A0
//!   set by the peak speed U0 = pi A0 / b [0.03 m/s]; and the separatrices sway sideways,
//!   f(x, t) = x + eps sin(2 pi x / L) sin(omega t) [eps 0.01 m, omega 2 pi / 20 s], which
//!   keeps the walls x = 0 and x = L fixed;
//! - PIV-like measurement: independent Gaussian noise on every component, sd `noise` times U0
//!   [0.05], and a fraction `spurious` [0.003] of vectors replaced by outliers (up to 5 U0)
//!   and flagged, as a PIV validation step flags them; readers fill those from neighbours.
//!
//! The noise comes from `rng::stream(seed, frame, TankNoise)`, so a record is a function of
//! its parameters and seed alone.

use std::path::Path;

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use world::gridded::{After, Frame, GridError, GriddedFlow, Outside};
use world::rng::{Purpose, stream};

/// The synthetic tank's parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TankParams {
    /// Side of the square tank, in metres.
    pub side_m: f64,
    /// Gyres across (x) and up (y).
    pub cols: u32,
    pub rows: u32,
    /// PIV grid nodes per axis, spanning the tank wall to wall.
    pub nodes: u32,
    /// Frames per second and record length in seconds.
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Peak speed U0, in m/s.
    pub peak_speed: f64,
    /// Relative amplitude and period (s) of the slow strength fluctuation.
    pub delta: f64,
    pub t_mod_s: f64,
    /// Sideways sway of the separatrices: amplitude (m) and angular frequency (rad/s).
    pub eps_m: f64,
    pub omega: f64,
    /// Measurement noise sd as a fraction of U0.
    pub noise: f64,
    /// Fraction of vectors that are spurious (outliers, flagged).
    pub spurious: f64,
    pub seed: u64,
}

impl Default for TankParams {
    fn default() -> TankParams {
        TankParams {
            side_m: 0.6,
            cols: 3,
            rows: 4,
            nodes: 39,
            rate_hz: 7.5,
            duration_s: 60.0,
            peak_speed: 0.03,
            delta: 0.1,
            t_mod_s: 30.0,
            eps_m: 0.01,
            omega: std::f64::consts::TAU / 20.0,
            noise: 0.05,
            spurious: 0.003,
            seed: 1,
        }
    }
}

/// A generated record: the grid, the frames as the PIV files hold them, and which vectors are
/// flagged.
#[derive(Debug, Clone)]
pub struct TankRecord {
    pub params: TankParams,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub frames: Vec<Frame>,
    pub flags: Vec<Vec<bool>>,
}

/// Why tank parameters make no record. Each message starts with the field it names.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TankError {
    /// A length, rate, duration or speed that must be positive is not.
    #[error("{field} = {value}: must be a positive number")]
    NotPositive { field: &'static str, value: f64 },
    /// A modulation or noise amplitude is negative or not finite.
    #[error("{field} = {value}: must be a number of at least 0")]
    Negative { field: &'static str, value: f64 },
    /// The share of spurious vectors is not a probability.
    #[error("spurious = {0}: must lie in [0, 1]")]
    Spurious(f64),
    /// Too few gyres or nodes.
    #[error("{cols} x {rows} gyres on {nodes} nodes: need at least one gyre each way and 3 nodes")]
    Grid { cols: u32, rows: u32, nodes: u32 },
    /// More frames than a record may have.
    #[error("{0} frames: at most 100000 (rate_hz * duration_s)")]
    TooManyFrames(usize),
}

impl TankParams {
    /// Check the parameters, naming the first bad one.
    pub fn check(&self) -> Result<(), TankError> {
        let positive = [
            ("side_m", self.side_m),
            ("rate_hz", self.rate_hz),
            ("duration_s", self.duration_s),
            ("peak_speed", self.peak_speed),
            ("t_mod_s", self.t_mod_s),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(TankError::NotPositive { field, value });
            }
        }
        for (field, value) in [("delta", self.delta), ("eps_m", self.eps_m), ("omega", self.omega), ("noise", self.noise)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(TankError::Negative { field, value });
            }
        }
        if !(0.0..=1.0).contains(&self.spurious) {
            return Err(TankError::Spurious(self.spurious));
        }
        if self.cols == 0 || self.rows == 0 || self.nodes < 3 {
            return Err(TankError::Grid { cols: self.cols, rows: self.rows, nodes: self.nodes });
        }
        if self.frames() > 100_000 {
            return Err(TankError::TooManyFrames(self.frames()));
        }
        Ok(())
    }

    pub fn frames(&self) -> usize {
        (self.rate_hz * self.duration_s).round().max(1.0) as usize
    }

    /// The noiseless velocity at (x, y) and time t.
    pub fn velocity(&self, x: f64, y: f64, t: f64) -> (f64, f64) {
        use std::f64::consts::PI;
        let a = self.side_m / f64::from(self.cols);
        let b = self.side_m / f64::from(self.rows);
        let a0 = self.peak_speed * b / PI;
        let amp = a0 * (1.0 + self.delta * (std::f64::consts::TAU * t / self.t_mod_s).sin());
        let sway = (self.omega * t).sin();
        let k = std::f64::consts::TAU / self.side_m;
        let f = x + self.eps_m * (k * x).sin() * sway;
        let dfdx = 1.0 + self.eps_m * k * (k * x).cos() * sway;
        let (sf, cf) = (PI * f / a).sin_cos();
        let (sy, cy) = (PI * y / b).sin_cos();
        (-amp * sf * cy * PI / b, amp * cf * sy * PI / a * dfdx)
    }

    /// Generate the record.
    pub fn generate(&self) -> Result<TankRecord, TankError> {
        self.check()?;
        let n = self.nodes as usize;
        let node = |i: usize| self.side_m * i as f64 / (n - 1) as f64;
        let x: Vec<f64> = (0..n).map(node).collect();
        let y = x.clone();
        let mut frames = Vec::with_capacity(self.frames());
        let mut flags = Vec::with_capacity(self.frames());
        let sd = self.noise * self.peak_speed;
        for k in 0..self.frames() {
            let t = k as f64 / self.rate_hz;
            let mut rng = stream(self.seed, protocol::RobotId(k as u32), Purpose::TankNoise);
            let mut u = Vec::with_capacity(n * n);
            let mut v = Vec::with_capacity(n * n);
            let mut flag = Vec::with_capacity(n * n);
            for &yj in &y {
                for &xi in &x {
                    let (mut uu, mut vv) = self.velocity(xi, yj, t);
                    let nu: f64 = StandardNormal.sample(&mut rng);
                    let nv: f64 = StandardNormal.sample(&mut rng);
                    uu += sd * nu;
                    vv += sd * nv;
                    let bad = rng.random::<f64>() < self.spurious;
                    if bad {
                        uu = self.peak_speed * 5.0 * (rng.random::<f64>() * 2.0 - 1.0);
                        vv = self.peak_speed * 5.0 * (rng.random::<f64>() * 2.0 - 1.0);
                    }
                    u.push(uu);
                    v.push(vv);
                    flag.push(bad);
                }
            }
            frames.push(Frame { t, u, v });
            flags.push(flag);
        }
        Ok(TankRecord { params: self.clone(), x, y, frames, flags })
    }
}

impl TankRecord {
    /// The flow as a reader of the written files gives it: flagged vectors filled from their
    /// neighbours (the same rule as `piv::read`), the walls as the edge.
    pub fn flow(&self, outside: Outside, after: After) -> Result<GriddedFlow, GridError> {
        let n = self.x.len();
        let frames = self
            .frames
            .iter()
            .zip(&self.flags)
            .map(|(f, flags)| {
                let (mut u, mut v) = (f.u.clone(), f.v.clone());
                let (mut mu, mut mv) = (flags.clone(), flags.clone());
                // Some vector of every frame is valid unless `spurious` is 1, which `flow`
                // then refuses through the NaNs left behind.
                if !crate::piv::fill_missing(&mut u, &mut mu, n, n) || !crate::piv::fill_missing(&mut v, &mut mv, n, n) {
                    u.fill(f64::NAN);
                }
                Frame { t: f.t, u, v }
            })
            .collect();
        GriddedFlow::new(self.x.clone(), self.y.clone(), frames, outside, after)
    }

    /// Write the record into `dir` (created; it must not hold an earlier record): a PIV text
    /// file per frame (`frame_0000.txt`, ...), the manifest `frames.csv` (time, file),
    /// `tank.json` (the parameters, marked synthetic) and `README.txt`. Returns the manifest.
    pub fn write(&self, dir: &Path) -> std::io::Result<std::path::PathBuf> {
        use std::io::Write as _;
        let manifest = dir.join("frames.csv");
        if manifest.exists() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("`{}` already holds a record (frames.csv); choose another directory or remove it", dir.display()),
            ));
        }
        std::fs::create_dir_all(dir).map_err(|e| std::io::Error::new(e.kind(), format!("cannot create `{}`: {e}", dir.display())))?;
        let mut list = String::from("# SYNTHETIC tank record (gyreswarm `harness flow synth-tank`), not measured data\nt,file\n");
        for (k, (f, flags)) in self.frames.iter().zip(&self.flags).enumerate() {
            let name = format!("frame_{k:04}.txt");
            crate::piv::write_frame(&dir.join(&name), &self.x, &self.y, &f.u, &f.v, flags)?;
            list.push_str(&format!("{},{name}\n", f.t));
        }
        std::fs::write(&manifest, list)?;
        let about = serde_json::json!({
            "synthetic": true,
            "note": "SYNTHETIC stand-in for the tank PIV data of Mallory et al. (2013), Case III; generated, not measured",
            "units": {"x": "m", "y": "m (up)", "u": "m/s", "v": "m/s", "t": "s"},
            "params": self.params,
        });
        std::fs::write(dir.join("tank.json"), serde_json::to_string_pretty(&about).map_err(std::io::Error::other)?)?;
        let mut readme = std::fs::File::create(dir.join("README.txt"))?;
        writeln!(
            readme,
            "SYNTHETIC DATA. A stand-in for the paper's tank PIV record, which is not public: {} x {} counter-rotating \
             gyres in a {} m square tank, a {n} x {n} grid at {} Hz for {} s, with slow fluctuation and PIV-like noise \
             (tank.json holds every parameter). Columns: x y (m, y up) u v (m/s) flags (1 = spurious) mask. \
             Made by `harness flow synth-tank`; see world/flowdata/src/tank.rs.",
            self.params.cols,
            self.params.rows,
            self.params.side_m,
            self.params.rate_hz,
            self.params.duration_s,
            n = self.params.nodes
        )?;
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellmap::Point;
    use world::Flow;

    fn small() -> TankParams {
        TankParams { nodes: 13, duration_s: 2.0, ..TankParams::default() }
    }

    #[test]
    fn the_tank_has_counter_rotating_gyres_and_still_walls() {
        let p = TankParams { noise: 0.0, spurious: 0.0, eps_m: 0.0, ..TankParams::default() };
        // The walls: no flow through them.
        for s in [0.05, 0.3, 0.55] {
            assert!(p.velocity(0.0, s, 3.0).0.abs() < 1e-15 && p.velocity(0.6, s, 3.0).0.abs() < 1e-15);
            assert!(p.velocity(s, 0.0, 3.0).1.abs() < 1e-15 && p.velocity(s, 0.6, 3.0).1.abs() < 1e-15);
        }
        // The curl at the centres of two neighbouring gyres has opposite signs.
        let curl = |x: f64, y: f64| {
            let h = 1e-6;
            (p.velocity(x + h, y, 0.0).1 - p.velocity(x - h, y, 0.0).1) / (2.0 * h)
                - (p.velocity(x, y + h, 0.0).0 - p.velocity(x, y - h, 0.0).0) / (2.0 * h)
        };
        assert!(curl(0.1, 0.075) * curl(0.3, 0.075) < 0.0);
        assert!(curl(0.3, 0.075) * curl(0.3, 0.225) < 0.0);
        // The peak speed is U0.
        let peak = (0..=60).flat_map(|i| (0..=60).map(move |j| (i, j))).fold(0.0f64, |m, (i, j)| {
            let (u, v) = p.velocity(f64::from(i) * 0.01, f64::from(j) * 0.01, 0.0);
            m.max(u.hypot(v))
        });
        assert!((peak - 0.03).abs() < 0.003, "{peak}");
    }

    #[test]
    fn a_record_is_reproducible_from_its_seed_and_reads_back_from_its_files() {
        let a = small().generate().expect("record");
        let b = small().generate().expect("record");
        assert_eq!(a.frames, b.frames);
        assert_eq!(a.frames.len(), 15, "7.5 Hz for 2 s");
        let c = TankParams { seed: 2, ..small() }.generate().expect("record");
        assert_ne!(a.frames[0].u, c.frames[0].u);
        let dir = tempfile::tempdir().expect("tempdir");
        let manifest = a.write(&dir.path().join("rec")).expect("write");
        let (read, report) = crate::piv::read(&crate::piv::Frames::Manifest(manifest), &crate::piv::PivOptions::default()).expect("read");
        assert_eq!((report.frames, report.nx, report.ny), (15, 13, 13));
        assert_eq!(report.filled, a.flags.iter().flatten().filter(|f| **f).count());
        let mine = a.flow(Outside::Zero, After::Hold).expect("flow");
        assert_eq!(read, mine, "the files hold exactly the record");
        let p = Point::new(0.21, 0.4);
        assert_eq!(read.velocity(p, 0.9), mine.velocity(p, 0.9));
        let about: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("rec/tank.json")).expect("json")).expect("json");
        assert_eq!(about["synthetic"], true);
        assert!(a.write(&dir.path().join("rec")).is_err(), "an earlier record is never overwritten");
    }

    #[test]
    fn bad_parameters_are_named() {
        assert!(TankParams { rate_hz: 0.0, ..small() }.generate().expect_err("rate").to_string().contains("rate_hz"));
        assert!(TankParams { spurious: 2.0, ..small() }.generate().expect_err("spurious").to_string().contains("spurious"));
        assert!(TankParams { nodes: 2, ..small() }.generate().expect_err("nodes").to_string().contains("nodes"));
    }
}
