//! The command line (clap derive): `Cli` assembles the subcommands, whose arguments live with
//! each one's module under `command/` (what several share in `command/mod.rs`). The
//! dependency runs one way: this file names the commands' `Args`, they never name it.

use clap::{Parser, Subcommand};

use crate::command;

/// Launch and study swarms of mobile sensors holding a distribution in a gyre flow.
#[derive(Debug, Parser)]
#[command(name = "harness", version)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a swarm on a scenario and write its results.
    Run(command::run::Args),
    /// Print a scenario fully resolved (defaults, file and overrides), as TOML.
    Show(command::show::Args),
    /// Time the in-process run (default: Case I Ring, N=500, t=450), then the multi-process
    /// swarm at several N beside the machine's bare wake-up limit.
    Bench(command::bench::Args),
    /// Run a sweep: a base scenario, a grid of field values and seeds, in-process over the
    /// cores; resumable; writes sweep.csv and aggregate.csv.
    Sweep(command::sweep::Args),
    /// Fit the paper's macroscopic model to a run and compare; writes analysis.json.
    Analyse(command::analyse::Args),
    /// Feed a recorded robot's inputs (`run --record`) into this build's controller, with the
    /// run's scenario changed by --set, and report the first tick whose command or bid
    /// differs (exit 3 if one does); --check replays every robot.
    Replay(command::replay::Args),
    /// Play a finished run back in the live view's page (from its run.mcap, else its CSVs),
    /// served until Ctrl-C.
    View(command::view::Args),
    /// Draw a run's or a sweep's charts (PNG and SVG, a GIF of a run) into DIR/plots/.
    Plot(command::plot::Args),
    /// Reproduce the paper's Cases I, II and III (the last on a synthetic tank record): sweeps, plots and REPORT.md beside Table 1
    /// (`--quick` for a small version).
    Reproduce(command::reproduce::Args),
    /// Latency profile: at each swarm size a profiled multi-process run (every hop's
    /// histogram) beside the machine's bare wake-up limit; a table, profile.json, profile.csv.
    Profile(command::profile::Args),
    /// A long multi-process run with a fault every few time units (kills, restarts,
    /// stalls), then the count of leaked processes, leaked shared memory and lost rows.
    Soak(command::soak::Args),
    /// The finite-time Lyapunov exponent field of a scenario's flow on a grid (forward or
    /// backward): ftle.csv, ftle.npy, ftle.json and a heat map with the cell boundaries.
    Ftle(command::ftle::Args),
    /// What iceoryx2 sees of a live run (its services and nodes, alive or dead), with the
    /// run's own configuration; without an argument, the runs' namespaces.
    Inspect(command::inspect::Args),
    /// Remove what dead runs (a harness that was SIGKILLed) left in /dev/shm; live runs are
    /// never touched.
    Clean(command::clean::Args),
    /// The daemon of an extra machine in a run across machines (`harness run --host` on the
    /// main one); needs the cargo feature `multi-host`.
    Host(command::host::Args),
    /// Flow records: `synth-tank OUT` writes the synthetic stand-in for the paper's tank PIV
    /// record (SYNTHETIC, not measured) with a scenario that runs on it.
    Flow(command::flow::Args),
    /// A child of the bench's bare fan-out (started by `harness bench`, not by hand).
    #[command(hide = true)]
    FanoutChild,
}
