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
//!
//! The switched model: one constant A describes a passive swarm, but a controlled robot leaves
//! only a cell that had a surplus at the last auction, so the rates out of a cell depend on
//! its regime. The switched model has two rate sets, `a_ij^+` for a cell i with a surplus and
//! `a_ij^-` for one without, each estimated as above from the robot-time and the moves the
//! run recorded in that regime (`metrics::RegimeCounts`), and so two matrices A^+ and A^-.
//! Between auctions `dE[N]/dt = A(s) E[N]`, where column i of A(s) (cell i's outflows) is
//! column i of A^+ if `s_i` and of A^- otherwise; at each auction every `s_i = E[N_i] >
//! N-bar_i` is re-evaluated from the model's own expected counts and takes effect one
//! decision delay later, as the controller's decisions do.

use std::collections::BTreeSet;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::metrics::{RegimeTally, Transition};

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
    estimate_with_exposure(cells, transitions, &exposure(times, counts, cells))
}

/// Estimate the rates and A from moves between cells and the robot-time `exposure` per cell
/// they happened in (a cell missing from `exposure` has none).
pub fn estimate_with_exposure(cells: usize, transitions: &[Transition], exposure: &[f64]) -> Model {
    let mut a = DMatrix::zeros(cells, cells);
    let mut rates = Vec::new();
    for t in transitions {
        let (Some(from), Some(to)) = (t.from, t.to) else { continue };
        let (i, j) = (from as usize, to as usize);
        if i >= cells || j >= cells || i == j {
            continue;
        }
        let exp = exposure.get(i).copied().unwrap_or(0.0);
        let rate = if exp > 0.0 { t.count as f64 / exp } else { 0.0 };
        let (lower, upper) = poisson_interval(t.count);
        // With no robot-time nothing is known: [0, infinity).
        let per = |v: f64| {
            if exp > 0.0 {
                v / exp
            } else if v == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        };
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
    if a.shape() != (n.len(), n.len()) {
        return out;
    }
    let mut t = first;
    out.push(n.as_slice().to_vec());
    for &target in &times[1..] {
        rk4(a, &mut n, target - t);
        t = target;
        out.push(n.as_slice().to_vec());
    }
    out
}

/// Advance `n` by `span` time units of `dN/dt = A N` (RK4, steps of at most 0.1); an infinite
/// or NaN span leaves NaN.
fn rk4(a: &DMatrix<f64>, n: &mut DVector<f64>, span: f64) {
    if !span.is_finite() {
        n.fill(f64::NAN);
        return;
    }
    let steps = (span.abs() / 0.1).ceil().max(1.0) as usize;
    let h = span / steps as f64;
    for _ in 0..steps {
        let k1 = a * &*n;
        let k2 = a * (&*n + &k1 * (h / 2.0));
        let k3 = a * (&*n + &k2 * (h / 2.0));
        let k4 = a * (&*n + &k3 * h);
        *n += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
}

/// The switched model: one constant-rate model per regime of the cell moved from.
#[derive(Debug, Clone, PartialEq)]
pub struct Switched {
    /// Rates out of a cell that had a surplus at the last auction.
    pub surplus: Model,
    /// Rates out of a cell that had none.
    pub no_surplus: Model,
}

impl Switched {
    /// A for the regimes `surplus` (one flag per cell): column i, cell i's outflows, from A^+
    /// where `surplus[i]` and from A^- elsewhere. Its columns sum to zero as both A's do.
    pub fn matrix(&self, surplus: &[bool]) -> DMatrix<f64> {
        let mut a = self.no_surplus.a.clone();
        for (i, _) in surplus.iter().enumerate().filter(|(_, s)| **s) {
            if i < a.ncols() && i < self.surplus.a.ncols() && a.nrows() == self.surplus.a.nrows() {
                a.set_column(i, &self.surplus.a.column(i));
            }
        }
        a
    }
}

/// Estimate the switched model from a run's robot-time and moves per regime. Both rate sets
/// list the same edges: an edge seen in one regime only gets a rate of zero, with its
/// interval, in the other.
pub fn estimate_switched(cells: usize, surplus: &RegimeTally, no_surplus: &RegimeTally) -> Switched {
    let edges: BTreeSet<(u32, u32)> = surplus.moves.iter().chain(&no_surplus.moves).filter_map(|t| Some((t.from?, t.to?))).collect();
    let fit = |tally: &RegimeTally| {
        let moves: Vec<Transition> = edges
            .iter()
            .map(|&(from, to)| {
                let count = tally.moves.iter().filter(|t| t.from == Some(from) && t.to == Some(to)).map(|t| t.count).sum();
                Transition { from: Some(from), to: Some(to), count }
            })
            .collect();
        estimate_with_exposure(cells, &moves, &tally.exposure)
    };
    Switched { surplus: fit(surplus), no_surplus: fit(no_surplus) }
}

/// When a switched model's regimes change: an auction at every multiple of `period` (the
/// run's T_a), whose regimes take effect `delay` after it (one control period: the bids of
/// an auction tick are decided on at the next tick).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Auctions {
    pub period: f64,
    pub delay: f64,
}

impl Auctions {
    /// Whether auctions happen at all: a finite, positive period.
    fn valid(&self) -> bool {
        self.period.is_finite() && self.period > 0.0
    }
}

/// Integrate the switched model from `initial` at `times[0]`, reporting E[N] at every time.
/// Every cell starts in the no-surplus regime (every robot starts with the task STAY). At each
/// auction time at or after `times[0]` each cell's regime is re-evaluated as `E[N_i] >
/// desired_i` from the model's own counts, and it takes effect `auctions.delay` (clamped to
/// the period) later; between those events RK4 integrates with `Switched::matrix`. Without a
/// valid period the regimes never change. Empty if the sizes of `initial` and the model
/// disagree.
pub fn integrate_switched(model: &Switched, desired: &[f64], auctions: Auctions, initial: &[f64], times: &[f64]) -> Vec<Vec<f64>> {
    let cells = initial.len();
    let mut out = Vec::with_capacity(times.len());
    let Some(&first) = times.first() else { return out };
    if model.surplus.a.shape() != (cells, cells) || model.no_surplus.a.shape() != (cells, cells) {
        return out;
    }
    let mut n = DVector::from_column_slice(initial);
    let mut a = model.matrix(&vec![false; cells]);
    let valid = auctions.valid();
    let delay = auctions.delay.clamp(0.0, auctions.period.max(0.0));
    // The next auction, by index (its time is index * period, an exact multiple), and the
    // regimes decided at the last one with the time they take effect.
    let auction_at = |k: f64| if valid { k * auctions.period } else { f64::INFINITY };
    let mut next = if valid { (first / auctions.period).ceil().max(0.0) } else { 0.0 };
    let mut pending: Option<(f64, Vec<bool>)> = None;
    let mut t = first;
    out.push(n.as_slice().to_vec());
    for &target in &times[1..] {
        loop {
            let auction = auction_at(next);
            // A decision takes effect before the next auction is held (at the same time if the
            // delay is a whole period).
            let effect = pending.as_ref().map(|(at, _)| *at).filter(|at| *at <= auction);
            let event = effect.unwrap_or(auction);
            // So does a time that is not finite (a broken record): its prediction is NaN.
            if !target.is_finite() || event.is_nan() || event > target {
                break;
            }
            rk4(&a, &mut n, event - t);
            t = event;
            if effect.is_some()
                && let Some((_, surplus)) = pending.take()
            {
                a = model.matrix(&surplus);
            } else {
                let surplus = (0..cells).map(|i| desired.get(i).is_some_and(|&d| n[i] > d)).collect();
                pending = Some((auction + delay, surplus));
                next += 1.0;
            }
        }
        rk4(&a, &mut n, target - t);
        t = target;
        out.push(n.as_slice().to_vec());
    }
    out
}

/// The switched model's steady state. Its regimes may keep switching, so it need not have a
/// fixed point: the steady state is the time average of E[N] over the last 10 of 200 auction
/// periods integrated from `initial` at t = 0 (midpoint rule, 20 points per period). None
/// without a valid auction period or with sizes that disagree.
pub fn steady_state_switched(model: &Switched, desired: &[f64], auctions: Auctions, initial: &[f64]) -> Option<Vec<f64>> {
    const PERIODS: f64 = 200.0;
    const AVERAGED: usize = 10;
    const POINTS: usize = 20;
    if !auctions.valid() {
        return None;
    }
    let start = PERIODS - AVERAGED as f64;
    let samples = AVERAGED * POINTS;
    let times: Vec<f64> =
        std::iter::once(0.0).chain((0..samples).map(|j| (start + (j as f64 + 0.5) / POINTS as f64) * auctions.period)).collect();
    let path = integrate_switched(model, desired, auctions, initial, &times);
    let tail = path.get(1..).filter(|p| !p.is_empty())?;
    let mean = (0..initial.len()).map(|c| tail.iter().map(|n| n[c]).sum::<f64>() / tail.len() as f64).collect::<Vec<f64>>();
    mean.iter().all(|v| v.is_finite()).then_some(mean)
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

    /// Rates per robot of the two-cell chain, `[regime][cell]` (regime 0 = no surplus), for a
    /// move to the other cell.
    type ChainRates = [[f64; 2]; 2];

    /// A two-cell switched chain simulated robot by robot in steps of 0.01, recorded as
    /// `RegimeMetrics` does: a regime per cell from the counts at every auction (every 2 time
    /// units), in force from the next step; left-point robot-time and moves per regime.
    /// Returns the tallies (no surplus, surplus) and the counts at every time unit.
    fn simulate_switched(rates: ChainRates, desired: [u32; 2], robots: usize, t_end: f64) -> ([RegimeTally; 2], Vec<Vec<f64>>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let dt = 0.01;
        let auction_steps = 200;
        let mut cell = vec![0usize; robots];
        let mut in_force = [false; 2];
        let mut decided = None;
        let mut exposure = [[0u64; 2]; 2];
        let mut moves = [[0u64; 2]; 2];
        let mut counts = vec![vec![robots as f64, 0.0]];
        let steps = (t_end / dt).round() as usize;
        for s in 0..steps {
            let n1 = cell.iter().filter(|c| **c == 1).count() as u32;
            let n = [robots as u32 - n1, n1];
            if s % auction_steps == 0 {
                decided = Some([n[0] > desired[0], n[1] > desired[1]]);
            } else if let Some(d) = decided.take() {
                in_force = d;
            }
            for c in 0..2 {
                exposure[usize::from(in_force[c])][c] += u64::from(n[c]);
            }
            for c in cell.iter_mut() {
                let regime = usize::from(in_force[*c]);
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                if u < rates[regime][*c] * dt {
                    moves[regime][*c] += 1;
                    *c = 1 - *c;
                }
            }
            if (s + 1) % 100 == 0 {
                let n1 = cell.iter().filter(|c| **c == 1).count() as f64;
                counts.push(vec![robots as f64 - n1, n1]);
            }
        }
        let tally = |r: usize| RegimeTally {
            exposure: exposure[r].iter().map(|&t| t as f64 * dt).collect(),
            moves: vec![
                Transition { from: Some(0), to: Some(1), count: moves[r][0] },
                Transition { from: Some(1), to: Some(0), count: moves[r][1] },
            ],
        };
        ([tally(0), tally(1)], counts)
    }

    #[test]
    fn rates_of_a_known_switched_chain_come_back_within_their_intervals() {
        // Surplus cells shed robots fast, the others slowly: starting with everyone in cell 0,
        // the counts reach the desired 150 / 250 and then keep crossing it, so every cell
        // spends time in both regimes.
        let truth: ChainRates = [[0.02, 0.01], [0.2, 0.15]];
        let ([no_surplus, surplus], counts) = simulate_switched(truth, [150, 250], 400, 200.0);
        let model = estimate_switched(2, &surplus, &no_surplus);
        for (m, rates) in [(&model.no_surplus, truth[0]), (&model.surplus, truth[1])] {
            assert_eq!(m.rates.len(), 2);
            for (r, truth) in m.rates.iter().zip(rates) {
                assert!(r.moves > 50, "too few moves to test: {r:?}");
                assert!(r.lower <= truth && truth <= r.upper, "{r:?} does not hold {truth}");
            }
            for c in 0..2 {
                assert!(m.a.column(c).sum().abs() < 1e-12);
            }
        }
        // On the way to the pattern the switched model follows the chain; one constant A,
        // fitted to the same moves and robot-time, does markedly worse. (Later the model keeps
        // crossing the desired counts in a cycle whose phase the chain's noise soon forgets,
        // so only the approach is compared.)
        let counts = &counts[..=20];
        let times: Vec<f64> = (0..counts.len()).map(|k| k as f64).collect();
        let auctions = Auctions { period: 2.0, delay: 0.01 };
        let switched = integrate_switched(&model, &[150.0, 250.0], auctions, &counts[0], &times);
        let all: Vec<Transition> = [&surplus, &no_surplus].iter().flat_map(|t| t.moves.clone()).collect();
        let total: Vec<f64> = (0..2).map(|c| surplus.exposure[c] + no_surplus.exposure[c]).collect();
        let constant = integrate(&estimate_with_exposure(2, &all, &total).a, &counts[0], &times);
        let (e_switched, e_constant) = (rmse_between(&switched, counts), rmse_between(&constant, counts));
        assert!(e_switched < 0.5 * e_constant, "switched RMSE {e_switched} vs constant {e_constant}");
    }

    #[test]
    fn an_edge_seen_in_one_regime_only_gets_a_zero_rate_in_the_other() {
        let moves = vec![Transition { from: Some(0), to: Some(1), count: 4 }, Transition { from: Some(1), to: Some(0), count: 2 }];
        let seen = RegimeTally { exposure: vec![10.0, 10.0], moves };
        let unseen = RegimeTally { exposure: vec![20.0, 0.0], moves: vec![] };
        let model = estimate_switched(2, &seen, &unseen);
        assert_eq!(model.surplus.rates.len(), 2);
        let r = &model.no_surplus.rates[0];
        assert_eq!((r.from, r.to, r.moves, r.rate, r.lower), (0, 1, 0, 0.0, 0.0));
        assert!((r.upper - 3.689 / 20.0).abs() < 1e-3, "{r:?}");
        // Cell 1 never was in that regime: nothing is known of its rate.
        let r = &model.no_surplus.rates[1];
        assert_eq!((r.rate, r.lower, r.upper), (0.0, 0.0, f64::INFINITY));
    }

    /// A with rate `a01` from cell 0 to 1 and `a10` back.
    fn chain(a01: f64, a10: f64) -> DMatrix<f64> {
        DMatrix::from_row_slice(2, 2, &[-a01, a10, a01, -a10])
    }

    fn model(a: DMatrix<f64>) -> Model {
        Model { rates: Vec::new(), a }
    }

    #[test]
    fn a_switched_model_with_the_same_rates_in_both_regimes_is_the_constant_model() {
        let a = chain(0.1, 0.05);
        let switched = Switched { surplus: model(a.clone()), no_surplus: model(a.clone()) };
        let times: Vec<f64> = (0..=60).map(f64::from).collect();
        let auctions = Auctions { period: 10.0, delay: 0.1 };
        let s = integrate_switched(&switched, &[100.0, 200.0], auctions, &[300.0, 0.0], &times);
        let c = integrate(&a, &[300.0, 0.0], &times);
        assert_eq!(s.len(), 61);
        assert!(rmse_between(&s, &c) < 1e-9, "{}", rmse_between(&s, &c));
        let steady = steady_state_switched(&switched, &[100.0, 200.0], auctions, &[300.0, 0.0]).expect("steady state");
        assert!((steady[0] - 100.0).abs() < 1e-6 && (steady[1] - 200.0).abs() < 1e-6, "{steady:?}");
    }

    #[test]
    fn regimes_switch_at_each_auction_one_delay_late() {
        // Only a surplus cell 0 sheds robots, at ln 2 per time unit: 100 robots, 60 desired.
        // Auctions every 1, effective 0.25 later. Until 0.25 every cell has no surplus (nobody
        // moves); the auction at 0 found 100 > 60, so from 0.25 N0 halves every time unit;
        // the auction at 1 finds 100 * 2^-0.75 = 59.5 < 60, so at 1.25 (N0 = 50) it stops.
        let switched = Switched { surplus: model(chain(std::f64::consts::LN_2, 0.0)), no_surplus: model(chain(0.0, 0.0)) };
        let auctions = Auctions { period: 1.0, delay: 0.25 };
        let times = [0.0, 0.25, 0.75, 1.0, 1.25, 3.0, 40.0];
        let path = integrate_switched(&switched, &[60.0, 40.0], auctions, &[100.0, 0.0], &times);
        let expected = [100.0, 100.0, 100.0 * 0.5f64.sqrt(), 100.0 * 2f64.powf(-0.75), 50.0, 50.0, 50.0];
        for ((n, want), t) in path.iter().zip(expected).zip(times) {
            assert!((n[0] - want).abs() < 1e-4, "N0({t}) = {} instead of {want}", n[0]);
            assert!((n[0] + n[1] - 100.0).abs() < 1e-9);
        }
        let steady = steady_state_switched(&switched, &[60.0, 40.0], auctions, &[100.0, 0.0]).expect("steady state");
        assert!((steady[0] - 50.0).abs() < 1e-4, "{steady:?}");
        // The matrix of mixed regimes takes each column from its own cell's regime.
        let mixed = switched.matrix(&[true, false]);
        assert_eq!(mixed.column(0), switched.surplus.a.column(0));
        assert_eq!(mixed.column(1), switched.no_surplus.a.column(1));
        // Without a valid period nothing ever switches: nobody moves.
        let never = Auctions { period: 0.0, delay: 0.25 };
        assert_eq!(integrate_switched(&switched, &[60.0, 40.0], never, &[100.0, 0.0], &[0.0, 5.0])[1], vec![100.0, 0.0]);
        assert_eq!(steady_state_switched(&switched, &[60.0, 40.0], never, &[100.0, 0.0]), None);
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
