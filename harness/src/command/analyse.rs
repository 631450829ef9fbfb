//! `harness analyse RUN_DIR`: fit the paper's macroscopic model (Section 4) to a run, from
//! its recorded moves (`summary.json`) and population (`population.csv`), and compare its
//! prediction with the run; writes `analysis.json` into the run directory.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use serde::Serialize;
use world::macroscopic::{self, Rate};

use crate::record::Summary;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A run directory (of `harness run` or one run of a sweep).
    pub run_dir: PathBuf,
}

#[derive(Debug, Serialize)]
struct Analysis {
    model: &'static str,
    /// Robot-time per cell over the record.
    exposure: Vec<f64>,
    rates: Vec<Rate>,
    /// A, row by row: dN_i/dt = sum_j A[i][j] N_j.
    a: Vec<Vec<f64>>,
    steady_state: Option<Vec<f64>>,
    final_counts: Vec<f64>,
    /// RMSE over cells between the model's steady state and the run's final counts.
    steady_vs_final_rmse: Option<f64>,
    /// RMSE over every recorded time and cell between the model integrated from the run's
    /// initial counts and the run.
    curve_rmse: f64,
    /// The model's prediction at each recorded time.
    times: Vec<f64>,
    predicted: Vec<Vec<f64>>,
}

/// The times and per-cell counts of `population.csv`.
fn read_population(path: &Path) -> anyhow::Result<(Vec<f64>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().with_context(|| format!("`{}` is empty", path.display()))?;
    let first_cell = header.split(',').position(|h| h == "cell_0").with_context(|| format!("`{}` has no cell_0 column", path.display()))?;
    let (mut times, mut counts) = (Vec::new(), Vec::new());
    for (k, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        let bad = || format!("`{}` line {}: not a population row", path.display(), k + 2);
        let t: f64 = fields.first().and_then(|v| v.parse().ok()).with_context(bad)?;
        let n: Vec<f64> =
            fields[first_cell.min(fields.len())..].iter().map(|v| v.parse::<f64>()).collect::<Result<_, _>>().with_context(bad)?;
        times.push(t);
        counts.push(n);
    }
    if times.len() < 2 {
        bail!("`{}` has fewer than two rows: the run is too short to fit rates", path.display());
    }
    Ok((times, counts))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let dir = &args.run_dir;
    let summary_path = dir.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("cannot read `{}`: is `{}` a run directory?", summary_path.display(), dir.display()))?;
    let summary: Summary = serde_json::from_str(&text).with_context(|| format!("`{}` is not a run summary", summary_path.display()))?;
    let (times, counts) = read_population(&dir.join("population.csv"))?;
    let cells = summary.desired.len();
    if counts.iter().any(|c| c.len() != cells) {
        bail!("`{}` and `{}` disagree on the number of cells", dir.join("population.csv").display(), summary_path.display());
    }
    let model = macroscopic::estimate(cells, &summary.transitions, &times, &counts);
    let total: f64 = counts[0].iter().sum();
    let steady = macroscopic::steady_state(&model.a, total);
    let predicted = macroscopic::integrate(&model.a, &counts[0], &times);
    let final_counts = counts.last().cloned().unwrap_or_default();
    let analysis = Analysis {
        model: "constant-rate",
        exposure: macroscopic::exposure(&times, &counts, cells),
        rates: model.rates.clone(),
        a: (0..cells).map(|i| (0..cells).map(|j| model.a[(i, j)]).collect()).collect(),
        steady_vs_final_rmse: steady
            .as_ref()
            .map(|s| macroscopic::rmse_between(std::slice::from_ref(s), std::slice::from_ref(&final_counts))),
        steady_state: steady,
        final_counts,
        curve_rmse: macroscopic::rmse_between(&predicted, &counts),
        times,
        predicted,
    };
    let out = dir.join("analysis.json");
    std::fs::write(&out, serde_json::to_string_pretty(&analysis)?).with_context(|| format!("cannot write `{}`", out.display()))?;
    println!(
        "{}: constant-rate model from {} moves over {} edges: model vs run RMSE {:.2} over the record; steady state vs final counts RMSE {}",
        dir.display(),
        analysis.rates.iter().map(|r| r.moves).sum::<u64>(),
        analysis.rates.len(),
        analysis.curve_rmse,
        analysis.steady_vs_final_rmse.map_or("undefined (the cells do not all exchange robots)".to_string(), |v| format!("{v:.2}"))
    );
    println!("  written to {}", out.display());
    Ok(ExitCode::SUCCESS)
}
