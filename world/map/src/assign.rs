//! The optimal assignment of robots to cells for the paper's comparison baseline: every
//! robot gets a target cell so that cell i receives exactly `capacity[i]` robots and the total
//! straight-line distance from each robot to its cell's target point is the least possible.
//!
//! It is a transportation problem with few sinks (the cells), solved exactly by successive
//! shortest augmenting paths. Robots are added one at a time, in id order; placing one may
//! push already placed robots on along a chain of cells (robot a into full cell 1, whose
//! robot b moves to cell 2, ... until a cell with room). The cheapest such chain is a shortest
//! path over the K cells, whose edge c -> c' costs the least extra distance of moving one of
//! c's robots to c'. The assignment stays optimal for the robots placed so far after every
//! step (no negative cycle appears), so the last step leaves an optimal one. Cost: O(N (N K +
//! K^3)): a few milliseconds at N = 500, K = 16.

use crate::map::{CellId, Point};

/// Why no assignment exists.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AssignError {
    #[error("{capacity} places in the cells for {robots} robots: they must be equal")]
    Mismatch { capacity: u64, robots: usize },
    #[error("{targets} target points for {cells} cell capacities")]
    Shape { targets: usize, cells: usize },
    #[error("robot {0}'s position is not finite")]
    NotFinite(usize),
}

/// Assign each robot (at `positions`) to a cell (target point `targets[c]`, room for
/// `capacity[c]` robots), minimising the total distance. Deterministic: ties go to the lower
/// cell id.
pub fn assign(positions: &[Point], targets: &[Point], capacity: &[u32]) -> Result<Vec<CellId>, AssignError> {
    let k = targets.len();
    if capacity.len() != k {
        return Err(AssignError::Shape { targets: k, cells: capacity.len() });
    }
    let total: u64 = capacity.iter().map(|&c| u64::from(c)).sum();
    if total != positions.len() as u64 {
        return Err(AssignError::Mismatch { capacity: total, robots: positions.len() });
    }
    if let Some(i) = positions.iter().position(|p| !p.x.is_finite() || !p.y.is_finite()) {
        return Err(AssignError::NotFinite(i));
    }
    let d = |r: usize, c: usize| (positions[r] - targets[c]).norm();
    let mut cell_of: Vec<usize> = Vec::with_capacity(positions.len());
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
    // Per augmentation: the cheapest move of one of c's robots to c', and which robot.
    let mut edge = vec![(f64::INFINITY, usize::MAX); k * k];
    let mut dist = vec![f64::INFINITY; k];
    let mut via: Vec<Option<(usize, usize)>> = vec![None; k];

    for r in 0..positions.len() {
        for e in edge.iter_mut() {
            *e = (f64::INFINITY, usize::MAX);
        }
        for (c, robots) in members.iter().enumerate() {
            for &m in robots {
                let here = d(m, c);
                for c2 in 0..k {
                    if c2 != c {
                        let extra = d(m, c2) - here;
                        let slot = &mut edge[c * k + c2];
                        if extra < slot.0 || (extra == slot.0 && m < slot.1) {
                            *slot = (extra, m);
                        }
                    }
                }
            }
        }
        for c in 0..k {
            dist[c] = d(r, c);
            via[c] = None;
        }
        // Bellman-Ford over the cells; edges may be negative but no cycle is.
        for _ in 0..k {
            let mut changed = false;
            for c in 0..k {
                if !dist[c].is_finite() {
                    continue;
                }
                for c2 in 0..k {
                    let (w, m) = edge[c * k + c2];
                    if w.is_finite() && dist[c] + w < dist[c2] - 1e-12 {
                        dist[c2] = dist[c] + w;
                        via[c2] = Some((c, m));
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let end = (0..k)
            .filter(|&c| (members[c].len() as u64) < u64::from(capacity[c]))
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(a.cmp(&b)))
            .ok_or(AssignError::Mismatch { capacity: total, robots: positions.len() })?;
        // Walk the chain back: each displaced robot moves on to the next cell.
        let mut c = end;
        let mut guard = 0;
        while let Some((from, m)) = via[c] {
            members[from].retain(|&x| x != m);
            members[c].push(m);
            cell_of[m] = c;
            c = from;
            guard += 1;
            if guard > k {
                break;
            }
        }
        members[c].push(r);
        cell_of.push(c);
    }
    Ok(cell_of.into_iter().map(|c| CellId(c as u32)).collect())
}

/// The total distance of an assignment.
pub fn cost(positions: &[Point], targets: &[Point], cells: &[CellId]) -> f64 {
    positions.iter().zip(cells).map(|(p, c)| (p - targets[c.index()]).norm()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point {
        Point::new(x, y)
    }

    /// The least cost over every assignment, by enumeration (small cases only).
    fn brute_force(positions: &[Point], targets: &[Point], capacity: &[u32]) -> f64 {
        fn go(r: usize, positions: &[Point], targets: &[Point], room: &mut [u32], acc: f64, best: &mut f64) {
            if r == positions.len() {
                *best = best.min(acc);
                return;
            }
            for c in 0..targets.len() {
                if room[c] > 0 {
                    room[c] -= 1;
                    go(r + 1, positions, targets, room, acc + (positions[r] - targets[c]).norm(), best);
                    room[c] += 1;
                }
            }
        }
        let mut best = f64::INFINITY;
        go(0, positions, targets, &mut capacity.to_vec(), 0.0, &mut best);
        best
    }

    #[test]
    fn a_hand_checked_case_is_solved_optimally() {
        // Two cells at x = 0 and x = 10, one place each. Greedy in id order would put robot 0
        // (at x = 4) into the near cell 0 and robot 1 (at x = 1) into cell 1: 4 + 9 = 13.
        // The optimum swaps them: robot 0 -> cell 1 (6), robot 1 -> cell 0 (1): 7.
        let positions = [p(4.0, 0.0), p(1.0, 0.0)];
        let targets = [p(0.0, 0.0), p(10.0, 0.0)];
        let cells = assign(&positions, &targets, &[1, 1]).expect("assignment");
        assert_eq!(cells, vec![CellId(1), CellId(0)]);
        assert!((cost(&positions, &targets, &cells) - 7.0).abs() < 1e-12);
    }

    #[test]
    fn random_small_cases_match_exhaustive_search() {
        // A fixed linear congruential sequence: deterministic, no dependency.
        let mut state = 12345u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..60 {
            let k = 2 + case % 3;
            let n = 3 + case % 5;
            let targets: Vec<Point> = (0..k).map(|_| p(next() * 80.0, next() * 80.0)).collect();
            let positions: Vec<Point> = (0..n).map(|_| p(next() * 80.0, next() * 80.0)).collect();
            let mut capacity = vec![0u32; k];
            for _ in 0..n {
                capacity[(next() * k as f64) as usize % k] += 1;
            }
            let cells = assign(&positions, &targets, &capacity).expect("assignment");
            for (c, &room) in capacity.iter().enumerate() {
                assert_eq!(cells.iter().filter(|x| x.index() == c).count() as u32, room, "case {case}: cell {c} filled exactly");
            }
            let got = cost(&positions, &targets, &cells);
            let best = brute_force(&positions, &targets, &capacity);
            assert!((got - best).abs() < 1e-9, "case {case}: cost {got} against the optimum {best}");
        }
    }

    #[test]
    fn mismatched_capacities_and_bad_positions_are_errors() {
        let t = [p(0.0, 0.0), p(1.0, 1.0)];
        assert_eq!(assign(&[p(0.0, 0.0)], &t, &[1, 1]), Err(AssignError::Mismatch { capacity: 2, robots: 1 }));
        assert_eq!(assign(&[p(0.0, 0.0)], &t, &[1]), Err(AssignError::Shape { targets: 2, cells: 1 }));
        assert_eq!(assign(&[p(f64::NAN, 0.0)], &t, &[1, 0]), Err(AssignError::NotFinite(0)));
    }
}
