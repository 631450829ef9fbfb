//! The in-process speed benchmark, shared by `harness bench` and `cargo bench -p harness`:
//! times whole runs of a scenario with no output and reports robot-substeps per second.

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crate::inproc::{self, RunError};
use scenario::Resolved;
use scenario::record::NullSink;

/// One timed run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub wall_s: f64,
    pub robot_substeps: u64,
    pub rmse_final: f64,
}

impl Timing {
    pub fn per_second(&self) -> f64 {
        self.robot_substeps as f64 / self.wall_s
    }
}

/// Run `resolved` `repeat` times, single-threaded, and time each run.
pub fn time_runs(resolved: &Resolved, repeat: u32) -> Result<Vec<Timing>, RunError> {
    let s = &resolved.scenario;
    let stop = AtomicBool::new(false);
    (0..repeat.max(1))
        .map(|_| {
            let start = Instant::now();
            let summary = inproc::run_in_process(s, &resolved.source, &mut NullSink, &stop)?;
            let wall_s = start.elapsed().as_secs_f64();
            let robot_substeps = u64::from(s.robots) * summary.ticks * u64::from(s.physics.substeps);
            Ok(Timing { wall_s, robot_substeps, rmse_final: summary.rmse_final })
        })
        .collect()
}

/// The report lines for a set of timings.
pub fn report(resolved: &Resolved, timings: &[Timing]) -> String {
    let s = &resolved.scenario;
    let mut walls: Vec<f64> = timings.iter().map(|t| t.wall_s).collect();
    walls.sort_by(f64::total_cmp);
    let best = timings.iter().map(Timing::per_second).fold(0.0, f64::max);
    let median = walls[walls.len() / 2];
    format!(
        "{} in-process: N = {}, t_end = {}, {} runs: wall median {:.3} s (min {:.3}, max {:.3}), {:.1} M robot-substeps/s best, final RMSE {:.2}\n",
        resolved.source,
        s.robots,
        s.t_end,
        timings.len(),
        median,
        walls[0],
        walls[walls.len() - 1],
        best / 1e6,
        timings[0].rmse_final,
    )
}
