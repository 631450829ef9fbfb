//! Plots of runs and sweeps, as PNG and SVG (and a GIF of a run), into `<dir>/plots/`:
//! - a run: the final population desired vs achieved over the cells (`population`), the RMSE
//!   over time (`rmse`), the cumulative control effort per robot over time (`effort`), the swarm
//!   over the flow at its last snapshot (`swarm`) and an animation of its snapshots
//!   (`swarm.gif`);
//! - a sweep: RMSE and effort over time with one line per grid point (mean over seeds), and
//!   the final RMSE over the grid (`final_rmse`): against the parameter for a one-key grid, or
//!   as a map over (omega, eps) for an `flow.omega` x `flow.eps` grid;
//! - a profile (`harness profile`): the hops' latency percentiles, the tick against the swarm
//!   size and each run's per-tick timeline, in `profile`;
//! - an FTLE field (`harness ftle`, the report's Case III): a heat map under the cell
//!   boundaries, in `ftle`.
//!
//! Everything is read back from the files a run writes (a sweep's index is `crate::sweep`'s
//! `SweepIndex`), so a run directory from either mode, a sweep's or one copied from another
//! machine plots the same. Nothing here runs anything or writes results.

pub mod figure;
pub mod ftle;
pub mod profile;

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::sweep::{self, SweepIndex};
use figure::{CellValues, GridValues, Lines, MODES, Series, Swarm};
use scenario::record::Summary;
use scenario::{self, Overrides, Scenario};

/// Chart sizes in pixels.
const WIDE: (u32, u32) = (900, 560);
const SQUARE: (u32, u32) = (760, 620);

/// The two quantities charted against time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverTime {
    Rmse,
    Effort,
}

impl OverTime {
    /// A chart of this quantity against time for `of` (a run, a sweep, a case).
    pub fn chart(self, of: &str, series: Vec<Series>) -> Lines {
        let (title, y_desc) = match self {
            OverTime::Rmse => ("Population RMSE", "RMSE (robots per cell)"),
            OverTime::Effort => ("Cumulative control effort per robot", "mean integral of |u| dt (length units)"),
        };
        Lines { title: format!("{title}: {of}"), x_desc: "t (time units)".into(), y_desc: y_desc.into(), series, ..Lines::default() }
    }

    /// The file stem of its chart.
    pub fn stem(self) -> &'static str {
        match self {
            OverTime::Rmse => "rmse",
            OverTime::Effort => "effort",
        }
    }
}

/// `population.csv`, column by column.
#[derive(Debug, Clone, Default)]
pub struct Record {
    pub t: Vec<f64>,
    pub rmse: Vec<f64>,
    pub effort: Vec<f64>,
    /// N_i per row.
    pub counts: Vec<Vec<f64>>,
}

/// Read a run's `population.csv`.
pub fn read_record(path: &Path) -> anyhow::Result<Record> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().with_context(|| format!("`{}` is empty", path.display()))?.split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("`{}` has no `{name}` column: is it a population.csv?", path.display()))
    };
    let (t, rmse, effort, first_cell) = (col("t")?, col("rmse")?, col("effort_mean")?, col("cell_0")?);
    let mut rec = Record::default();
    for (k, line) in lines.enumerate() {
        let bad = || format!("`{}` line {}: not a population row", path.display(), k + 2);
        let fields: Vec<f64> = line.split(',').map(str::parse).collect::<Result<_, _>>().with_context(bad)?;
        if fields.len() != header.len() {
            // A row cut short by a crash mid-write: everything before it stands.
            if lines_left_after(&text, k) {
                bail!("{}: {} fields where the header has {}", bad(), fields.len(), header.len());
            }
            break;
        }
        if !fields[t].is_finite() || rec.t.last().is_some_and(|&last| fields[t] < last) {
            bail!("`{}` line {}: the time is not finite or goes backwards", path.display(), k + 2);
        }
        rec.t.push(fields[t]);
        rec.rmse.push(fields[rmse]);
        rec.effort.push(fields[effort]);
        rec.counts.push(fields[first_cell..].to_vec());
    }
    Ok(rec)
}

/// Whether data row `k` (0-based) is followed by another non-empty line.
fn lines_left_after(text: &str, k: usize) -> bool {
    text.lines().skip(k + 2).any(|l| !l.trim().is_empty())
}

/// One snapshot: the time and every robot's position and index into `MODES`.
pub type Frame = (f64, Vec<(f64, f64, usize)>);

/// Read `snapshots.csv`: the frames in time order.
pub fn read_snapshots(path: &Path) -> anyhow::Result<Vec<Frame>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut frames: Vec<Frame> = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || format!("`{}` line {}: expected t,robot,x,y,mode", path.display(), k + 1);
        if f.len() != 5 {
            bail!(bad());
        }
        let (t, x, y): (f64, f64, f64) =
            (f[0].parse().with_context(bad)?, f[2].parse().with_context(bad)?, f[3].parse().with_context(bad)?);
        let mode = MODES.iter().position(|(name, _)| *name == f[4]).with_context(bad)?;
        match frames.last_mut() {
            Some((ft, robots)) if *ft == t => robots.push((x, y, mode)),
            _ => frames.push((t, vec![(x, y, mode)])),
        }
    }
    Ok(frames)
}

/// A run directory's scenario and summary.
pub fn read_run(dir: &Path) -> anyhow::Result<(Scenario, Summary)> {
    let summary_path = dir.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("cannot read `{}`: is `{}` a run directory?", summary_path.display(), dir.display()))?;
    let summary: Summary = serde_json::from_str(&text).with_context(|| format!("`{}` is not a run summary", summary_path.display()))?;
    let scenario_path = dir.join("scenario.toml");
    let resolved = scenario::resolve(Some(&scenario_path.display().to_string()), &Overrides::default())
        .with_context(|| format!("cannot read the run's scenario `{}`", scenario_path.display()))?;
    Ok((resolved.scenario, summary))
}

/// Plot a run or a sweep directory (a sweep has `sweep.json`); returns the files written.
pub fn plot_dir(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if dir.join("sweep.json").exists() {
        plot_sweep(dir)
    } else if dir.join("summary.json").exists() {
        plot_run(dir)
    } else if dir.join("profile.json").exists() {
        profile::draw(dir)
    } else {
        bail!(
            "`{}` is neither a run directory (no summary.json), a sweep directory (no sweep.json) nor a profile (no profile.json)",
            dir.display()
        )
    }
}

/// A scenario's length and time units: metres and seconds for a gridded flow (data are in SI),
/// the paper's dimensionless units for eq. (2).
pub fn units(scenario: &scenario::Scenario) -> (&'static str, &'static str) {
    match scenario.flow.kind {
        scenario::FlowKind::Gridded => ("m", "s"),
        scenario::FlowKind::MultiGyre => ("length units", "time units"),
    }
}

/// Plot one run into `<dir>/plots/`.
pub fn plot_run(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let (scenario, summary) = read_run(dir)?;
    let record = read_record(&dir.join("population.csv"))?;
    let map = scenario.cell_map().with_context(|| format!("the scenario of `{}` has no valid cell map", dir.display()))?;
    let out = dir.join("plots");
    let name = format!("{} (seed {}, N = {})", scenario.name, scenario.seed, scenario.robots);
    let units = units(&scenario);
    let mut files = Vec::new();

    let desired: Vec<f64> = summary.desired.iter().map(|&n| f64::from(n)).collect();
    let achieved: Vec<f64> = summary.population_final.iter().map(|&n| f64::from(n)).collect();
    let population = CellValues {
        title: format!("Population per cell: {name}"),
        map: map.clone(),
        panels: vec![
            ("desired".into(), desired),
            (format!("achieved at t = {:.0} (RMSE {:.2})", summary.t_reached, summary.rmse_final), achieved),
        ],
        value_desc: "robots per cell".into(),
        length_unit: units.0,
    };
    files.extend(figure::save(&population, &out, "population", (1000, 540))?);

    for (what, values) in [(OverTime::Rmse, &record.rmse), (OverTime::Effort, &record.effort)] {
        let curve = record.t.iter().copied().zip(values.iter().copied()).collect();
        let mut chart = what.chart(&name, vec![Series::line(controller_label(&scenario), curve, 0)]);
        chart.x_desc = format!("t ({})", units.1);
        if let OverTime::Effort = what {
            chart.y_desc = format!("mean integral of |u| dt ({})", units.0);
        }
        // Faults as marked times: "kill 12" at the time of a kill of 12 robots.
        chart.marks = summary.faults.iter().map(|f| (f.at, format!("{} {} robots", f.kind.name(), f.robots.len()))).collect();
        files.extend(figure::save(&chart, &out, what.stem(), WIDE)?);
    }

    let snapshots = dir.join("snapshots.csv");
    if snapshots.exists() {
        let frames = read_snapshots(&snapshots)?;
        let flow = scenario.build_flow().with_context(|| format!("the scenario of `{}` has no flow to draw", dir.display()))?;
        let swarm = |(t, robots): &Frame| Swarm {
            title: name.clone(),
            map: &map,
            flow: flow.as_ref(),
            t: *t,
            robots: robots.clone(),
            length_unit: units.0,
        };
        if let Some(last) = frames.last() {
            files.extend(figure::save(&swarm(last), &out, "swarm", SQUARE)?);
            let all: Vec<Swarm> = frames.iter().map(swarm).collect();
            files.push(figure::save_gif(&all, &out.join("swarm.gif"), (600, 490), 250)?);
        }
    }
    Ok(files)
}

/// Several runs' RMSE and effort over time on one chart each, into `out`.
pub fn compare_runs(dirs: &[PathBuf], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut rmse = Vec::new();
    let mut effort = Vec::new();
    for (i, dir) in dirs.iter().enumerate() {
        let (scenario, _) = read_run(dir)?;
        let record = read_record(&dir.join("population.csv"))?;
        let name = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
        let label = format!("{name}: {}", controller_label(&scenario));
        let curve = |v: &[f64]| record.t.iter().copied().zip(v.iter().copied()).collect::<Vec<_>>();
        let mut s = Series::line(label.clone(), curve(&record.rmse), i);
        s.dashed = i >= 10;
        rmse.push(s);
        let mut s = Series::line(label, curve(&record.effort), i);
        s.dashed = i >= 10;
        effort.push(s);
    }
    let of = format!("{} runs", dirs.len());
    let mut files = figure::save(&OverTime::Rmse.chart(&of, rmse), out, "rmse", WIDE)?;
    files.extend(figure::save(&OverTime::Effort.chart(&of, effort), out, "effort", WIDE)?);
    Ok(files)
}

/// The controller in a few words, for legends.
pub fn controller_label(scenario: &Scenario) -> String {
    let c = &scenario.controller;
    match &c.policy {
        agent::config::Policy::Auction => format!("auction, T_c = {}, T_a = {}", c.t_c, c.t_a),
        agent::config::Policy::Passive => "passive (no control)".into(),
        agent::config::Policy::Baseline => "baseline (planned allocation, PID)".into(),
        agent::config::Policy::Named(name) => format!("{name}, T_c = {}, T_a = {}", c.t_c, c.t_a),
    }
}

/// The mean over runs of RMSE and effort against time, and the final RMSEs. Runs that did not
/// complete are left out; the curves cover the times all the completed runs share.
#[derive(Debug, Clone, Default)]
pub struct Mean {
    pub runs: usize,
    pub t: Vec<f64>,
    pub rmse: Vec<f64>,
    pub effort: Vec<f64>,
    pub rmse_final: Vec<f64>,
    pub effort_final: Vec<f64>,
}

impl Mean {
    pub fn of(dirs: &[PathBuf]) -> anyhow::Result<Mean> {
        let mut mean = Mean::default();
        for dir in dirs {
            let Some(summary) = sweep::completed(dir) else { continue };
            let rec = read_record(&dir.join("population.csv"))?;
            if mean.runs == 0 {
                (mean.t, mean.rmse, mean.effort) = (rec.t.clone(), rec.rmse.clone(), rec.effort.clone());
            } else {
                let n = mean.t.len().min(rec.t.len());
                mean.t.truncate(n);
                mean.rmse.truncate(n);
                mean.effort.truncate(n);
                for k in 0..n {
                    mean.rmse[k] += rec.rmse[k];
                    mean.effort[k] += rec.effort[k];
                }
            }
            mean.runs += 1;
            mean.rmse_final.push(summary.rmse_final);
            mean.effort_final.push(summary.effort_mean);
        }
        let n = mean.runs.max(1) as f64;
        mean.rmse.iter_mut().chain(mean.effort.iter_mut()).for_each(|v| *v /= n);
        Ok(mean)
    }

    pub fn rmse_curve(&self) -> Vec<(f64, f64)> {
        self.t.iter().copied().zip(self.rmse.iter().copied()).collect()
    }

    pub fn effort_curve(&self) -> Vec<(f64, f64)> {
        self.t.iter().copied().zip(self.effort.iter().copied()).collect()
    }
}

/// Mean and sample standard deviation (0 for fewer than two values; NaN for none).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    if v.len() < 2 {
        return (mean, 0.0);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    (mean, var.sqrt())
}

/// Each point's mean over its completed runs, in the index's order.
pub fn sweep_means(dir: &Path, index: &SweepIndex) -> anyhow::Result<Vec<Mean>> {
    index.points.iter().map(|p| Mean::of(&p.runs.iter().map(|(_, d)| dir.join(d)).collect::<Vec<_>>())).collect()
}

/// Plot a sweep into `<dir>/plots/`.
pub fn plot_sweep(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let index = sweep::read_index(dir)?;
    let means = sweep_means(dir, &index)?;
    draw_sweep(dir, &index, &means)
}

/// Draw a sweep's charts from its index and means (read once by the caller).
pub fn draw_sweep(dir: &Path, index: &SweepIndex, means: &[Mean]) -> anyhow::Result<Vec<PathBuf>> {
    let out = dir.join("plots");
    let mut files = Vec::new();
    for (what, curve) in [(OverTime::Rmse, Mean::rmse_curve as fn(&Mean) -> Vec<(f64, f64)>), (OverTime::Effort, Mean::effort_curve)] {
        let series = index
            .points
            .iter()
            .zip(means)
            .enumerate()
            .filter(|(_, (_, m))| m.runs > 0)
            .map(|(i, (p, m))| {
                let mut s = Series::line(p.label(&index.keys), curve(m), i);
                s.dashed = i >= 10;
                s
            })
            .collect();
        let chart = what.chart(&format!("sweep {} (mean over seeds)", index.name), series);
        files.extend(figure::save(&chart, &out, what.stem(), WIDE)?);
    }
    if let Some(fig) = final_rmse_map(index, means) {
        files.extend(figure::save(&fig, &out, "final_rmse", SQUARE)?);
    } else if let Some(fig) = final_rmse_line(index, means) {
        files.extend(figure::save(&fig, &out, "final_rmse", WIDE)?);
    }
    Ok(files)
}

/// For a one-key numeric grid: final RMSE (mean and sd over seeds) against the key.
fn final_rmse_line(index: &SweepIndex, means: &[Mean]) -> Option<Lines> {
    let [key] = index.keys.as_slice() else { return None };
    let mut points = Vec::new();
    let mut sd = Vec::new();
    for (p, m) in index.points.iter().zip(means) {
        let x: f64 = p.values[0].parse().ok()?;
        let (mean, s) = mean_sd(&m.rmse_final);
        if mean.is_finite() {
            points.push((x, mean));
            sd.push(s);
        }
    }
    let mut series = Series::line("mean and sd over seeds", points, 0);
    series.sd = Some(sd);
    series.markers = true;
    Some(Lines {
        title: format!("Final RMSE against {key}: sweep {}", index.name),
        x_desc: key.clone(),
        y_desc: "final RMSE (robots per cell)".into(),
        series: vec![series],
        ..Lines::default()
    })
}

/// For a `flow.omega` x `flow.eps` grid: the mean final RMSE over (omega, eps), Fig. 9.
pub fn final_rmse_map(index: &SweepIndex, means: &[Mean]) -> Option<GridValues> {
    let mut keys = index.keys.clone();
    keys.sort();
    if keys != ["flow.eps", "flow.omega"] {
        return None;
    }
    let (ko, ke) = (index.keys.iter().position(|k| k == "flow.omega")?, index.keys.iter().position(|k| k == "flow.eps")?);
    let mut omegas: Vec<f64> = Vec::new();
    let mut epss: Vec<f64> = Vec::new();
    for p in &index.points {
        let (o, e): (f64, f64) = (p.values[ko].parse().ok()?, p.values[ke].parse().ok()?);
        if !omegas.contains(&o) {
            omegas.push(o);
        }
        if !epss.contains(&e) {
            epss.push(e);
        }
    }
    omegas.sort_by(f64::total_cmp);
    epss.sort_by(f64::total_cmp);
    let mut values = vec![vec![None; omegas.len()]; epss.len()];
    for (p, m) in index.points.iter().zip(means) {
        let (o, e): (f64, f64) = (p.values[ko].parse().ok()?, p.values[ke].parse().ok()?);
        let (i, j) = (omegas.iter().position(|&v| v == o)?, epss.iter().position(|&v| v == e)?);
        let (mean, _) = mean_sd(&m.rmse_final);
        values[j][i] = mean.is_finite().then_some(mean);
    }
    Some(GridValues {
        title: format!("Final RMSE over (omega, eps): sweep {}", index.name),
        x_desc: "omega (rad per time unit)".into(),
        y_desc: "eps (length units)".into(),
        xs: omegas.iter().map(|o| format!("{o:.3}")).collect(),
        ys: epss.iter().map(|e| format!("{e}")).collect(),
        values,
        value_desc: "mean final RMSE over seeds".into(),
    })
}
