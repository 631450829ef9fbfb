//! `harness run`: resolve the scenario, run the swarm (one world process and one process per
//! robot, or with `--in-process` everything in this process), write the run directory and
//! print a short human summary. SIGINT or SIGTERM stop the run cleanly: the results so far
//! are kept and the exit code is 130.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;

use super::ScenarioArgs;
use std::io::IsTerminal;

use crate::inproc;
use crate::{exit, launch};
use scenario::record::{self, RunDir, Status, Summary};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Run world and controllers in this one process over the in-memory cell bus (the fast
    /// reference mode; same results as the default multi-process run).
    #[arg(long)]
    pub in_process: bool,
    /// With --in-process: how many threads the run uses (the same results for any number).
    /// Default: every core.
    #[arg(long, requires = "in_process", value_parser = super::threads)]
    pub threads: Option<usize>,
    /// Multi-process runs: the program every robot runs instead of the built-in `agent`, with
    /// its first arguments, split into words as a POSIX shell would (quotes, backslashes; no
    /// expansions). Each robot is a process of it, started with `--spec FILE --robot ID
    /// --world-pid PID` appended (README, "Your own controller").
    #[arg(long, value_name = "COMMAND", value_parser = agent_command, conflicts_with = "in_process")]
    pub agent: Option<AgentCommand>,
    /// Multi-process runs: command deadlines (`--deadline-ms`) a robot may miss in a row,
    /// sending nothing at all, before it counts as hung; its process is then ended and it
    /// is lost (a stalled robot, `--fault stall`, is not hung while the stall lasts). 0: never.
    #[arg(long, value_name = "N", default_value_t = crate::launch::HUNG_AFTER, conflicts_with = "in_process")]
    pub hung_after: u32,
    /// Multi-process runs: how long a robot's command may take in a tick before it counts as
    /// missed (u = 0 that tick), in ms.
    #[arg(long, value_name = "MS", default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    pub deadline_ms: u64,
    /// Multi-process runs: the iceoryx2 namespace id (default: from the harness's pid). For
    /// tests, which clean up by it.
    #[arg(long, hide = true)]
    pub namespace: Option<String>,
    /// Output directory. Default: runs/<scenario>-<UTC time>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Multi-process runs: have every robot record its latency hops (sample delivery,
    /// compute, bid delivery, auction round) into `latency.json` beside the world's; costs
    /// about half a MiB per robot.
    #[arg(long)]
    pub profile: bool,
    /// Record every sample, command, bid and bid set as delivered, and the world's state
    /// every record period, into `run.mcap` in the run directory (JSON with JSON schemas;
    /// Foxglove and Lichtblick open it; README, "Recording and replay").
    #[arg(long)]
    pub record: bool,
    /// Serve a page that shows the run live (the swarm over the flow and the cells, RMSE and
    /// populations over time, the tick rate, the faults) at ADDR (`--view` alone:
    /// 127.0.0.1:8080; port 0: any free port; the URL is printed). Other interfaces only when
    /// given (`--view=0.0.0.0:8080`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true, default_missing_value = crate::view::DEFAULT_ADDR, value_parser = crate::view::parse_addr)]
    pub view: Option<std::net::SocketAddr>,
    /// With --in-process: run at this pace, in simulated time units per wall second (an
    /// in-process run is over in a second or so; `--pace 10` lets one be watched).
    #[arg(long, value_name = "X", requires = "in_process", value_parser = pace)]
    pub pace: Option<f64>,
    /// Do not draw the run's charts at the end (`harness plot DIR` draws them later).
    #[arg(long)]
    pub no_plot: bool,
    /// Run COUNT of the robots on another machine, whose `harness host` daemon listens at
    /// ENDPOINT (repeatable; README, "Across machines"): this machine keeps robots
    /// 0..N-(sum of COUNT) and the world, each host in the order given takes the next COUNT.
    /// Needs the cargo feature `multi-host`.
    #[arg(long = "host", value_name = "ENDPOINT=COUNT", conflicts_with = "in_process", value_parser = host_share)]
    pub hosts: Vec<hosts::HostShare>,
    /// With --host: the credentials the hosts' daemons ask for.
    #[command(flatten)]
    pub credentials: super::host::CredentialArgs,
}

fn host_share(text: &str) -> Result<hosts::HostShare, String> {
    text.parse().map_err(|e: hosts::PlacementError| e.to_string())
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    let s = &resolved.scenario;
    let dir = args.out.clone().unwrap_or_else(|| record::default_dir(&s.name));
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("cannot install the SIGINT/SIGTERM handler")?;
    }
    // The view follows the world's recording, which the run writes into the run directory.
    let view = match args.view {
        Some(addr) => {
            let (meta, flow) = crate::view::meta(s, true)?;
            let mut view = crate::view::View::start(addr, meta, flow)?;
            eprintln!("harness: the run's view is at {}", view.url);
            view.follow(dir.join("record").join("world.rec"))?;
            Some(view)
        }
        None => None,
    };
    let (summary, mode) = if args.in_process {
        inproc::refuse_host_faults(s)?;
        inproc::refuse_external(s)?;
        inproc::refuse_unknown_policy(s).with_context(|| format!("run of scenario `{}`", resolved.source))?;
        let cells = s.cell_map()?.len();
        let mut sink = RunDir::create(&dir, s, cells)?;
        let record = (args.record || args.view.is_some()).then(|| dir.join("record"));
        if let Some(r) = &record {
            std::fs::create_dir(r).with_context(|| format!("cannot create `{}` for the recording", r.display()))?;
        }
        let threads = args.threads.unwrap_or_else(inproc::all_cores);
        let extras = inproc::Extras { record: record.map(|r| (r, args.record)), pace: args.pace };
        let summary = inproc::run_in_process_with(s, &resolved.source, threads, &mut sink, &stop, &extras)
            .with_context(|| format!("run of scenario `{}` into `{}` failed", resolved.source, dir.display()))?;
        (summary, "in-process".to_string())
    } else {
        let progress = if args.quiet {
            launch::ProgressMode::Quiet
        } else if std::io::stderr().is_terminal() {
            launch::ProgressMode::Bar
        } else {
            launch::ProgressMode::Lines
        };
        let opts = launch::Options {
            out: dir.clone(),
            bin_dir: launch::default_bin_dir(),
            shm: std::path::PathBuf::from("/dev/shm"),
            deadline: std::time::Duration::from_millis(args.deadline_ms),
            progress,
            namespace: args.namespace.clone(),
            profile: args.profile,
            hosts: args.hosts.clone(),
            credentials: args.credentials.files(),
            agent: args.agent.as_ref().map(|a| a.0.clone()),
            hung_after: args.hung_after,
            record: args.record,
            world_record: args.view.is_some(),
        };
        let outcome = match launch::run(&resolved, &opts, &stop) {
            Ok(o) => o,
            Err(e) if e.is::<launch::Interrupted>() => {
                eprintln!("harness: interrupted before the run started; nothing was computed");
                return Ok(ExitCode::from(exit::INTERRUPTED));
            }
            Err(e) => {
                return Err(e.context(format!("multi-process run of scenario `{}` into `{}` failed", resolved.source, dir.display())));
            }
        };
        let mode = format!("{} processes, all connected in {:.2} s", s.robots + 1, outcome.startup.as_secs_f64());
        if outcome.misses > 0 {
            eprintln!("harness: {} robot-ticks missed the command deadline (u = 0 for those ticks); see processes.json", outcome.misses);
        }
        (outcome.summary, mode)
    };
    if let Some(view) = view {
        // The page fetches the last states (it asks four times a second).
        view.finish(std::time::Duration::from_secs(1));
    }
    if !args.quiet {
        print_summary(&summary, &mode, s.flow.cells.is_none().then_some(s.flow.cols), &dir);
    }
    if args.view.is_some() && !args.record {
        // Only the view read the world's recording.
        let _ = std::fs::remove_dir_all(dir.join("record"));
    }
    if args.record {
        let written = crate::record::write_mcap(&dir).with_context(|| {
            format!(
                "the run's results are in `{}`, but its recording could not be written (the raw files stay in its `record/`)",
                dir.display()
            )
        })?;
        if !args.quiet {
            print_recording(&written);
        }
    }
    // An interrupted run is left as it is, at once; `harness plot DIR` draws what it has.
    if !args.no_plot && summary.status != Status::Interrupted {
        super::plot::after(&dir, args.quiet);
    }
    Ok(match summary.status {
        Status::Interrupted => {
            eprintln!("harness: interrupted at t = {}; results so far are in {}", summary.t_reached, dir.display());
            ExitCode::from(exit::INTERRUPTED)
        }
        _ => ExitCode::SUCCESS,
    })
}

/// The human summary: headline figures and the final population over the grid, top row first,
/// as `achieved/desired`.
/// `cols`: the grid's width, or None for a map of some cells of a grid (listed one by one).
fn print_summary(s: &Summary, mode: &str, cols: Option<u32>, dir: &std::path::Path) {
    println!(
        "{} ({}): {} robots, seed {}, t = {} in {} ticks, {:.2} s wall",
        s.scenario, mode, s.robots, s.seed, s.t_reached, s.ticks, s.wall_s
    );
    println!("  RMSE final {:.2}, mean over the last 10% {:.2}", s.rmse_final, s.rmse_mean);
    println!("  effort per robot: mean {:.2}, p50 {:.2}, p90 {:.2}", s.effort_mean, s.effort_p50, s.effort_p90);
    if s.outside_final > 0 || !s.quarantined.is_empty() {
        println!("  outside the workspace {}, quarantined {}", s.outside_final, s.quarantined.len());
    }
    let Some(cols) = cols else {
        let cells: Vec<String> = s.population_final.iter().zip(&s.desired).enumerate().map(|(i, (g, w))| format!("{i}: {g}/{w}")).collect();
        println!("  final population per cell, achieved/desired: {}", cells.join(", "));
        println!("  results in {}", dir.display());
        return;
    };
    println!("  final population, achieved/desired (top row first):");
    let cols = cols.max(1) as usize;
    let rows: Vec<String> = s
        .population_final
        .chunks(cols)
        .zip(s.desired.chunks(cols))
        .map(|(got, want)| got.iter().zip(want).map(|(g, w)| format!("{:>9}", format!("{g}/{w}"))).collect::<String>())
        .collect();
    for line in rows.iter().rev() {
        println!("   {line}");
    }
    println!("  results in {}", dir.display());
}

/// `--pace X`: a positive number.
fn pace(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if (1e-3..=1e9).contains(&x) => Ok(x),
        _ => Err(format!("`{text}`: give the pace in simulated time units per wall second, from 0.001 to 1e9, e.g. 10")),
    }
}

/// What `run.mcap` holds.
fn print_recording(w: &crate::record::Written) {
    let per = if w.robot_ticks > 0 { w.bytes as f64 / w.robot_ticks as f64 } else { 0.0 };
    println!(
        "  recording: {} ({:.1} MiB, {} messages, {per:.0} B per robot-tick), {} of {} robots with their own record",
        w.path.display(),
        w.bytes as f64 / (1 << 20) as f64,
        w.messages.values().sum::<u64>(),
        w.recorded_robots,
        w.robots
    );
    for p in &w.cut {
        println!("  (`{}` ended inside a record: its process was killed while writing)", p.display());
    }
}

/// `--agent 'COMMAND'`: its words.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AgentCommand(pub Vec<String>);

/// `--agent 'COMMAND'` split into words as a POSIX shell splits them (without expansions).
pub(crate) fn agent_command(text: &str) -> Result<AgentCommand, String> {
    let words = shell_words::split(text).map_err(|e| format!("`{text}` cannot be split into words ({e}): close its quotes"))?;
    if words.is_empty() {
        return Err("give the program to run, e.g. --agent 'target/release/my-agent --flag'".into());
    }
    Ok(AgentCommand(words))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_command_is_split_into_words_as_a_shell_would_without_expansions() {
        let words = |t: &str| agent_command(t).map(|c| c.0);
        assert_eq!(
            words("prog --a 'b c' \"d \\\" e\" f\\ g $HOME"),
            Ok(vec!["prog", "--a", "b c", "d \" e", "f g", "$HOME"].into_iter().map(String::from).collect())
        );
        assert!(words("prog 'open").is_err_and(|e| e.contains("quotes")));
        assert!(words("   ").is_err());
    }
}
