//! `harness analyse RUN_DIR`: fit the paper's macroscopic model (Section 4) to a run, from
//! its recorded moves (`summary.json`) and population (`population.csv`), and compare its
//! prediction with the run; for a run with auctions also fit the switched model (separate
//! rates for cells with and without a surplus, `world::macroscopic`) from the moves and
//! robot-time recorded per regime (`crate::analysis`). Writes both into `analysis.json` in
//! the run directory, prints their errors side by side and charts them.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::analysis::{self, Prediction};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A run directory (of `harness run` or one run of a sweep).
    pub run_dir: PathBuf,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let dir = &args.run_dir;
    let fitted = analysis::fit(dir)?;
    let out = analysis::write(dir, &fitted.analysis)?;
    let figure = |v: Option<f64>| v.filter(|v| v.is_finite()).map_or("undefined".to_string(), |v| format!("{v:.2}"));
    let row = |name: &str, p: &Prediction| format!("  {name:<14}{:>12}{:>24}", figure(Some(p.curve_rmse)), figure(p.steady_vs_final_rmse));
    println!("{}: macroscopic models fitted to {} moves between cells over {} edges", dir.display(), fitted.moves, fitted.edges);
    println!("  {:<14}{:>12}{:>24}", "model", "curve RMSE", "steady vs final RMSE");
    println!("{}", row("constant-rate", &fitted.analysis.constant_rate.prediction));
    match &fitted.analysis.switched {
        Some(s) => println!("{}", row("switched", &s.prediction)),
        None => println!("  {:<14}(not fitted: no regimes in summary.json, as in a run without auctions)", "switched"),
    }
    let files = analysis::draw(dir, &fitted)?;
    println!("  written to {}, plotted in {}", out.display(), files.first().map_or(String::new(), |f| f.display().to_string()));
    Ok(ExitCode::SUCCESS)
}
