//! `harness flow`: flow records. `harness flow synth-tank OUT` writes the SYNTHETIC stand-in
//! for the paper's tank PIV record (`flowdata::tank`) as PIV text files, with a manifest, its
//! parameters, and a scenario that runs on the files; with `--format netcdf` (a build with
//! the feature `netcdf`) as one CF NetCDF file, `tank.nc`, and the scenario on it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum What {
    /// Write the synthetic tank record (3 x 4 cylinder gyres in a 0.6 m tank, 39 x 39 nodes
    /// at 7.5 Hz for 60 s, PIV-like noise; SYNTHETIC, not measured) as PIV text into OUT,
    /// with frames.csv, tank.json and tank.toml (a scenario on the files).
    SynthTank(SynthTank),
}

#[derive(Debug, Clone, clap::Args)]
pub struct SynthTank {
    /// The directory to write into (created; it must not hold a record yet).
    pub out: PathBuf,
    /// The seed of the measurement noise and the spurious vectors.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Record length in seconds.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Frames per second.
    #[arg(long, default_value_t = 7.5)]
    pub rate: f64,
    /// Grid nodes per axis.
    #[arg(long, default_value_t = 39)]
    pub nodes: u32,
    /// `piv`: one PIV text file per frame and frames.csv; `netcdf`: one CF-1.8 NetCDF file,
    /// tank.nc (needs a build with `--features netcdf`).
    #[arg(long, value_enum, default_value_t = Format::Piv)]
    pub format: Format,
}

/// The file format of `harness flow synth-tank`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Piv,
    Netcdf,
}

/// The scenario written beside the record: the built-in `tank` on the files.
fn scenario_text(format: Format) -> String {
    let builtin = scenario::BUILTIN.iter().find(|(n, _)| *n == "tank").map_or("", |(_, t)| *t);
    let data = match format {
        Format::Piv => {
            "# The PIV files beside this scenario (paths are taken from this file's directory).\nformat = \"piv\"\nframes = \"frames.csv\""
        }
        Format::Netcdf => {
            "# The NetCDF file beside this scenario (paths are taken from this file's directory).\nformat = \"netcdf\"\nframes = \"tank.nc\""
        }
    };
    builtin.replace("format = \"synthetic-tank\"", data)
}

/// Write the record as `tank.nc` in `out` (created); refuses to overwrite one.
#[cfg(feature = "netcdf")]
fn write_netcdf(record: &flowdata::tank::TankRecord, out: &std::path::Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let path = out.join("tank.nc");
    if path.exists() {
        anyhow::bail!("`{}` already holds a record (tank.nc); choose another directory or remove it", out.display());
    }
    flowdata::netcdf::write_tank(&path, record)?;
    Ok(path)
}

#[cfg(not(feature = "netcdf"))]
fn write_netcdf(_: &flowdata::tank::TankRecord, _: &std::path::Path) -> anyhow::Result<PathBuf> {
    anyhow::bail!(
        "--format netcdf: this build has no NetCDF support; install the system NetCDF library (Debian: apt-get install libnetcdf-dev) and build with `--features netcdf`, or write PIV text (--format piv)"
    )
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    match &args.what {
        What::SynthTank(a) => {
            let params =
                flowdata::tank::TankParams { seed: a.seed, duration_s: a.duration, rate_hz: a.rate, nodes: a.nodes, ..Default::default() };
            let record = params.generate().map_err(|e| anyhow::anyhow!("the tank record: {e} (set by --duration, --rate and --nodes)"))?;
            let (files, what) = match a.format {
                Format::Piv => (record.write(&a.out)?, "manifest"),
                Format::Netcdf => (write_netcdf(&record, &a.out)?, "NetCDF file"),
            };
            let scenario = a.out.join("tank.toml");
            std::fs::write(&scenario, scenario_text(a.format)).with_context(|| format!("cannot write `{}`", scenario.display()))?;
            let flagged = record.flags.iter().flatten().filter(|f| **f).count();
            println!(
                "SYNTHETIC tank record: {} frames of {} x {} vectors ({flagged} flagged as spurious) in {}",
                record.frames.len(),
                record.x.len(),
                record.y.len(),
                a.out.display()
            );
            let about = if a.format == Format::Piv { ", parameters tank.json" } else { " (parameters in its attributes)" };
            println!("  {what} {}{about}; run it with: harness run {}", files.display(), scenario.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}
