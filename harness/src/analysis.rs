//! The paper's macroscopic model (Section 4, `world::macroscopic`) fitted to a run, from its
//! recorded moves (`summary.json`) and population (`population.csv`), and its prediction
//! against the run; for a run with auctions also the switched model (separate rates for
//! cells with and without a surplus) from the moves and robot-time recorded per regime.
//! `analysis.json` holds both; `draw` charts them against the run, cell by cell.
//!
//! It reads only a run directory's files, never a run's memory, and prints nothing: `harness
//! analyse` shows the errors side by side.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use world::macroscopic::{self, Auctions, Rate};

use crate::plot::{self, figure};
use scenario::record::Summary;

/// `analysis.json`.
#[derive(Debug, Serialize)]
pub struct Analysis {
    /// The recorded times, at which every model's `predicted` is given.
    pub times: Vec<f64>,
    pub final_counts: Vec<f64>,
    /// One A for the whole run.
    pub constant_rate: ConstantRate,
    /// Null for a run without auctions (passive, baseline) or a summary without regimes.
    pub switched: Option<SwitchedModel>,
}

/// One set of rates and its A.
#[derive(Debug, Serialize)]
pub struct RateSet {
    /// Robot-time per cell the rates are estimated over.
    pub exposure: Vec<f64>,
    pub rates: Vec<Rate>,
    /// A, row by row: dN_i/dt = sum_j A[i][j] N_j.
    pub a: Vec<Vec<f64>>,
}

/// What a model predicts and how far that is from the run.
#[derive(Debug, Serialize)]
pub struct Prediction {
    pub steady_state: Option<Vec<f64>>,
    /// RMSE over cells between the model's steady state and the run's final counts.
    pub steady_vs_final_rmse: Option<f64>,
    /// RMSE over every recorded time and cell between the model integrated from the run's
    /// initial counts and the run.
    pub curve_rmse: f64,
    /// The model's prediction at each recorded time.
    pub predicted: Vec<Vec<f64>>,
}

#[derive(Debug, Serialize)]
pub struct ConstantRate {
    #[serde(flatten)]
    pub rates: RateSet,
    #[serde(flatten)]
    pub prediction: Prediction,
}

/// The switched model; its steady state is the mean over the last 10 of 200 auction periods.
#[derive(Debug, Serialize)]
pub struct SwitchedModel {
    pub auctions: Auctions,
    /// Rates out of a cell with a surplus at the last auction.
    pub surplus: RateSet,
    /// Rates out of a cell without one.
    pub no_surplus: RateSet,
    #[serde(flatten)]
    pub prediction: Prediction,
}

impl RateSet {
    fn new(exposure: Vec<f64>, model: &macroscopic::Model) -> RateSet {
        let a = &model.a;
        RateSet { exposure, rates: model.rates.clone(), a: (0..a.nrows()).map(|i| (0..a.ncols()).map(|j| a[(i, j)]).collect()).collect() }
    }
}

impl Prediction {
    fn new(steady_state: Option<Vec<f64>>, predicted: Vec<Vec<f64>>, counts: &[Vec<f64>]) -> Prediction {
        let last = counts.last().map(std::slice::from_ref).unwrap_or_default();
        Prediction {
            steady_vs_final_rmse: steady_state.as_ref().map(|s| macroscopic::rmse_between(std::slice::from_ref(s), last)),
            steady_state,
            curve_rmse: macroscopic::rmse_between(&predicted, counts),
            predicted,
        }
    }
}

/// A run's analysis, with what it was made from.
#[derive(Debug)]
pub struct Fitted {
    pub summary: Summary,
    pub analysis: Analysis,
    /// The run's counts per cell at each recorded time.
    pub counts: Vec<Vec<f64>>,
    /// Moves between cells the constant-rate model was fitted to, and over how many edges.
    pub moves: u64,
    pub edges: usize,
}

/// Fit both models to the run in `dir`.
pub fn fit(dir: &Path) -> anyhow::Result<Fitted> {
    let summary_path = dir.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("cannot read `{}`: is `{}` a run directory?", summary_path.display(), dir.display()))?;
    let summary: Summary = serde_json::from_str(&text).with_context(|| format!("`{}` is not a run summary", summary_path.display()))?;
    let record = plot::read_record(&dir.join("population.csv"))?;
    if record.t.len() < 2 {
        bail!("`{}` has fewer than two rows: the run is too short to fit rates", dir.join("population.csv").display());
    }
    let (times, counts) = (record.t, record.counts);
    let cells = summary.desired.len();
    if counts.iter().any(|c| c.len() != cells) {
        bail!("`{}` and `{}` disagree on the number of cells", dir.join("population.csv").display(), summary_path.display());
    }
    let initial = &counts[0];

    let model = macroscopic::estimate(cells, &summary.transitions, &times, &counts);
    let steady = macroscopic::steady_state(&model.a, initial.iter().sum());
    let constant_rate = ConstantRate {
        rates: RateSet::new(macroscopic::exposure(&times, &counts, cells), &model),
        prediction: Prediction::new(steady, macroscopic::integrate(&model.a, initial, &times), &counts),
    };

    let switched = match &summary.regimes {
        Some(r) => {
            if r.surplus.exposure.len() != cells || r.no_surplus.exposure.len() != cells {
                bail!("`{}`: `regimes` does not have the {cells} cells of `desired`", summary_path.display());
            }
            let model = macroscopic::estimate_switched(cells, &r.surplus, &r.no_surplus);
            let auctions = Auctions { period: r.auction_period, delay: r.decision_delay };
            let desired: Vec<f64> = summary.desired.iter().map(|&d| f64::from(d)).collect();
            let steady = macroscopic::steady_state_switched(&model, &desired, auctions, initial);
            let predicted = macroscopic::integrate_switched(&model, &desired, auctions, initial, &times);
            Some(SwitchedModel {
                auctions,
                surplus: RateSet::new(r.surplus.exposure.clone(), &model.surplus),
                no_surplus: RateSet::new(r.no_surplus.exposure.clone(), &model.no_surplus),
                prediction: Prediction::new(steady, predicted, &counts),
            })
        }
        None => None,
    };

    let moves: u64 = constant_rate.rates.rates.iter().map(|r| r.moves).sum();
    let edges = constant_rate.rates.rates.len();
    let analysis = Analysis { final_counts: counts.last().cloned().unwrap_or_default(), times, constant_rate, switched };
    Ok(Fitted { summary, analysis, counts, moves, edges })
}

/// Write `analysis.json` into the run directory `dir`; its path.
pub fn write(dir: &Path, analysis: &Analysis) -> anyhow::Result<PathBuf> {
    let out = dir.join("analysis.json");
    std::fs::write(&out, serde_json::to_string_pretty(analysis)?).with_context(|| format!("cannot write `{}`", out.display()))?;
    Ok(out)
}

/// One chart per cell, laid out like the cells (top row first): the run's count, the
/// constant-rate model's and the switched model's, against time. Writes
/// `plots/analysis.{png,svg}`.
pub fn draw(dir: &Path, fitted: &Fitted) -> anyhow::Result<Vec<PathBuf>> {
    let Fitted { summary, analysis, counts, .. } = fitted;
    // The layout comes from the run's scenario; without it, one row of cells.
    let scenario = plot::read_run(dir).map(|(s, _)| s).ok();
    let cells = summary.desired.len();
    let (cols, rows) = scenario.map_or((cells, 1), |s| (s.flow.cols as usize, s.flow.rows as usize));
    let curve = |values: &[Vec<f64>], c: usize| analysis.times.iter().zip(values).map(|(&t, n)| (t, n[c])).collect::<Vec<_>>();
    let mut panels = Vec::new();
    for row in (0..rows).rev() {
        for col in 0..cols {
            let c = row * cols + col;
            if c >= cells {
                continue;
            }
            let first = panels.is_empty();
            let label = |s: &str| if first { s.to_string() } else { String::new() };
            let mut series = vec![figure::Series::line(label("run"), curve(counts, c), 7)];
            series.push(figure::Series::line(label("constant-rate model"), curve(&analysis.constant_rate.prediction.predicted, c), 0));
            if let Some(s) = &analysis.switched {
                let mut line = figure::Series::line(label("switched model"), curve(&s.prediction.predicted, c), 1);
                line.dashed = true;
                series.push(line);
            }
            panels.push(figure::Lines {
                title: format!("cell {c} (desired {})", summary.desired[c]),
                x_desc: "t".into(),
                y_desc: "robots".into(),
                series,
                ..figure::Lines::default()
            });
        }
    }
    let fig = figure::Panels {
        title: format!("Macroscopic models against the run: {} (seed {}, N = {})", summary.scenario, summary.seed, summary.robots),
        cols,
        panels,
    };
    figure::save(&fig, &dir.join("plots"), "analysis", (1200, 1000))
}
