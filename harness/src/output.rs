//! A run's output directory, written as the run goes so a run stopped halfway keeps what it
//! produced:
//! - `scenario.toml`: the fully resolved scenario, seed included, written before the run;
//! - `population.csv`: one row per record interval, flushed row by row;
//! - `summary.json`: rewritten atomically at checkpoints (status `running`) and at the end;
//! - `positions_final.csv`: every robot's final position, exact to the bit.

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use world::{RobotStatus, World};

use crate::inproc::{Row, Sink, Summary};
use crate::scenario::Scenario;

/// The files of one run.
#[derive(Debug)]
pub struct RunDir {
    dir: PathBuf,
    population: BufWriter<File>,
}

/// Why an output directory could not be prepared.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The directory exists and is not empty.
    #[error("output directory `{0}` is not empty (it may hold an earlier run); choose another --out or remove it")]
    Occupied(PathBuf),
    /// The directory or a file in it could not be created.
    #[error("cannot create `{path}`")]
    Create { path: PathBuf, source: io::Error },
}

impl RunDir {
    /// Create `dir` (and its parents) and write `scenario.toml` and the CSV header.
    pub fn create(dir: &Path, scenario: &Scenario, cells: usize) -> Result<RunDir, OutputError> {
        let create = |path: &Path, source| OutputError::Create { path: path.to_path_buf(), source };
        // Never write into a directory that holds anything: it may be an earlier run's
        // results, complete or cut short.
        if dir.exists() {
            let mut entries = fs::read_dir(dir).map_err(|e| create(dir, e))?;
            if entries.next().is_some() {
                return Err(OutputError::Occupied(dir.to_path_buf()));
            }
        }
        fs::create_dir_all(dir).map_err(|e| create(dir, e))?;
        let toml_path = dir.join("scenario.toml");
        fs::write(&toml_path, scenario.to_toml()).map_err(|e| create(&toml_path, e))?;
        let csv_path = dir.join("population.csv");
        let file = File::create(&csv_path).map_err(|e| create(&csv_path, e))?;
        let mut population = BufWriter::new(file);
        let mut header = String::from("t,tick,rmse,effort_mean,leaving,outside,quarantined");
        for c in 0..cells {
            header.push_str(&format!(",cell_{c}"));
        }
        writeln!(population, "{header}").map_err(|e| create(&csv_path, e))?;
        Ok(RunDir { dir: dir.to_path_buf(), population })
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn write_summary(&self, summary: &Summary) -> io::Result<()> {
        let json = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
        write_atomically(&self.dir.join("summary.json"), json.as_bytes())
    }
}

impl Sink for RunDir {
    fn row(&mut self, row: &Row) -> io::Result<()> {
        let p = &row.population;
        // The time is printed rounded to 1e-9 (3 * 0.1 reads 0.3); the tick is exact.
        let t = (row.t * 1e9).round() / 1e9;
        let mut line = format!("{},{},{},{},{},{},{}", t, row.tick, row.rmse, row.effort_mean, row.leaving, p.outside, p.quarantined);
        for n in &p.per_cell {
            line.push_str(&format!(",{n}"));
        }
        writeln!(self.population, "{line}")?;
        self.population.flush()
    }

    fn checkpoint(&mut self, summary: &Summary) -> io::Result<()> {
        self.write_summary(summary)
    }

    fn finish(&mut self, summary: &Summary, world: &World) -> io::Result<()> {
        self.population.flush()?;
        let mut csv = String::from("robot,x,y,cell,status\n");
        for (i, v) in world.state().vehicles.iter().enumerate() {
            let cell = v.cell.map_or(String::new(), |c| c.to_string());
            let status = match v.status {
                RobotStatus::Live => "live",
                RobotStatus::Quarantined { .. } => "quarantined",
            };
            // `{}` prints the shortest decimal that reads back to the same f64, bit for bit.
            csv.push_str(&format!("{i},{},{},{cell},{status}\n", v.pos[0], v.pos[1]));
        }
        write_atomically(&self.dir.join("positions_final.csv"), csv.as_bytes())?;
        self.write_summary(summary)
    }
}

/// Write via a temporary file and a rename, so a reader (or a crash) never sees half a file.
fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes)?;
    fs::rename(&tmp, path)
}

/// `runs/<name>-<UTC timestamp>`, with a numeric suffix if that exists already.
pub fn default_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let base = format!("{name}-{}", utc_stamp(secs));
    let mut dir = Path::new("runs").join(&base);
    let mut k = 2;
    while dir.exists() {
        dir = Path::new("runs").join(format!("{base}-{k}"));
        k += 1;
    }
    dir
}

/// `YYYYMMDD-HHMMSS` in UTC for Unix time `secs` (civil-from-days, proleptic Gregorian).
fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000");
        assert_eq!(utc_stamp(1_797_244_289), "20261214-103129");
    }
}
