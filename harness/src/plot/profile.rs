//! The plots of `harness profile`, read back from its output directory into `<dir>/plots/`:
//! - `latency`: every hop's percentile curve, one panel per hop and a line per swarm size, on
//!   HDR's percentile axis (0% to the maximum, the tail stretched) against a log time;
//! - `scaling`: the tick's p50 and p99 against the swarm size, log-log, beside the machine's
//!   bare wake-up limit for the same sizes;
//! - `timeline-n<N>`: each run's ticks one by one: the whole exchange and its phases, with
//!   the auction ticks and any missed commands marked.
//!
//! It reads only `profile.json` and each size's `n<N>/timeline.csv`, with its own structs that
//! take the fields they chart and ignore the rest, so a profile from another version or
//! machine plots the same. It draws; what a profile measures is `command/profile.rs`'s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use plotters::chart::SeriesLabelPosition;
use serde::Deserialize;

use super::figure::{self, Lines, Panels, Scale, Series};

/// The hops in the order a tick goes through them, each with what it measures.
const HOPS: [(&str, &str); 7] = [
    ("sample", "world to robot"),
    ("compute", "sample in to command out"),
    ("command", "robot to world"),
    ("bid", "a cell-mate's bid to its round"),
    ("round", "own bid to its round"),
    ("integrate", "World::advance"),
    ("tick", "the whole exchange"),
];

/// Panels of the latency chart to a row, and each panel's size in pixels.
const PANEL_COLS: usize = 4;
const PANEL: (u32, u32) = (360, 330);
const WIDE: (u32, u32) = (900, 560);
const TIMELINE: (u32, u32) = (1200, 600);

/// `profile.json`, the parts charted.
#[derive(Debug, Clone, Deserialize)]
struct Profile {
    scenario: String,
    #[serde(default)]
    machine: Machine,
    rows: Vec<Row>,
}

#[derive(Debug, Clone, Default, Deserialize)]
struct Machine {
    #[serde(default)]
    cpu: String,
    #[serde(default)]
    cores: usize,
}

/// One swarm size.
#[derive(Debug, Clone, Deserialize)]
struct Row {
    robots: u32,
    /// The bare wake-up limit's tick.
    bare: Percentiles,
    hops: BTreeMap<String, Percentiles>,
}

/// A hop's figures, in microseconds.
#[derive(Debug, Clone, Deserialize)]
struct Percentiles {
    #[serde(default)]
    count: u64,
    p50_us: f64,
    #[serde(default)]
    p90_us: f64,
    p99_us: f64,
    #[serde(default)]
    p999_us: f64,
    #[serde(default)]
    max_us: f64,
    /// (quantile, microseconds), rising; absent in profiles written before it existed.
    #[serde(default)]
    curve: Vec<(f64, f64)>,
}

impl Percentiles {
    /// The percentile curve: the stored one, or for an older profile the few percentiles it
    /// has; empty for a hop that recorded nothing.
    fn curve(&self) -> Vec<(f64, f64)> {
        if !self.curve.is_empty() {
            self.curve.clone()
        } else if self.count > 0 {
            vec![(0.5, self.p50_us), (0.9, self.p90_us), (0.99, self.p99_us), (0.999, self.p999_us), (1.0, self.max_us)]
        } else {
            Vec::new()
        }
    }
}

impl Profile {
    /// Where it ran, for titles: the scenario, the core count and the CPU.
    fn context(&self) -> String {
        match (self.machine.cores, self.machine.cpu.as_str()) {
            (0, "") => self.scenario.clone(),
            (0, cpu) => format!("{}, {cpu}", self.scenario),
            (cores, "") => format!("{}, {cores} cores", self.scenario),
            (cores, cpu) => format!("{}, {cores} cores ({cpu})", self.scenario),
        }
    }
}

/// Draw a profile directory's charts into `<dir>/plots/`; returns the files written. A size
/// without `timeline.csv` gets no timeline.
pub fn draw(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let profile = read_profile(&dir.join("profile.json"))?;
    let out = dir.join("plots");
    let mut files = Vec::new();
    if let Some(fig) = latency(&profile) {
        let rows = fig.panels.len().div_ceil(fig.cols) as u32;
        let size = (PANEL.0 * fig.cols as u32, PANEL.1 * rows + 40);
        files.extend(figure::save(&fig, &out, "latency", size)?);
    }
    if !profile.rows.is_empty() {
        files.extend(figure::save(&scaling(&profile), &out, "scaling", WIDE)?);
    }
    for row in &profile.rows {
        let path = dir.join(format!("n{}", row.robots)).join("timeline.csv");
        if !path.exists() {
            continue;
        }
        let ticks = read_timeline(&path)?;
        files.extend(figure::save(&timeline(&profile, row.robots, &ticks), &out, &format!("timeline-n{}", row.robots), TIMELINE)?);
    }
    Ok(files)
}

fn read_profile(path: &Path) -> anyhow::Result<Profile> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`: is it a profile directory?", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("`{}` is not what `harness profile` writes", path.display()))
}

/// One panel per hop that has a curve, in the tick's order (hops this file does not know come
/// last), a line per swarm size; `None` if no hop has one.
fn latency(profile: &Profile) -> Option<Panels> {
    let mut names: Vec<(String, String)> = HOPS.iter().map(|(n, what)| (n.to_string(), format!("{n}: {what}"))).collect();
    for name in profile.rows.iter().flat_map(|r| r.hops.keys()) {
        if !names.iter().any(|(n, _)| n == name) {
            names.push((name.clone(), name.clone()));
        }
    }
    let panels: Vec<Lines> = names
        .iter()
        .filter_map(|(name, title)| {
            let series: Vec<Series> = profile
                .rows
                .iter()
                .enumerate()
                .filter_map(|(i, r)| {
                    let curve = r.hops.get(name)?.curve();
                    (!curve.is_empty()).then(|| Series::line(format!("N = {}", r.robots), curve, i))
                })
                .collect();
            (!series.is_empty()).then(|| Lines {
                title: title.clone(),
                x_desc: "percentile".into(),
                y_desc: "latency (log scale)".into(),
                series,
                x_scale: Scale::Percentile,
                y_scale: Scale::Log(duration),
                // The curves end high at the maximum: the lower right is empty.
                legend: SeriesLabelPosition::LowerRight,
                ..Lines::default()
            })
        })
        .collect();
    if panels.is_empty() {
        return None;
    }
    Some(Panels { title: format!("Latency percentiles per hop: {}", profile.context()), cols: panels.len().min(PANEL_COLS), panels })
}

/// The tick's p50 and p99 against N, the swarm's solid and the bare wake-up limit's dashed.
fn scaling(profile: &Profile) -> Lines {
    let n = |r: &Row| f64::from(r.robots);
    let tick = |r: &Row| r.hops.get("tick").map(|t| (t.p50_us, t.p99_us));
    let line = |label: &str, points: Vec<(f64, f64)>, colour: usize, dashed: bool| {
        let mut s = Series::line(label, points, colour);
        s.markers = true;
        s.dashed = dashed;
        s
    };
    let rows = &profile.rows;
    Lines {
        title: format!("Tick time against swarm size: {}", profile.context()),
        x_desc: "swarm size N (robots, log scale)".into(),
        y_desc: "time per tick (log scale)".into(),
        series: vec![
            line("swarm, tick p50", rows.iter().filter_map(|r| Some((n(r), tick(r)?.0))).collect(), 0, false),
            line("swarm, tick p99", rows.iter().filter_map(|r| Some((n(r), tick(r)?.1))).collect(), 3, false),
            line("bare wake-up limit, p50", rows.iter().map(|r| (n(r), r.bare.p50_us)).collect(), 0, true),
            line("bare wake-up limit, p99", rows.iter().map(|r| (n(r), r.bare.p99_us)).collect(), 3, true),
        ],
        x_scale: Scale::Log(count),
        y_scale: Scale::Log(duration),
        legend: SeriesLabelPosition::UpperLeft,
        ..Lines::default()
    }
}

/// One tick of `timeline.csv`, times in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Tick {
    tick: f64,
    answer_us: f64,
    barrier_us: f64,
    collect_us: f64,
    integrate_us: f64,
    tick_us: f64,
    misses: f64,
    auction: bool,
}

/// The columns of `timeline.csv` charted, in the order of `Tick`'s fields.
const TIMELINE_COLUMNS: [&str; 8] = ["tick", "answer_us", "barrier_us", "collect_us", "integrate_us", "tick_us", "misses", "auction"];

/// Read a `timeline.csv`. A last row cut short (the run stopped mid-write) is left out.
fn read_timeline(path: &Path) -> anyhow::Result<Vec<Tick>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines.next().with_context(|| format!("`{}` is empty", path.display()))?.split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.trim() == name)
            .with_context(|| format!("`{}` has no `{name}` column: is it a profiled run's timeline.csv?", path.display()))
    };
    let cols: Vec<usize> = TIMELINE_COLUMNS.iter().map(|c| col(c)).collect::<anyhow::Result<_>>()?;
    let rows: Vec<&str> = lines.collect();
    let mut ticks = Vec::with_capacity(rows.len());
    for (k, line) in rows.iter().enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        let parsed: Option<Vec<f64>> = cols.iter().map(|&c| fields.get(c).and_then(|f| f.trim().parse().ok())).collect();
        match parsed {
            Some(v) if fields.len() == header.len() => ticks.push(Tick {
                tick: v[0],
                answer_us: v[1],
                barrier_us: v[2],
                collect_us: v[3],
                integrate_us: v[4],
                tick_us: v[5],
                misses: v[6],
                auction: v[7] != 0.0,
            }),
            _ if k + 1 == rows.len() => break,
            _ => bail!("`{}` line {}: not a timeline row of {} numbers", path.display(), k + 2, header.len()),
        }
    }
    Ok(ticks)
}

/// One run's ticks: the exchange bold, its phases pale beneath, auction ticks and ticks with
/// misses as dots on the exchange.
fn timeline(profile: &Profile, robots: u32, ticks: &[Tick]) -> Lines {
    let curve = |f: fn(&Tick) -> f64| ticks.iter().map(|t| (t.tick, f(t))).collect::<Vec<_>>();
    let pale = |label: &str, f: fn(&Tick) -> f64, colour: usize| {
        let mut s = Series::line(label, curve(f), colour);
        s.light = true;
        s
    };
    let mut barrier = pale("barrier: Ready and Go (auction ticks)", |t| t.barrier_us, 4);
    // The barrier is only waited for on auction ticks, so its line is mostly broken by zeros.
    barrier.markers = true;
    let mut series = vec![
        pale("answer: samples out, robots woken", |t| t.answer_us, 1),
        pale("collect: commands in", |t| t.collect_us, 2),
        barrier,
        pale("integrate: World::advance", |t| t.integrate_us, 5),
        Series::line("tick: the whole exchange", curve(|t| t.tick_us), 0),
    ];
    let auctions: Vec<(f64, f64)> = ticks.iter().filter(|t| t.auction).map(|t| (t.tick, t.tick_us)).collect();
    let missed: Vec<(f64, f64)> = ticks.iter().filter(|t| t.misses > 0.0).map(|t| (t.tick, t.tick_us)).collect();
    let misses: f64 = ticks.iter().map(|t| t.misses).sum();
    let (n_auctions, n_missed) = (auctions.len(), missed.len());
    if !auctions.is_empty() {
        series.push(Series::dots("auction tick", auctions, 7));
    }
    if !missed.is_empty() {
        series.push(Series::dots(format!("tick with misses ({misses} robot-ticks in all)"), missed, 3));
    }
    let plural = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
    let misses_text = if n_missed == 0 { "no misses".to_string() } else { plural(n_missed, "tick") + " with misses" };
    Lines {
        title: format!(
            "Per-tick timeline: {}, N = {robots} ({}, {}, {misses_text})",
            profile.scenario,
            plural(ticks.len(), "tick"),
            plural(n_auctions, "auction tick")
        ),
        x_desc: "tick".into(),
        y_desc: "time in the tick (log scale)".into(),
        series,
        x_scale: Scale::Whole,
        y_scale: Scale::Log(duration),
        legend: SeriesLabelPosition::UpperRight,
        ..Lines::default()
    }
}

/// A tick label for microseconds, with its unit: `500 µs`, `2 ms`, `1.5 s`.
fn duration(us: f64) -> String {
    match us {
        us if us >= 1e6 => format!("{} s", number(us / 1e6)),
        us if us >= 1e3 => format!("{} ms", number(us / 1e3)),
        us => format!("{} µs", number(us)),
    }
}

/// A tick label for a count of robots.
fn count(n: f64) -> String {
    number(n)
}

/// `v` to three significant digits, without trailing zeros.
fn number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    let text = format!("{v:.decimals$}");
    if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.').to_string() } else { text }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantiles `harness profile` samples.
    const QUANTILES: [f64; 14] = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99, 0.995, 0.999, 0.9995, 0.9999, 0.99999, 1.0];

    /// A hop whose latency is `base_us` at the median and grows tenfold into the tail.
    fn hop(base_us: f64) -> serde_json::Value {
        let curve: Vec<(f64, f64)> = QUANTILES.iter().map(|&q| (q, base_us * (0.5 + 10.0 * q.powi(8)))).collect();
        serde_json::json!({
            "count": 1000, "mean_us": base_us, "p50_us": base_us, "p90_us": 2.0 * base_us, "p99_us": 5.0 * base_us,
            "p999_us": 9.0 * base_us, "max_us": 10.5 * base_us, "curve": curve,
        })
    }

    /// A profile of two sizes: every hop but `bid` (empty, as when no auction ran) with a
    /// curve, a hop this module does not know, and a timeline for the first size only.
    fn synthetic(dir: &Path) {
        let rows: Vec<serde_json::Value> = [10u32, 100]
            .iter()
            .map(|&n| {
                let k = f64::from(n);
                serde_json::json!({
                    "robots": n, "ticks": 60, "ticks_per_s": 1e6 / (10.0 * k), "startup_s": 0.1, "ratio_p50": 1.5,
                    "misses": 1, "bare": hop(5.0 * k),
                    "hops": {
                        "sample": hop(2.0 * k), "compute": hop(1.0), "command": hop(3.0 * k),
                        "bid": { "count": 0, "mean_us": 0.0, "p50_us": 0.0, "p90_us": 0.0, "p99_us": 0.0, "p999_us": 0.0, "max_us": 0.0 },
                        "round": hop(100.0 * k), "integrate": hop(0.2 * k), "tick": hop(10.0 * k), "newhop": hop(7.0),
                    },
                })
            })
            .collect();
        let profile = serde_json::json!({
            "scenario": "ring", "machine": { "cpu": "Test CPU", "cores": 2, "kernel": "6.0" }, "rows": rows, "extra": true,
        });
        std::fs::write(dir.join("profile.json"), serde_json::to_string_pretty(&profile).expect("json")).expect("profile.json");
        std::fs::create_dir_all(dir.join("n10")).expect("n10");
        let mut csv = String::from("tick,t,answer_us,barrier_us,collect_us,integrate_us,tick_us,awaited,misses,auction\n");
        for tick in 0..60u32 {
            let auction = tick % 20 == 0;
            let barrier = if auction { 900 } else { 0 };
            let misses = u32::from(tick == 33) * 2;
            let collect = 80 + (tick * 37) % 50 + 4000 * misses;
            csv.push_str(&format!(
                "{tick},{},30,{barrier},{collect},4,{},10,{misses},{}\n",
                f64::from(tick) * 0.1,
                30 + barrier + collect,
                u8::from(auction)
            ));
        }
        // The run stopped mid-write: a last row cut short.
        csv.push_str("60,6.0,31,0");
        std::fs::write(dir.join("n10/timeline.csv"), csv).expect("timeline.csv");
    }

    #[test]
    fn a_profile_directory_gets_latency_scaling_and_a_timeline_per_run_with_one() {
        let dir = tempfile::tempdir().expect("temporary directory");
        synthetic(dir.path());
        let files = draw(dir.path()).expect("the profile draws");
        let plots = dir.path().join("plots");
        for name in ["latency", "scaling", "timeline-n10"] {
            for ext in ["png", "svg"] {
                assert!(files.contains(&plots.join(format!("{name}.{ext}"))), "{name}.{ext} is not among {files:?}");
            }
            let png = std::fs::read(plots.join(format!("{name}.png"))).expect("png");
            assert!(png.len() > 5_000 && png.starts_with(b"\x89PNG\r\n\x1a\n"), "{name}.png is not a drawn PNG ({} bytes)", png.len());
        }
        // N = 100 has no timeline.csv, so no timeline.
        assert!(!plots.join("timeline-n100.png").exists());
        assert_eq!(files.len(), 6);
        let svg = |name: &str| std::fs::read_to_string(plots.join(format!("{name}.svg"))).expect("svg");
        let latency = svg("latency");
        for text in ["N = 10", "N = 100", "99.9%", "max", "sample: world to robot", "newhop", "ms", "µs"] {
            assert!(latency.contains(text), "latency.svg has no `{text}`");
        }
        // The bid hop recorded nothing: no panel.
        assert!(!latency.contains("bid:"), "latency.svg has a panel for the empty hop");
        let scaling = svg("scaling");
        for text in ["swarm, tick p50", "bare wake-up limit, p99", "swarm size N"] {
            assert!(scaling.contains(text), "scaling.svg has no `{text}`");
        }
        let timeline = svg("timeline-n10");
        for text in ["60 ticks", "3 auction ticks", "1 tick with misses", "2 robot-ticks", "tick: the whole exchange"] {
            assert!(timeline.contains(text), "timeline-n10.svg has no `{text}`");
        }
    }

    #[test]
    fn a_timeline_row_broken_before_the_last_is_an_error() {
        let dir = tempfile::tempdir().expect("temporary directory");
        let path = dir.path().join("timeline.csv");
        let header = "tick,t,answer_us,barrier_us,collect_us,integrate_us,tick_us,awaited,misses,auction\n";
        std::fs::write(&path, format!("{header}0,0.1,1,0,2,3,4,10,0,1\n1,0.2,x\n2,0.3,1,0,2,3,4,10,0,0\n")).expect("write");
        let err = read_timeline(&path).expect_err("a broken middle row");
        assert!(err.to_string().contains("line 3"), "{err}");
        std::fs::write(&path, format!("{header}0,0.1,1,0,2,3,4,10,0,1\n1,0.2,5,0,6,7,8,10,1,0\n")).expect("write");
        let ticks = read_timeline(&path).expect("a whole timeline");
        assert_eq!(ticks.len(), 2);
        assert_eq!(
            ticks[1],
            Tick {
                tick: 1.0,
                answer_us: 5.0,
                barrier_us: 0.0,
                collect_us: 6.0,
                integrate_us: 7.0,
                tick_us: 8.0,
                misses: 1.0,
                auction: false
            }
        );
    }

    #[test]
    fn an_old_profile_without_curves_charts_its_percentiles() {
        let p: Percentiles =
            serde_json::from_str(r#"{"count": 5, "mean_us": 2, "p50_us": 1, "p90_us": 2, "p99_us": 3, "p999_us": 4, "max_us": 5}"#)
                .expect("percentiles");
        assert_eq!(p.curve(), vec![(0.5, 1.0), (0.9, 2.0), (0.99, 3.0), (0.999, 4.0), (1.0, 5.0)]);
        let empty: Percentiles = serde_json::from_str(r#"{"count": 0, "p50_us": 0, "p99_us": 0}"#).expect("percentiles");
        assert!(empty.curve().is_empty());
    }

    #[test]
    fn tick_labels_carry_their_unit_and_no_trailing_zeros() {
        assert_eq!(duration(0.5), "0.5 µs");
        assert_eq!(duration(20.0), "20 µs");
        assert_eq!(duration(500.0), "500 µs");
        assert_eq!(duration(2000.0), "2 ms");
        assert_eq!(duration(50_000.0), "50 ms");
        assert_eq!(duration(1.5e6), "1.5 s");
        assert_eq!(count(1000.0), "1000");
        assert_eq!(count(20.0), "20");
    }
}
