//! A finished run's frames for `harness view`: from `run.mcap` where there is one (its
//! `/world/state` and `/faults`), else from `population.csv` (every record period) with the
//! positions of the latest `snapshots.csv` snapshot at or before each row, and the faults
//! and lost robots of `summary.json`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail};
use serde::Deserialize;

use super::{Frame, Note, mode_names};

#[derive(Deserialize)]
struct StateIn {
    tick: u64,
    t: f64,
    rmse: f64,
    population: Vec<u32>,
    outside: u32,
    quarantined: u32,
    x: Vec<f64>,
    y: Vec<f64>,
    mode: Vec<String>,
}

#[derive(Deserialize)]
struct LogIn {
    level: u8,
    message: String,
}

/// Every robot's x, y and mode index at one snapshot.
type Positions = (Vec<f64>, Vec<f64>, Vec<u8>);

fn index_of(names: &[&str], name: &str) -> u8 {
    names.iter().position(|n| *n == name).unwrap_or(names.len() - 2) as u8
}

/// The frames and notes of the finished run in `dir` (of scenario `scenario`), and which
/// files they came from.
pub fn load(dir: &Path, scenario: &scenario::Scenario) -> anyhow::Result<(Vec<Frame>, Vec<Note>, &'static str)> {
    let names = mode_names();
    let mcap_path = dir.join("run.mcap");
    if mcap_path.is_file() {
        let bytes = std::fs::read(&mcap_path).with_context(|| format!("cannot read `{}`", mcap_path.display()))?;
        let dt_ns = scenario.physics.control_dt() * 1e9;
        let (mut frames, mut notes) = (Vec::new(), Vec::new());
        for m in mcap::MessageStream::new(&bytes).with_context(|| format!("`{}` is no MCAP file", mcap_path.display()))? {
            let m = m.with_context(|| format!("cannot read `{}`", mcap_path.display()))?;
            match m.channel.topic.as_str() {
                "/world/state" => {
                    let s: StateIn = serde_json::from_slice(&m.data)
                        .with_context(|| format!("`{}`: a state this build cannot read", mcap_path.display()))?;
                    frames.push(Frame {
                        tick: s.tick,
                        t: s.t,
                        rmse: s.rmse,
                        population: s.population,
                        outside: s.outside,
                        quarantined: s.quarantined,
                        wall_s: 0.0,
                        x: s.x,
                        y: s.y,
                        mode: s.mode.iter().map(|m| index_of(&names, m)).collect(),
                    });
                }
                "/faults" => {
                    let l: LogIn = serde_json::from_slice(&m.data)
                        .with_context(|| format!("`{}`: a log line this build cannot read", mcap_path.display()))?;
                    notes.push(Note { tick: (m.log_time as f64 / dt_ns).round() as u64, level: l.level, text: l.message });
                }
                _ => {}
            }
        }
        return Ok((frames, notes, "run.mcap"));
    }
    let pop_path = dir.join("population.csv");
    let text = std::fs::read_to_string(&pop_path)
        .with_context(|| format!("`{}` has neither run.mcap nor population.csv: give a run directory", dir.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(ct), Some(ctick), Some(crmse), Some(cout), Some(cq)) =
        (col("t"), col("tick"), col("rmse"), col("outside"), col("quarantined"))
    else {
        bail!("`{}` has not the columns of a run's population.csv (t, tick, rmse, outside, quarantined, cell_0..)", pop_path.display());
    };
    let cells: Vec<usize> = header.iter().enumerate().filter(|(_, h)| h.starts_with("cell_")).map(|(i, _)| i).collect();
    // Snapshots by time: every robot's position and mode.
    let mut snaps: BTreeMap<u64, Positions> = BTreeMap::new();
    let snap_path = dir.join("snapshots.csv");
    if let Ok(text) = std::fs::read_to_string(&snap_path) {
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let (Some(t), Some(x), Some(y), Some(mode)) = (f.first(), f.get(2), f.get(3), f.get(4)) else { continue };
            let (Ok(t), Ok(x), Ok(y)) = (t.parse::<f64>(), x.parse::<f64>(), y.parse::<f64>()) else { continue };
            let at = (t / scenario.physics.control_dt()).round() as u64;
            let e = snaps.entry(at).or_default();
            e.0.push(x);
            e.1.push(y);
            e.2.push(index_of(&names, mode));
        }
    }
    let mut frames = Vec::new();
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
        let (Some(t), Some(tick), Some(rmse), Some(outside), Some(quarantined)) = (num(ct), num(ctick), num(crmse), num(cout), num(cq))
        else {
            bail!("`{}` line {}: not a row of numbers", pop_path.display(), n + 2);
        };
        let tick = tick as u64;
        let (x, y, mode) = snaps.range(..=tick).next_back().map(|(_, s)| s.clone()).unwrap_or_default();
        frames.push(Frame {
            tick,
            t,
            rmse,
            population: cells.iter().map(|&i| num(i).unwrap_or(0.0) as u32).collect(),
            outside: outside as u32,
            quarantined: quarantined as u32,
            wall_s: 0.0,
            x,
            y,
            mode,
        });
    }
    let mut notes = Vec::new();
    if let Ok(text) = std::fs::read_to_string(dir.join("summary.json"))
        && let Ok(summary) = serde_json::from_str::<scenario::record::Summary>(&text)
    {
        for (i, f) in summary.faults.iter().enumerate() {
            notes.push(Note {
                tick: f.tick,
                level: 3,
                text: world_process::tap::fault_note(i, f.kind.name(), f.at, f.injected, &f.robots),
            });
        }
        for l in &summary.lost {
            notes.push(Note { tick: l.tick, level: 4, text: world_process::tap::lost_note(l.robot, l.tick, l.reason.as_deref()) });
        }
        notes.sort_by_key(|n| n.tick);
    }
    Ok((frames, notes, "population.csv and snapshots.csv"))
}
