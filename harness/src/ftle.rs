//! The files of an FTLE field (`world::ftle::FtleField`): `ftle.csv` (a row per node),
//! `ftle.npy` (NumPy's format, for Python) and `ftle.json` (the grid, the integration and the
//! range of values), written so that the values read back bit for bit.
//!
//! It computes nothing and draws nothing: the field comes from `world::ftle`, its chart is
//! `plot::ftle`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use serde::Serialize;
use world::ftle::FtleField;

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

/// Write `ftle.csv`, `ftle.npy` and `ftle.json` for `field` (of scenario `scenario`, read from
/// `source`, computed in `wall_s` seconds) into `dir`, which is created if need be.
pub fn write(dir: &Path, field: &FtleField, scenario: &str, source: &str, wall_s: f64) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create `{}`", dir.display()))?;
    let write = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let path = dir.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("cannot write `{}`", path.display()))
    };
    write("ftle.csv", csv(field).as_bytes())?;
    write("ftle.npy", &npy(field))?;
    let range = field.min_max();
    let r = field.region;
    let meta = Meta {
        scenario,
        source,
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
    write("ftle.json", format!("{}\n", serde_json::to_string_pretty(&meta)?).as_bytes())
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
    use world::ftle::Direction;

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
}
