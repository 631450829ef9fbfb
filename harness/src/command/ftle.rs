//! `harness ftle`: the finite-time Lyapunov exponent field of a scenario's flow
//! (`world::ftle`), written as `ftle.csv`, `ftle.npy` and `ftle.json`, and drawn with the
//! scenario's cell boundaries over it as `ftle.png` and `ftle.svg` (the paper's Fig. 1b and 12).
//! It takes the scenario's flow only: robots, noise and controller play no part.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;
use world::ftle::{self, Direction, FtleField, FtleParams};

use crate::cli::ScenarioArgs;
use crate::plot::figure::{self, HeatMap};
use scenario::record;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Grid nodes along x and y, at least 3 each; the outer nodes lie on the flow's bounds.
    #[arg(long, value_name = "NX,NY", default_value = "201,201")]
    pub grid: String,
    /// Start time, in the flow's time units.
    #[arg(long, value_name = "T0", default_value_t = 0.0, allow_negative_numbers = true)]
    pub t0: f64,
    /// Integration time |T| (positive), in the flow's time units.
    #[arg(long, value_name = "T", default_value_t = 20.0, allow_negative_numbers = true)]
    pub horizon: f64,
    /// Integrate backward in time (attracting structures) instead of forward (repelling).
    #[arg(long)]
    pub backward: bool,
    /// RK4 step, in time units. Default: horizon / 200. Rounded down so that a whole number of
    /// steps spans the horizon.
    #[arg(long, value_name = "DT", allow_negative_numbers = true)]
    pub step: Option<f64>,
    /// A gridded flow: take the temporal mean of its record (a steady flow), as the paper
    /// does for its tank's cells (Fig. 12). Same as `--set flow.data.mean=true`.
    #[arg(long)]
    pub mean: bool,
    /// Output directory. Default: runs/ftle-<UTC time>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `ftle.json`.
#[derive(Debug, Serialize)]
struct Meta<'a> {
    scenario: &'a str,
    source: &'a str,
    grid: Grid,
    t0: f64,
    horizon: f64,
    direction: &'static str,
    step: f64,
    steps: u64,
    threads: usize,
    wall_s: f64,
    /// The smallest and largest finite values (`null` if there is none).
    min: Option<f64>,
    max: Option<f64>,
    /// Nodes whose value is not finite.
    non_finite: usize,
}

#[derive(Debug, Serialize)]
struct Grid {
    nx: usize,
    ny: usize,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    dx: f64,
    dy: f64,
}

/// `--grid NX,NY`, each at least 3.
fn parse_grid(text: &str) -> anyhow::Result<(usize, usize)> {
    let fix = "give two whole numbers of at least 3, e.g. --grid 201,201";
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [nx, ny] = parts[..] else { bail!("--grid `{text}` is not NX,NY: {fix}") };
    let number = |s: &str| s.parse::<usize>().with_context(|| format!("--grid `{text}`: `{s}` is not a whole number: {fix}"));
    let (nx, ny) = (number(nx)?, number(ny)?);
    if nx < 3 || ny < 3 {
        bail!("--grid {nx},{ny} is too small for finite differences: {fix}");
    }
    if nx.saturating_mul(ny) > 100_000_000 {
        bail!("--grid {nx},{ny} has more than 10^8 nodes: choose a coarser grid");
    }
    Ok((nx, ny))
}

/// The field's parameters from the flags, each checked with the flag's name and the fix.
fn params(args: &Args) -> anyhow::Result<FtleParams> {
    let (nx, ny) = parse_grid(&args.grid)?;
    if !args.t0.is_finite() {
        bail!("--t0 {} is not a finite time: give a number, e.g. --t0 0", args.t0);
    }
    if !(args.horizon.is_finite() && args.horizon > 0.0) {
        bail!("--horizon {} must be a positive time (use --backward for backward integration), e.g. --horizon 20", args.horizon);
    }
    let direction = if args.backward { Direction::Backward } else { Direction::Forward };
    let p = FtleParams { direction, step: args.step, ..FtleParams::new(nx, ny, args.t0, args.horizon) };
    if let Some(step) = args.step {
        if !(step.is_finite() && step > 0.0) {
            bail!("--step {step} must be a positive time, e.g. --step {}", args.horizon / f64::from(ftle::DEFAULT_STEPS));
        }
        p.steps().map_err(|e| anyhow::anyhow!("--step {step}: {e}"))?;
    }
    Ok(p)
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let params = params(args)?;
    let mut resolved = scenario::resolve(args.scenario.scenario.as_deref(), &args.scenario.overrides())?;
    if args.mean {
        if resolved.scenario.flow.kind != scenario::FlowKind::Gridded {
            anyhow::bail!("--mean: `{}` is not a gridded flow (flow.kind = \"gridded\"), so it has no record to average", resolved.source);
        }
        let mut overrides = args.scenario.overrides();
        overrides.set.push("flow.data.mean=true".into());
        resolved = scenario::resolve(args.scenario.scenario.as_deref(), &overrides)?;
    }
    let s = &resolved.scenario;
    let flow = s.build_flow().with_context(|| format!("cannot build the flow of `{}`", resolved.source))?;
    let map = s.cell_map().with_context(|| format!("cannot build the cell map of `{}`", resolved.source))?;

    let started = Instant::now();
    let field = ftle::ftle(flow.as_ref(), &params).context("cannot compute the FTLE field")?;
    let wall_s = started.elapsed().as_secs_f64();

    let dir = args.out.clone().unwrap_or_else(|| record::default_dir("ftle"));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let write = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let path = dir.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("cannot write `{}`", path.display()))
    };
    write("ftle.csv", csv(&field).as_bytes())?;
    write("ftle.npy", &npy(&field))?;
    let range = field.min_max();
    let r = field.region;
    let meta = Meta {
        scenario: &s.name,
        source: &resolved.source,
        grid: Grid {
            nx: field.nx,
            ny: field.ny,
            x0: r.x0,
            x1: r.x1,
            y0: r.y0,
            y1: r.y1,
            dx: r.width() / (field.nx - 1) as f64,
            dy: r.height() / (field.ny - 1) as f64,
        },
        t0: field.t0,
        horizon: field.horizon,
        direction: field.direction.name(),
        step: field.step,
        steps: field.steps,
        threads: field.threads,
        wall_s,
        min: range.map(|r| r.0),
        max: range.map(|r| r.1),
        non_finite: field.values.iter().filter(|v| !v.is_finite()).count(),
    };
    write("ftle.json", format!("{}\n", serde_json::to_string_pretty(&meta)?).as_bytes())?;
    let drawn = draw(&field, map, &s.name, crate::plot::units(s), &dir)?;

    let (lo, hi) = range.unwrap_or((f64::NAN, f64::NAN));
    let mut report = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        report,
        "ftle {}: {} x {} grid, {}, t0 = {}, T = {}, step {} ({} steps): {wall_s:.2} s on {} threads",
        s.name,
        field.nx,
        field.ny,
        field.direction.name(),
        field.t0,
        field.horizon,
        field.step,
        field.steps,
        field.threads
    );
    let _ = writeln!(report, "  FTLE from {lo:.4} to {hi:.4} per time unit");
    let _ = writeln!(report, "  wrote ftle.csv, ftle.npy, ftle.json and {} charts into {}", drawn.len(), dir.display());
    // The files are written; a closed stdout (`| head`) is no reason to fail or panic.
    let _ = std::io::stdout().lock().write_all(report.as_bytes());
    Ok(ExitCode::SUCCESS)
}

/// `ftle.png` and `ftle.svg`: the field with the cell boundaries over it.
pub(crate) fn draw(
    field: &FtleField,
    map: cellmap::CellMap,
    name: &str,
    units: (&'static str, &'static str),
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let r = field.region;
    // The map keeps the workspace's aspect ratio, within reason.
    let width = 640u32;
    let height = (f64::from(width) * r.height() / r.width()).clamp(240.0, 1200.0).round() as u32;
    let fig = HeatMap {
        title: format!("{name}: {} FTLE, t0 = {}, T = {}", field.direction.name(), field.t0, field.horizon),
        region: r,
        nx: field.nx,
        ny: field.ny,
        values: field.values.clone(),
        map: Some(map),
        value_desc: if units.1 == "s" { "FTLE (1/s)".into() } else { "FTLE (1 / time unit)".into() },
        length_unit: units.0,
    };
    figure::save(&fig, dir, "ftle", (width + 190, height + 110))
}

/// `x,y,ftle`, one row per node, rows of the grid from the bottom, x fastest (the order of
/// `ftle.npy`); values printed so that they read back bit for bit.
fn csv(field: &FtleField) -> String {
    let mut out = String::with_capacity(field.values.len() * 40);
    out.push_str("x,y,ftle\n");
    for j in 0..field.ny {
        let y = field.y(j);
        for i in 0..field.nx {
            // Writing to a String cannot fail.
            let _ = writeln!(out, "{},{},{}", field.x(i), y, field.at(i, j));
        }
    }
    out
}

/// NumPy's `.npy` format, version 1.0: the magic, a header dictionary padded with spaces to a
/// multiple of 64 bytes, then the values as little-endian f64 in C order, shape (NY, NX):
/// `np.load("ftle.npy")[j, i]` is the value at (x_i, y_j), row 0 at the bottom.
fn npy(field: &FtleField) -> Vec<u8> {
    let dict = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}", field.ny, field.nx);
    // 6 magic bytes, 2 version bytes, 2 header-length bytes, the dictionary and a newline.
    let unpadded = 10 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(10 + header_len + 8 * field.values.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    // The dictionary is a few dozen bytes, far below u16::MAX.
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    for v in &field.values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(nx: usize, ny: usize) -> FtleField {
        FtleField {
            nx,
            ny,
            region: cellmap::Rect { x0: 0.0, y0: 0.0, x1: 2.0, y1: 1.0 },
            t0: 0.0,
            horizon: 1.0,
            direction: Direction::Forward,
            step: 0.1,
            steps: 10,
            threads: 1,
            values: (0..nx * ny).map(|k| k as f64 + 0.5).collect(),
        }
    }

    #[test]
    fn the_npy_file_has_a_v1_header_padded_to_64_bytes_and_c_order_data() {
        let bytes = npy(&field(5, 3));
        assert!(bytes.starts_with(b"\x93NUMPY\x01\x00"));
        let header_len = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).expect("ascii");
        assert!(header.starts_with("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 5), }"), "{header}");
        assert!(header.ends_with('\n'));
        let data = &bytes[10 + header_len..];
        assert_eq!(data.len(), 8 * 15);
        // Row 1, column 2 is value 1 * 5 + 2.
        let k = 5 + 2;
        let v = f64::from_le_bytes(data[8 * k..8 * k + 8].try_into().expect("8 bytes"));
        assert_eq!(v, 7.5);
    }

    #[test]
    fn the_csv_lists_every_node_x_fastest() {
        let text = csv(&field(3, 3));
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + 9);
        assert_eq!(lines[0], "x,y,ftle");
        assert_eq!(lines[1], "0,0,0.5");
        assert_eq!(lines[2], "1,0,1.5");
        assert_eq!(lines[4], "0,0.5,3.5");
        assert_eq!(lines[9], "2,1,8.5");
    }

    #[test]
    fn bad_grids_name_the_flag_and_the_fix() {
        for bad in ["2,5", "5", "a,b", "5,5,5", "-3,4"] {
            let e = parse_grid(bad).expect_err(bad).to_string();
            assert!(e.contains("--grid") && e.contains("at least 3"), "{bad}: {e}");
        }
        assert_eq!(parse_grid(" 41, 21").expect("valid"), (41, 21));
    }
}
