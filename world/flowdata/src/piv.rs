//! PIV text, as OpenPIV writes it: one file per frame, one vector per line,
//! `x y u v [flags [mask]]`, whitespace- or comma-separated, `#` comments and a header line
//! allowed. Frames are listed by a manifest (`t,file` per line, paths relative to the
//! manifest) or by a glob over file names with a fixed frame interval.
//!
//! What the reader does with the data, in this order:
//! - **missing vectors**: a nonzero `flags` (OpenPIV's validation marks a replaced or
//!   spurious vector so), a NaN, or the scenario's `fill_value` makes a vector missing; it is
//!   filled with the mean of its valid 4-neighbours, repeatedly, until none is missing (a
//!   frame with no valid vector is an error). How many were filled is reported;
//! - **masked vectors**: a nonzero `mask` marks no fluid there (a cylinder, a wall): the
//!   velocity is zero;
//! - **units and axes**: x and y are multiplied by `length_scale` (metres per file unit),
//!   u and v by `velocity_scale` ((m/s) per file unit: for pixels per frame, metres per pixel
//!   times frames per second); with `y_down` (image convention, origin at the top left) y is
//!   mirrored within its range and v changes sign, so y points up.

use std::path::{Path, PathBuf};

use world::gridded::{After, Frame, GridError, GriddedFlow, Outside};

/// How to read a PIV record.
#[derive(Debug, Clone, PartialEq)]
pub struct PivOptions {
    pub length_scale: f64,
    pub velocity_scale: f64,
    pub y_down: bool,
    /// A value that stands for "no measurement" (besides NaN).
    pub fill_value: Option<f64>,
    pub outside: Outside,
    pub after: After,
}

impl Default for PivOptions {
    fn default() -> PivOptions {
        PivOptions { length_scale: 1.0, velocity_scale: 1.0, y_down: false, fill_value: None, outside: Outside::Zero, after: After::Hold }
    }
}

/// Which frames, and when.
#[derive(Debug, Clone, PartialEq)]
pub enum Frames {
    /// A file of `t,file` lines (comma or whitespace separated; `#` comments).
    Manifest(PathBuf),
    /// Files whose names match `pattern` (`*` and `?`, in the file name only), in name order,
    /// `dt` seconds apart from `t0`.
    Glob { pattern: PathBuf, t0: f64, dt: f64 },
}

/// What reading found.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReadReport {
    pub frames: usize,
    pub nx: usize,
    pub ny: usize,
    /// Vectors that were missing (flagged, NaN, fill value) and were filled from neighbours.
    pub filled: usize,
    /// Vectors masked out (no fluid): set to zero.
    pub masked: usize,
}

/// A reading failure, naming the file (and line) and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum PivError {
    #[error("cannot read `{}`: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("`{}` line {line}: {message}", path.display())]
    Line { path: PathBuf, line: usize, message: String },
    #[error("`{}`: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("no file matches `{}`; check the path and the pattern (`*` and `?` work in the file name)", pattern.display())]
    NoMatch { pattern: PathBuf },
    #[error("the PIV record does not make a flow: {0}")]
    Grid(#[from] GridError),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> PivError + '_ {
    move |source| PivError::Io { path: path.to_path_buf(), source }
}

/// One frame as read: the node coordinates in file order and the values.
struct RawFrame {
    x: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    flag: Vec<bool>,
    mask: Vec<bool>,
}

fn split(line: &str) -> impl Iterator<Item = &str> {
    line.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty())
}

fn parse_frame(path: &Path) -> Result<RawFrame, PivError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let mut f = RawFrame { x: Vec::new(), y: Vec::new(), u: Vec::new(), v: Vec::new(), flag: Vec::new(), mask: Vec::new() };
    let mut seen_data = false;
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let tokens: Vec<&str> = split(line).collect();
        let bad = |message: String| PivError::Line { path: path.to_path_buf(), line: line_no, message };
        let values: Result<Vec<f64>, _> = tokens.iter().map(|t| t.parse::<f64>()).collect();
        let values = match values {
            Ok(v) => v,
            // A header line (column names) before the data.
            Err(_) if !seen_data && tokens.first().is_some_and(|t| t.parse::<f64>().is_err()) => continue,
            Err(_) => return Err(bad(format!("`{line}` is not numbers: expected `x y u v [flags [mask]]`"))),
        };
        if !(4..=6).contains(&values.len()) {
            return Err(bad(format!("{} columns; expected 4 to 6 (`x y u v [flags [mask]]`)", values.len())));
        }
        seen_data = true;
        f.x.push(values[0]);
        f.y.push(values[1]);
        f.u.push(values[2]);
        f.v.push(values[3]);
        f.flag.push(values.get(4).is_some_and(|&v| v != 0.0));
        f.mask.push(values.get(5).is_some_and(|&v| v != 0.0));
    }
    if f.x.is_empty() {
        return Err(PivError::File { path: path.to_path_buf(), message: "no vectors in the file".into() });
    }
    Ok(f)
}

/// The sorted distinct values of `c` (exact: PIV tools write node coordinates alike).
fn axis(c: &[f64]) -> Vec<f64> {
    let mut a: Vec<f64> = c.to_vec();
    a.sort_by(f64::total_cmp);
    a.dedup();
    a
}

/// The frame list: (time, file).
fn frame_list(frames: &Frames) -> Result<Vec<(f64, PathBuf)>, PivError> {
    match frames {
        Frames::Manifest(path) => {
            let text = std::fs::read_to_string(path).map_err(io(path))?;
            let dir = path.parent().unwrap_or(Path::new("."));
            let mut out = Vec::new();
            for (n, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let tokens: Vec<&str> = split(line).collect();
                let bad = |message: String| PivError::Line { path: path.clone(), line: n + 1, message };
                match (tokens.first().map(|t| t.parse::<f64>()), tokens.len()) {
                    (Some(Ok(t)), 2) if t.is_finite() => out.push((t, dir.join(tokens[1]))),
                    // A header line.
                    (Some(Err(_)), _) if out.is_empty() => {}
                    _ => return Err(bad(format!("`{line}`: expected `time,file` (seconds, then a path relative to the manifest)"))),
                }
            }
            if out.is_empty() {
                return Err(PivError::File { path: path.clone(), message: "the manifest lists no frames".into() });
            }
            Ok(out)
        }
        Frames::Glob { pattern, t0, dt } => {
            let dir = pattern.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
            let name = pattern.file_name().and_then(|n| n.to_str()).unwrap_or("");
            let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
                .map_err(io(dir))?
                .flatten()
                .filter(|e| e.file_name().to_str().is_some_and(|f| glob_match(name, f)))
                .map(|e| e.path())
                .collect();
            files.sort();
            if files.is_empty() {
                return Err(PivError::NoMatch { pattern: pattern.clone() });
            }
            Ok(files.into_iter().enumerate().map(|(k, f)| (t0 + k as f64 * dt, f)).collect())
        }
    }
}

/// `*` (any run) and `?` (any one character) against a whole file name.
fn glob_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// Fill every missing node (`missing[k]`) with the mean of its valid 4-neighbours, sweep by
/// sweep; false if nothing valid is left to fill from.
pub fn fill_missing(values: &mut [f64], missing: &mut [bool], nx: usize, ny: usize) -> bool {
    while missing.iter().any(|&m| m) {
        let mut next = values.to_vec();
        let mut still = missing.to_vec();
        let mut progress = false;
        for j in 0..ny {
            for i in 0..nx {
                let k = j * nx + i;
                if !missing[k] {
                    continue;
                }
                let mut sum = 0.0;
                let mut count = 0;
                let neighbours =
                    [(i > 0).then(|| k - 1), (i + 1 < nx).then(|| k + 1), (j > 0).then(|| k - nx), (j + 1 < ny).then(|| k + nx)];
                for q in neighbours.into_iter().flatten() {
                    if !missing[q] {
                        sum += values[q];
                        count += 1;
                    }
                }
                if count > 0 {
                    next[k] = sum / f64::from(count);
                    still[k] = false;
                    progress = true;
                }
            }
        }
        if !progress {
            return false;
        }
        values.copy_from_slice(&next);
        missing.copy_from_slice(&still);
    }
    true
}

/// Read a PIV record into a flow.
pub fn read(frames: &Frames, options: &PivOptions) -> Result<(GriddedFlow, ReadReport), PivError> {
    let list = frame_list(frames)?;
    let mut report = ReadReport { frames: list.len(), ..ReadReport::default() };
    let mut grid: Option<(Vec<f64>, Vec<f64>)> = None;
    let mut out = Vec::with_capacity(list.len());
    for (t, path) in &list {
        let raw = parse_frame(path)?;
        let (xs, ys) = grid.get_or_insert_with(|| (axis(&raw.x), axis(&raw.y)));
        let (nx, ny) = (xs.len(), ys.len());
        let file_err = |message: String| PivError::File { path: path.clone(), message };
        if raw.x.len() != nx * ny || axis(&raw.x) != *xs || axis(&raw.y) != *ys {
            return Err(file_err(format!(
                "{} vectors on {} x {} distinct coordinates; every frame must hold the same full grid as the first ({nx} x {ny})",
                raw.x.len(),
                axis(&raw.x).len(),
                axis(&raw.y).len()
            )));
        }
        let mut u = vec![f64::NAN; nx * ny];
        let mut v = vec![f64::NAN; nx * ny];
        let mut missing = vec![false; nx * ny];
        let mut seen = vec![false; nx * ny];
        for n in 0..raw.x.len() {
            // Coordinates come from the axes themselves, so the lookups cannot fail.
            let i = xs.binary_search_by(|c| c.total_cmp(&raw.x[n])).unwrap_or(0);
            let j = ys.binary_search_by(|c| c.total_cmp(&raw.y[n])).unwrap_or(0);
            let k = j * nx + i;
            if seen[k] {
                return Err(file_err(format!("the node ({}, {}) appears twice", raw.x[n], raw.y[n])));
            }
            seen[k] = true;
            if raw.mask[n] {
                report.masked += 1;
                u[k] = 0.0;
                v[k] = 0.0;
                continue;
            }
            let is_missing = |x: f64| !x.is_finite() || options.fill_value.is_some_and(|f| x == f);
            if raw.flag[n] || is_missing(raw.u[n]) || is_missing(raw.v[n]) {
                missing[k] = true;
                report.filled += 1;
                continue;
            }
            u[k] = raw.u[n];
            v[k] = raw.v[n];
        }
        let mut missing_v = missing.clone();
        if !fill_missing(&mut u, &mut missing, nx, ny) || !fill_missing(&mut v, &mut missing_v, nx, ny) {
            return Err(file_err("no valid vector to fill the missing ones from (every vector is flagged, NaN or a fill value)".into()));
        }
        out.push((*t, u, v));
    }
    let (xs, ys) = grid.unwrap_or_default();
    let (nx, ny) = (xs.len(), ys.len());
    report.nx = nx;
    report.ny = ny;
    // Units and axes.
    let ls = options.length_scale;
    let x: Vec<f64> = xs.iter().map(|&c| c * ls).collect();
    let mut y: Vec<f64> = ys.iter().map(|&c| c * ls).collect();
    let vs = options.velocity_scale;
    let mut frames_out = Vec::with_capacity(out.len());
    for (t, mut u, mut v) in out {
        u.iter_mut().for_each(|c| *c *= vs);
        v.iter_mut().for_each(|c| *c *= vs);
        if options.y_down {
            // Row j of the file (y growing downwards) becomes row ny - 1 - j, v flips.
            let mut u2 = vec![0.0; nx * ny];
            let mut v2 = vec![0.0; nx * ny];
            for j in 0..ny {
                for i in 0..nx {
                    u2[(ny - 1 - j) * nx + i] = u[j * nx + i];
                    v2[(ny - 1 - j) * nx + i] = -v[j * nx + i];
                }
            }
            u = u2;
            v = v2;
        }
        frames_out.push(Frame { t, u, v });
    }
    if options.y_down {
        let (lo, hi) = (y[0], y[ny - 1]);
        y = y.iter().rev().map(|&c| lo + hi - c).collect();
    }
    frames_out.sort_by(|a, b| a.t.total_cmp(&b.t));
    let flow = GriddedFlow::new(x, y, frames_out, options.outside, options.after)?;
    Ok((flow, report))
}

/// Write one frame as PIV text (`# x y u v flags mask`, tab-separated, every value printed so
/// it reads back bit for bit), nodes row by row from the lowest y. `flags[k]` marks a vector
/// as spurious.
pub fn write_frame(path: &Path, x: &[f64], y: &[f64], u: &[f64], v: &[f64], flags: &[bool]) -> std::io::Result<()> {
    use std::io::Write as _;
    let file =
        std::fs::File::create(path).map_err(|e| std::io::Error::new(e.kind(), format!("cannot create `{}`: {e}", path.display())))?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(out, "# x\ty\tu\tv\tflags\tmask")?;
    for (j, &yj) in y.iter().enumerate() {
        for (i, &xi) in x.iter().enumerate() {
            let k = j * x.len() + i;
            writeln!(out, "{xi}\t{yj}\t{}\t{}\t{}\t0", u[k], v[k], u8::from(flags.get(k).copied().unwrap_or(false)))?;
        }
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cellmap::Point;
    use world::Flow;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p
    }

    /// A 3 x 2 frame of u = x + 10 y, v = 2 x - y (scaled by k), optionally with a flagged or
    /// masked node; comma separated with a header.
    fn frame_text(k: f64, flagged: Option<usize>, masked: Option<usize>) -> String {
        let mut s = String::from("x,y,u,v,flags,mask\n");
        let mut n = 0;
        for y in [0.0, 1.0] {
            for x in [0.0, 2.0, 4.0] {
                let flag = u8::from(flagged == Some(n));
                let mask = u8::from(masked == Some(n));
                let u = if flag == 1 { 999.0 } else { k * (x + 10.0 * y) };
                s.push_str(&format!("{x},{y},{u},{},{flag},{mask}\n", k * (2.0 * x - y)));
                n += 1;
            }
        }
        s
    }

    #[test]
    fn a_manifest_record_reads_back_with_its_times_and_values() {
        let dir = tempfile::tempdir().expect("tempdir");
        write(dir.path(), "a.txt", &frame_text(1.0, None, None));
        write(dir.path(), "b.txt", &frame_text(3.0, None, None));
        let manifest = write(dir.path(), "frames.csv", "t,file\n0.5,a.txt\n1.5,b.txt\n");
        let (flow, report) = read(&Frames::Manifest(manifest), &PivOptions::default()).expect("read");
        assert_eq!(report, ReadReport { frames: 2, nx: 3, ny: 2, filled: 0, masked: 0 });
        assert_eq!(flow.velocity(Point::new(2.0, 1.0), 0.5), Point::new(12.0, 3.0));
        assert_eq!(flow.velocity(Point::new(2.0, 1.0), 1.0), Point::new(24.0, 6.0), "halfway between k = 1 and 3");
    }

    #[test]
    fn flagged_vectors_are_filled_from_neighbours_and_masked_ones_are_still() {
        let dir = tempfile::tempdir().expect("tempdir");
        // Node 1 is (2, 0): neighbours (0, 0), (4, 0) and (2, 1).
        write(dir.path(), "f_000.txt", &frame_text(1.0, Some(1), Some(5)));
        let (flow, report) =
            read(&Frames::Glob { pattern: dir.path().join("f_*.txt"), t0: 0.0, dt: 0.1 }, &PivOptions::default()).expect("read");
        assert_eq!((report.filled, report.masked), (1, 1));
        let want_u = (0.0 + 4.0 + 12.0) / 3.0;
        let want_v = (0.0 + 8.0 + 3.0) / 3.0;
        assert_eq!(flow.velocity(Point::new(2.0, 0.0), 0.0), Point::new(want_u, want_v));
        assert_eq!(flow.velocity(Point::new(4.0, 1.0), 0.0), Point::zeros(), "masked: no fluid");
    }

    #[test]
    fn units_and_a_downward_y_axis_are_converted() {
        let dir = tempfile::tempdir().expect("tempdir");
        write(dir.path(), "f.txt", &frame_text(1.0, None, None));
        let options = PivOptions { length_scale: 0.5, velocity_scale: 0.1, y_down: true, ..PivOptions::default() };
        let (flow, _) = read(&Frames::Glob { pattern: dir.path().join("f.txt"), t0: 0.0, dt: 1.0 }, &options).expect("read");
        assert_eq!(flow.x(), &[0.0, 1.0, 2.0]);
        assert_eq!(flow.y(), &[0.0, 0.5]);
        // The file's (4, 0), at the top of the image, is now (2, 0.5); v flips.
        let v = flow.velocity(Point::new(2.0, 0.5), 0.0);
        assert!((v - Point::new(0.4, -0.8)).norm() < 1e-12, "{v:?}");
    }

    #[test]
    fn written_frames_read_back_bit_for_bit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (x, y) = (vec![0.1, 0.2, 0.30000000000000004], vec![-1.0 / 3.0, 0.7]);
        let u: Vec<f64> = (0..6).map(|k| (f64::from(k) * 0.1).sin() / 7.0).collect();
        let v: Vec<f64> = (0..6).map(|k| (f64::from(k) * 0.3).cos() * 1e-5).collect();
        write_frame(&dir.path().join("w.txt"), &x, &y, &u, &v, &[]).expect("write");
        let (flow, _) = read(&Frames::Glob { pattern: dir.path().join("w.txt"), t0: 0.0, dt: 1.0 }, &PivOptions::default()).expect("read");
        assert_eq!((flow.x(), flow.y()), (&x[..], &y[..]));
        assert_eq!(flow.frames()[0].u, u);
        assert_eq!(flow.frames()[0].v, v);
    }

    #[test]
    fn bad_records_name_the_file_and_line() {
        let dir = tempfile::tempdir().expect("tempdir");
        let glob = |name: &str| Frames::Glob { pattern: dir.path().join(name), t0: 0.0, dt: 1.0 };
        let o = PivOptions::default();
        let e = read(&glob("none_*.txt"), &o).expect_err("no match").to_string();
        assert!(e.contains("no file matches") && e.contains("none_*.txt"), "{e}");
        write(dir.path(), "cols.txt", "0 0 1\n");
        let e = read(&glob("cols.txt"), &o).expect_err("3 columns").to_string();
        assert!(e.contains("cols.txt` line 1") && e.contains("3 columns"), "{e}");
        write(dir.path(), "word.txt", "0 0 1 1\n1 0 x 1\n");
        let e = read(&glob("word.txt"), &o).expect_err("not a number").to_string();
        assert!(e.contains("word.txt` line 2"), "{e}");
        write(dir.path(), "hole.txt", "0 0 1 1\n1 0 1 1\n0 1 1 1\n");
        let e = read(&glob("hole.txt"), &o).expect_err("incomplete grid").to_string();
        assert!(e.contains("hole.txt") && e.contains("full grid"), "{e}");
        write(dir.path(), "allnan.txt", "0 0 nan 1\n1 0 nan 1\n0 1 nan 1\n1 1 nan 1\n");
        let e = read(&glob("allnan.txt"), &o).expect_err("nothing valid").to_string();
        assert!(e.contains("no valid vector"), "{e}");
        write(dir.path(), "m1.txt", &frame_text(1.0, None, None));
        write(dir.path(), "m2.txt", "0 0 1 1\n1 0 1 1\n0 1 1 1\n1 1 1 1\n");
        let e = read(&glob("m?.txt"), &o).expect_err("mismatched frames").to_string();
        assert!(e.contains("m2.txt") && e.contains("same full grid as the first (3 x 2)"), "{e}");
        let manifest = write(dir.path(), "bad.csv", "0.0,m1.txt\nlater,m1.txt\n");
        let e = read(&Frames::Manifest(manifest), &o).expect_err("bad time").to_string();
        assert!(e.contains("bad.csv` line 2") && e.contains("time,file"), "{e}");
        let manifest = write(dir.path(), "gone.csv", "0.0,nowhere.txt\n");
        let e = read(&Frames::Manifest(manifest), &o).expect_err("missing file").to_string();
        assert!(e.contains("nowhere.txt"), "{e}");
        let manifest = write(dir.path(), "order.csv", "1.0,m1.txt\n1.0,m1.txt\n");
        let e = read(&Frames::Manifest(manifest), &o).expect_err("same time").to_string();
        assert!(e.contains("does not come after"), "{e}");
    }

    #[test]
    fn glob_patterns_match_whole_names() {
        assert!(glob_match("frame_*.txt", "frame_0001.txt"));
        assert!(glob_match("f??.dat", "f01.dat"));
        assert!(!glob_match("f??.dat", "f001.dat"));
        assert!(!glob_match("frame_*.txt", "frame_0001.txt.bak"));
        assert!(glob_match("*", "anything"));
    }
}
