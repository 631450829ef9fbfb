//! The paper's macroscopic model (Section 4): `dE[N]/dt = A E[N]`, with `a_ij` the rate (per
//! robot per time unit) at which a robot in cell i moves to cell j. Rates are estimated from a
//! run's recorded moves: `a_ij = n_ij / T_i`, with `n_ij` the i -> j moves and `T_i` the
//! robot-time spent in i (the integral of N_i(t) dt over the record). A has `A_ji = a_ij` off
//! the diagonal and `A_ii = -sum_j a_ij`, so every column sums to zero and the robot count is
//! conserved.
//!
//! Confidence: `n_ij` is taken as Poisson with mean `a_ij T_i`, so the exact (Garwood) 95%
//! interval is `[chi2(0.025; 2n) / 2, chi2(0.975; 2n + 2) / 2] / T_i`, with the chi-square
//! quantiles from the Wilson-Hilferty approximation (relative error below 1e-3 here) and the
//! exact `-ln(0.025)` for the upper end at n = 0.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::metrics::Transition;

/// One estimated rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rate {
    pub from: u32,
    pub to: u32,
    /// Moves from `from` to `to` in the run.
    pub moves: u64,
    /// Robot-time spent in `from`.
    pub exposure: f64,
    /// `moves / exposure`, per robot per time unit, and its 95% interval.
    pub rate: f64,
    pub lower: f64,
    pub upper: f64,
}

/// The estimated constant-rate model.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub rates: Vec<Rate>,
    pub a: DMatrix<f64>,
}

/// Robot-time per cell: the trapezoid integral of each cell's count over `times`.
pub fn exposure(times: &[f64], counts: &[Vec<f64>], cells: usize) -> Vec<f64> {
    let mut t = vec![0.0; cells];
    for k in 1..times.len().min(counts.len()) {
        let dt = times[k] - times[k - 1];
        for (c, total) in t.iter_mut().enumerate() {
            *total += 0.5 * (counts[k - 1][c] + counts[k][c]) * dt;
        }
    }
    t
}

/// Estimate the rates and A from a run's moves between cells (moves to or from outside the
/// workspace are left out) and its population record.
pub fn estimate(cells: usize, transitions: &[Transition], times: &[f64], counts: &[Vec<f64>]) -> Model {
    let exposure = exposure(times, counts, cells);
    let mut a = DMatrix::zeros(cells, cells);
    let mut rates = Vec::new();
    for t in transitions {
        let (Some(from), Some(to)) = (t.from, t.to) else { continue };
        let (i, j) = (from as usize, to as usize);
        if i >= cells || j >= cells || i == j {
            continue;
        }
        let exp = exposure[i];
        let rate = if exp > 0.0 { t.count as f64 / exp } else { 0.0 };
        let (lower, upper) = poisson_interval(t.count);
        let per = |v: f64| if exp > 0.0 { v / exp } else { f64::INFINITY };
        rates.push(Rate { from, to, moves: t.count, exposure: exp, rate, lower: per(lower), upper: per(upper) });
        a[(j, i)] += rate;
        a[(i, i)] -= rate;
    }
    rates.sort_by_key(|r| (r.from, r.to));
    Model { rates, a }
}

/// The 95% interval of a Poisson mean given `n` events (Garwood).
pub fn poisson_interval(n: u64) -> (f64, f64) {
    let lower = if n == 0 { 0.0 } else { chi2_quantile(0.025, 2.0 * n as f64) / 2.0 };
    let upper = if n == 0 { -(0.025f64).ln() } else { chi2_quantile(0.975, 2.0 * n as f64 + 2.0) / 2.0 };
    (lower, upper)
}

/// Chi-square quantile by Wilson-Hilferty, for p = 0.025 or 0.975.
fn chi2_quantile(p: f64, k: f64) -> f64 {
    let z = if p < 0.5 { -1.959_963_984_540_054 } else { 1.959_963_984_540_054 };
    let h = 2.0 / (9.0 * k);
    (k * (1.0 - h + z * h.sqrt()).powi(3)).max(0.0)
}

/// Integrate `dN/dt = A N` from `initial` at `times[0]`, reporting N at every time (RK4, steps
/// of at most 0.1 time units).
pub fn integrate(a: &DMatrix<f64>, initial: &[f64], times: &[f64]) -> Vec<Vec<f64>> {
    let mut n = DVector::from_column_slice(initial);
    let mut out = Vec::with_capacity(times.len());
    let Some(&first) = times.first() else { return out };
    let mut t = first;
    out.push(n.as_slice().to_vec());
    for &target in &times[1..] {
        let span = target - t;
        let steps = (span / 0.1).ceil().max(1.0) as usize;
        let h = span / steps as f64;
        for _ in 0..steps {
            let k1 = a * &n;
            let k2 = a * (&n + &k1 * (h / 2.0));
            let k3 = a * (&n + &k2 * (h / 2.0));
            let k4 = a * (&n + &k3 * h);
            n += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        t = target;
        out.push(n.as_slice().to_vec());
    }
    out
}

/// The steady state with `total` robots: A N = 0 with sum N = total (None if A does not fix
/// one, e.g. cells that never exchange robots).
pub fn steady_state(a: &DMatrix<f64>, total: f64) -> Option<Vec<f64>> {
    let k = a.nrows();
    if k == 0 {
        return None;
    }
    let mut m = a.clone();
    let mut b = DVector::zeros(k);
    for c in 0..k {
        m[(k - 1, c)] = 1.0;
    }
    b[k - 1] = total;
    let lu = m.lu();
    let x = lu.solve(&b)?;
    x.iter().all(|v| v.is_finite()).then(|| x.as_slice().to_vec())
}

/// Root mean square difference over every time and cell.
pub fn rmse_between(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (x, y) in a.iter().zip(b) {
        for (p, q) in x.iter().zip(y) {
            sum += (p - q).powi(2);
            n += 1;
        }
    }
    if n == 0 { f64::NAN } else { (sum / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    use super::*;

    /// A two-cell chain with known rates, simulated robot by robot in small steps.
    fn simulate(a01: f64, a10: f64, robots: usize, t_end: f64) -> (Vec<Transition>, Vec<f64>, Vec<Vec<f64>>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let dt = 0.01;
        let mut cell: Vec<usize> = (0..robots).map(|r| r % 2).collect();
        let (mut m01, mut m10) = (0u64, 0u64);
        let mut times = vec![0.0];
        let mut counts = vec![vec![(robots / 2 + robots % 2) as f64, (robots / 2) as f64]];
        let steps = (t_end / dt).round() as usize;
        for s in 1..=steps {
            for c in cell.iter_mut() {
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                if *c == 0 && u < a01 * dt {
                    *c = 1;
                    m01 += 1;
                } else if *c == 1 && u < a10 * dt {
                    *c = 0;
                    m10 += 1;
                }
            }
            if s % 10 == 0 {
                times.push(s as f64 * dt);
                let n1 = cell.iter().filter(|c| **c == 1).count() as f64;
                counts.push(vec![robots as f64 - n1, n1]);
            }
        }
        let transitions =
            vec![Transition { from: Some(0), to: Some(1), count: m01 }, Transition { from: Some(1), to: Some(0), count: m10 }];
        (transitions, times, counts)
    }

    #[test]
    fn rates_of_a_known_two_cell_chain_come_back_within_their_interval() {
        let (transitions, times, counts) = simulate(0.10, 0.05, 400, 100.0);
        let model = estimate(2, &transitions, &times, &counts);
        for (r, truth) in model.rates.iter().zip([0.10, 0.05]) {
            assert!(r.lower <= truth && truth <= r.upper, "{r:?} does not hold {truth}");
            assert!(r.lower < r.rate && r.rate < r.upper);
        }
        // Columns of A sum to zero: robots are conserved.
        for c in 0..2 {
            assert!(model.a.column(c).sum().abs() < 1e-12);
        }
    }

    #[test]
    fn the_steady_state_of_a_known_chain_is_recovered() {
        // a01 = 0.1, a10 = 0.05: at rest N0 a01 = N1 a10, so N0 = N / 3.
        let mut a = DMatrix::zeros(2, 2);
        a[(1, 0)] = 0.1;
        a[(0, 0)] = -0.1;
        a[(0, 1)] = 0.05;
        a[(1, 1)] = -0.05;
        let s = steady_state(&a, 300.0).expect("steady state");
        assert!((s[0] - 100.0).abs() < 1e-9 && (s[1] - 200.0).abs() < 1e-9, "{s:?}");
        // Integrating from anywhere approaches it, with the total kept.
        let path = integrate(&a, &[300.0, 0.0], &[0.0, 10.0, 200.0]);
        assert!((path[2][0] - 100.0).abs() < 0.01, "{:?}", path[2]);
        assert!((path[1].iter().sum::<f64>() - 300.0).abs() < 1e-9);
        // e^{-0.15 t} relaxation: N0(10) = 100 + 200 e^{-1.5}.
        assert!((path[1][0] - (100.0 + 200.0 * (-1.5f64).exp())).abs() < 1e-6, "{:?}", path[1]);
    }

    #[test]
    fn poisson_intervals_match_tabulated_values() {
        // Garwood 95% intervals: n = 0 -> [0, 3.689], n = 10 -> [4.795, 18.39].
        let (l0, u0) = poisson_interval(0);
        assert_eq!(l0, 0.0);
        assert!((u0 - 3.689).abs() < 1e-3);
        let (l, u) = poisson_interval(10);
        assert!((l - 4.795).abs() < 0.01 && (u - 18.39).abs() < 0.02, "{l} {u}");
    }
}
