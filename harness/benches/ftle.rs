//! `cargo bench -p harness --bench ftle`: the FTLE field of Shadden's time-periodic double
//! gyre (A = 0.1, eps = 0.1, omega = 2 pi / 10 on [0, 2] x [0, 1]) from t0 = 0 over T = 15, on
//! a 401 x 201 grid and on NumbaCS's 201 x 101, with the default step (T / 200, RK4), on every
//! core; best of a few runs, in seconds, per grid point and per grid point and core. The flow
//! goes in both as a concrete type (its velocity inlined into the RK4 loop) and as
//! `&dyn Flow`, the way `harness ftle` calls it.
//!
//! `MultiGyre` with 2 x 1 gyres and s = 1 is not this flow: its f(x, t) is
//! `x + eps sin(pi x / 2) sin(omega t)`, Shadden's is `a(t) x^2 + b(t) x`.

use std::f64::consts::PI;
use std::time::Instant;

use cellmap::{Point, Rect};
use world::Flow;
use world::ftle::{FtleParams, ftle};

/// Shadden, Lekien and Marsden (2005), eq. (16): the double gyre with
/// `f(x, t) = eps sin(omega t) x^2 + (1 - 2 eps sin(omega t)) x`.
#[derive(Debug)]
struct DoubleGyre {
    a: f64,
    eps: f64,
    omega: f64,
}

impl Flow for DoubleGyre {
    #[inline]
    fn velocity(&self, p: Point, t: f64) -> Point {
        let w = self.eps * (self.omega * t).sin();
        let f = w * p.x * p.x + (1.0 - 2.0 * w) * p.x;
        let dfdx = 2.0 * w * p.x + 1.0 - 2.0 * w;
        let (sf, cf) = (PI * f).sin_cos();
        let (sy, cy) = (PI * p.y).sin_cos();
        Point::new(-PI * self.a * sf * cy, PI * self.a * cf * sy * dfdx)
    }

    fn bounds(&self) -> Rect {
        Rect { x0: 0.0, y0: 0.0, x1: 2.0, y1: 1.0 }
    }
}

/// The best of `repeats` timings of `run`, in seconds.
fn best(repeats: usize, mut run: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let flow = DoubleGyre { a: 0.1, eps: 0.1, omega: 2.0 * PI / 10.0 };
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    println!("FTLE of the double gyre (A = 0.1, eps = 0.1, omega = 2 pi / 10), t0 = 0, T = 15, RK4 at T / 200, {cores} cores");
    println!("{:>9}  {:>9}  {:>8}  {:>10}  {:>17}  {:>10}", "grid", "velocity", "s", "us/point", "us/point x cores", "FTLE max");
    for (nx, ny) in [(401, 201), (201, 101)] {
        let params = FtleParams::new(nx, ny, 0.0, 15.0);
        let points = (nx * ny) as f64;
        let mut max = 0.0;
        let concrete = best(3, || match ftle(&flow, &params) {
            Ok(field) => max = field.min_max().map_or(f64::NAN, |r| r.1),
            Err(e) => {
                eprintln!("bench: {e}");
                std::process::exit(1);
            }
        });
        let dynamic_flow: &dyn Flow = &flow;
        let dynamic = best(3, || {
            if let Err(e) = ftle(dynamic_flow, &params) {
                eprintln!("bench: {e}");
                std::process::exit(1);
            }
        });
        for (kind, s) in [("inlined", concrete), ("dyn Flow", dynamic)] {
            let per_point = 1e6 * s / points;
            println!(
                "{:>9}  {kind:>9}  {s:>8.4}  {per_point:>10.3}  {:>17.3}  {max:>10.4}",
                format!("{nx}x{ny}"),
                per_point * cores as f64
            );
        }
    }
    println!("NumbaCS, as quoted in issue 7 (4 cores): 201x101 in 0.15 s = 7.4 us/point, 29.6 us/point x cores");
}
