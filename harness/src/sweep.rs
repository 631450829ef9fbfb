//! Sweeps: one base scenario, a grid of values for any scenario fields, and a number of
//! seeds. Every (point, seed) is one in-process run with its own run directory; runs are
//! spread over the cores, each deterministic by its scenario and seed. A sweep is resumable:
//! a run whose `summary.json` says `completed` is not run again, and a run cut short is run
//! again from scratch. `sweep.csv` (a row per run), `aggregate.csv` (a row per point) and
//! `sweep.json` (`SweepIndex`: the grid and its run directories, which `plot` reads back)
//! are written from the run directories at the end, so they always cover everything done.
//! `execute` is the whole of it as `harness sweep` and `harness reproduce` run it: the runs,
//! with a progress display, then the tables.
//!
//! It draws nothing: charts of a sweep are `plot`'s, made from these files.
//!
//! The sweep file:
//!
//! ```toml
//! name = "tc"                 # names the default output directory (default: the file's stem)
//! base = "ring"               # a built-in scenario or a scenario file (relative to this file)
//! seeds = 5                   # seeds 1..=5, or a list: [1, 2, 7]
//! [set]                       # fields fixed for every run (dotted keys, as with --set)
//! t_end = 100
//! [grid]                      # each key's list of values; the points are every combination
//! "controller.T_c" = [2, 5, 8]
//! desired = ["ring", "block"]
//! ```

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use crate::inproc;
use scenario::record::{RunDir, Status, Summary};
use scenario::{self, Overrides, Resolved};

/// The sweep file, as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: Option<String>,
    #[serde(default = "default_base")]
    base: String,
    #[serde(default = "default_seeds")]
    seeds: Seeds,
    #[serde(default)]
    set: toml::Table,
    grid: toml::Table,
}

fn default_base() -> String {
    scenario::DEFAULT.to_string()
}

fn default_seeds() -> Seeds {
    Seeds::Count(1)
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum Seeds {
    Count(u32),
    List(Vec<u64>),
}

/// One run of the plan.
#[derive(Debug, Clone)]
pub struct Job {
    /// Index of the grid point.
    pub point: usize,
    pub seed: u64,
    /// The run directory.
    pub dir: PathBuf,
    pub resolved: Resolved,
}

/// A sweep, resolved and checked: every run's scenario is valid before anything runs.
#[derive(Debug, Clone)]
pub struct Plan {
    pub name: String,
    /// The grid keys, in order, and each point's values (TOML text).
    pub keys: Vec<String>,
    pub points: Vec<Vec<String>>,
    pub jobs: Vec<Job>,
}

/// Read and resolve the sweep file at `path`, with run directories under `out`.
pub fn plan(path: &Path, out: &Path) -> anyhow::Result<Plan> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read sweep file `{file}`"))?;
    let sweep: SweepFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("sweep file `{file}`: {}", e.message()))?;
    let seeds: Vec<u64> = match &sweep.seeds {
        Seeds::Count(0) => bail!("sweep file `{file}`: `seeds` = 0: give a count of at least 1 or a list of seeds"),
        Seeds::Count(n) => (1..=u64::from(*n)).collect(),
        Seeds::List(l) if l.is_empty() => bail!("sweep file `{file}`: `seeds` is an empty list"),
        Seeds::List(l) => l.clone(),
    };
    if sweep.grid.is_empty() {
        bail!("sweep file `{file}`: `[grid]` is empty: give at least one field and its list of values");
    }
    let mut keys = Vec::new();
    let mut values: Vec<Vec<String>> = Vec::new();
    for (key, v) in &sweep.grid {
        let toml::Value::Array(list) = v else {
            bail!("sweep file `{file}`: grid `{key}` = {v}: give a list of values, e.g. {key} = [{v}]");
        };
        if list.is_empty() {
            bail!("sweep file `{file}`: grid `{key}` has no values");
        }
        keys.push(key.clone());
        values.push(list.iter().map(ToString::to_string).collect());
    }
    // Every combination, the first key varying slowest.
    let mut points: Vec<Vec<String>> = vec![Vec::new()];
    for vals in &values {
        points = points.iter().flat_map(|p| vals.iter().map(move |v| [p.clone(), vec![v.clone()]].concat())).collect();
    }
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let base = if scenario::BUILTIN.iter().any(|(n, _)| *n == sweep.base) {
        sweep.base.clone()
    } else {
        base_dir.join(&sweep.base).display().to_string()
    };
    // Sweeps keep no swarm snapshots (a few MB a run) unless the file asks for them.
    let mut fixed: Vec<String> = vec!["snapshot_every_s=0".into()];
    fixed.extend(flatten("", &sweep.set));
    let mut jobs = Vec::new();
    for (i, point) in points.iter().enumerate() {
        for &seed in &seeds {
            let mut set = fixed.clone();
            set.extend(keys.iter().zip(point).map(|(k, v)| format!("{k}={v}")));
            let overrides = Overrides { seed: Some(seed), robots: None, set, faults: Vec::new() };
            let resolved = scenario::resolve(Some(&base), &overrides).with_context(|| {
                let at: Vec<String> = keys.iter().zip(point).map(|(k, v)| format!("{k} = {v}")).collect();
                format!("sweep file `{file}`: the point {} with seed {seed} is not a valid scenario", at.join(", "))
            })?;
            jobs.push(Job { point: i, seed, dir: out.join(format!("p{i:03}-s{seed}")), resolved });
        }
    }
    let name = sweep.name.clone().unwrap_or_else(|| path.file_stem().map_or("sweep".into(), |s| s.to_string_lossy().into_owned()));
    Ok(Plan { name, keys, points, jobs })
}

/// `[set]` as dotted `key=value` pairs.
fn flatten(prefix: &str, table: &toml::Table) -> Vec<String> {
    let mut out = Vec::new();
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(t) => out.extend(flatten(&key, t)),
            other => out.push(format!("{key}={other}")),
        }
    }
    out
}

/// The summary of a completed run in `dir`, if there is one.
pub fn completed(dir: &Path) -> Option<Summary> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    let summary: Summary = serde_json::from_str(&text).ok()?;
    (summary.status == Status::Completed).then_some(summary)
}

/// What a sweep did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Done {
    pub ran: usize,
    pub skipped: usize,
    pub failed: usize,
    pub interrupted: bool,
}

/// Run every job of `plan` not completed yet, on `workers` threads; `progress(done, failed)`
/// is called after each run. Stops starting runs once `stop` is set.
pub fn run(plan: &Plan, workers: usize, stop: &AtomicBool, progress: &(dyn Fn(usize, usize) + Sync)) -> anyhow::Result<Done> {
    let todo: Vec<&Job> = plan.jobs.iter().filter(|j| completed(&j.dir).is_none()).collect();
    let skipped = plan.jobs.len() - todo.len();
    let next = AtomicUsize::new(0);
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let finished = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..workers.clamp(1, todo.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let Some(job) = todo.get(next.fetch_add(1, Ordering::Relaxed)) else { return };
                    if let Err(e) = run_one(job, stop)
                        && let Ok(mut f) = failures.lock()
                    {
                        f.push(format!("{}: {e:#}", job.dir.display()));
                    }
                    let done = finished.fetch_add(1, Ordering::Relaxed) + 1;
                    let failed = failures.lock().map_or(0, |f| f.len());
                    progress(done, failed);
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap_or_default();
    for f in &failures {
        eprintln!("harness: sweep run failed: {f}");
    }
    let interrupted = stop.load(Ordering::Relaxed);
    Ok(Done { ran: finished.load(Ordering::Relaxed) - failures.len(), skipped, failed: failures.len(), interrupted })
}

fn run_one(job: &Job, stop: &AtomicBool) -> anyhow::Result<()> {
    // A directory without a completed summary is a run cut short: start it afresh.
    if job.dir.exists() {
        std::fs::remove_dir_all(&job.dir).with_context(|| format!("cannot clear `{}`", job.dir.display()))?;
    }
    let s = &job.resolved.scenario;
    let mut sink = RunDir::create(&job.dir, s, s.cell_map()?.len())?;
    // One thread per run: a sweep's parallelism is across its runs.
    inproc::run_in_process(s, &job.resolved.source, 1, &mut sink, stop)?;
    Ok(())
}

/// `sweep.json`: what a sweep ran, written by `harness sweep` beside its tables.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepIndex {
    pub name: String,
    /// The grid keys, in order.
    pub keys: Vec<String>,
    pub points: Vec<SweepPoint>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepPoint {
    /// The values of the keys (TOML text).
    pub values: Vec<String>,
    /// Run directories (relative to the sweep directory) and their seeds.
    pub runs: Vec<(u64, String)>,
}

impl SweepPoint {
    /// `key = value` for every key, shortened to the last part of each key.
    pub fn label(&self, keys: &[String]) -> String {
        keys.iter()
            .zip(&self.values)
            .map(|(k, v)| format!("{} = {}", k.rsplit('.').next().unwrap_or(k), v.trim_matches('"')))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Read a sweep's `sweep.json`.
pub fn read_index(dir: &Path) -> anyhow::Result<SweepIndex> {
    let path = dir.join("sweep.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read `{}`", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not a sweep index", path.display()))
}

/// Write `sweep.csv` and `aggregate.csv` into `out` from the completed runs of `plan`.
pub fn write_tables(plan: &Plan, out: &Path) -> anyhow::Result<()> {
    let header_keys = plan.keys.join(",");
    let mut runs = format!("point,seed,{header_keys},status,rmse_final,rmse_mean,effort_mean,dir\n");
    let mut per_point: Vec<Vec<Summary>> = vec![Vec::new(); plan.points.len()];
    for job in &plan.jobs {
        let values = csv_fields(&plan.points[job.point]);
        let dir = job.dir.file_name().map_or(String::new(), |d| d.to_string_lossy().into_owned());
        match completed(&job.dir) {
            Some(s) => {
                runs.push_str(&format!(
                    "{},{},{values},completed,{},{},{},{dir}\n",
                    job.point, job.seed, s.rmse_final, s.rmse_mean, s.effort_mean
                ));
                per_point[job.point].push(s);
            }
            None => runs.push_str(&format!("{},{},{values},missing,,,,{dir}\n", job.point, job.seed)),
        }
    }
    let mut agg =
        format!("point,{header_keys},runs,rmse_final_mean,rmse_final_sd,rmse_final_min,rmse_final_max,rmse_mean_mean,effort_mean_mean\n");
    for (i, summaries) in per_point.iter().enumerate() {
        let finals: Vec<f64> = summaries.iter().map(|s| s.rmse_final).collect();
        let (mean, sd) = mean_sd(&finals);
        let min = finals.iter().copied().fold(f64::INFINITY, f64::min);
        let max = finals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let tail = mean_sd(&summaries.iter().map(|s| s.rmse_mean).collect::<Vec<_>>()).0;
        let effort = mean_sd(&summaries.iter().map(|s| s.effort_mean).collect::<Vec<_>>()).0;
        let show = |v: f64| if v.is_finite() { v.to_string() } else { String::new() };
        agg.push_str(&format!(
            "{i},{},{},{},{},{},{},{},{}\n",
            csv_fields(&plan.points[i]),
            summaries.len(),
            show(mean),
            show(sd),
            show(min),
            show(max),
            show(tail),
            show(effort)
        ));
    }
    let index = SweepIndex {
        name: plan.name.clone(),
        keys: plan.keys.clone(),
        points: plan
            .points
            .iter()
            .enumerate()
            .map(|(i, values)| SweepPoint {
                values: values.clone(),
                runs: plan
                    .jobs
                    .iter()
                    .filter(|j| j.point == i)
                    .map(|j| (j.seed, j.dir.file_name().map_or(String::new(), |d| d.to_string_lossy().into_owned())))
                    .collect(),
            })
            .collect(),
    };
    std::fs::write(out.join("sweep.json"), serde_json::to_string_pretty(&index)?)
        .with_context(|| format!("cannot write `{}`", out.join("sweep.json").display()))?;
    std::fs::write(out.join("sweep.csv"), runs).with_context(|| format!("cannot write `{}`", out.join("sweep.csv").display()))?;
    std::fs::write(out.join("aggregate.csv"), agg).with_context(|| format!("cannot write `{}`", out.join("aggregate.csv").display()))?;
    Ok(())
}

/// Run what `plan` still has to do into `out` on `workers` threads, with a progress bar on a
/// terminal (plain lines otherwise, nothing if `quiet`), then write the sweep's tables.
pub fn execute(plan: &Plan, out: &Path, workers: usize, quiet: bool, stop: &AtomicBool) -> anyhow::Result<Done> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let todo = plan.jobs.iter().filter(|j| completed(&j.dir).is_none()).count() as u64;
    let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(todo);
        let style = indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} runs, ETA {eta}  {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
        bar.set_style(style.progress_chars("=> "));
        bar
    });
    let progress = |done: usize, failed: usize| {
        if let Some(bar) = &bar {
            bar.set_position(done as u64);
            bar.set_message(format!("{failed} failed"));
        } else if !quiet && (done as u64 == todo || done.is_multiple_of(10)) {
            eprintln!("harness: sweep `{}` {done}/{todo} runs, {failed} failed", plan.name);
        }
    };
    let done = run(plan, workers, stop, &progress)?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    write_tables(plan, out)?;
    Ok(done)
}

/// Values as CSV fields: quoted when they hold a comma or a quote.
fn csv_fields(values: &[String]) -> String {
    values
        .iter()
        .map(|v| if v.contains(',') || v.contains('"') { format!("\"{}\"", v.replace('"', "\"\"")) } else { v.clone() })
        .collect::<Vec<_>>()
        .join(",")
}

/// Mean and sample standard deviation (NaN where undefined).
fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { f64::NAN };
    (mean, sd)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_sd() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((s - 1.2909944487358056).abs() < 1e-12);
        assert!(mean_sd(&[5.0]).1.is_nan());
    }

    #[test]
    fn values_with_commas_are_quoted() {
        assert_eq!(csv_fields(&["2".into(), "[1, 2]".into(), "\"ring\"".into()]), "2,\"[1, 2]\",\"\"\"ring\"\"\"");
    }
}
