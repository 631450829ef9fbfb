//! The one loader of flow records: the scenario's `[flow.data]` table (`FlowData`), and
//! `FlowData::load`, which reads a record through the reader of its format (`piv`,
//! `netcdf`, the synthetic `tank`) into a `world::gridded::GriddedFlow`, once per process
//! for the same table. The readers know nothing of this table; this module knows them all.

use world::gridded::{After, GriddedFlow, Outside};

/// Where a gridded flow's record comes from: the scenario's `[flow.data]` table.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowData {
    /// `piv` (PIV text files) or `synthetic-tank` (the synthetic tank record, made in memory
    /// from `tank`, exactly as `harness flow synth-tank` writes it).
    pub format: DataFormat,
    /// PIV: a manifest (`time,file` lines) or a glob of frame files (`*`, `?` in the file
    /// name). A relative path is taken from the scenario file's directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames: Option<String>,
    /// With a glob: seconds between frames, and the first frame's time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_dt: Option<f64>,
    pub t0: f64,
    /// Metres per unit of the files' x and y.
    pub length_scale: f64,
    /// (m/s) per unit of the files' u and v (for pixels per frame: metres per pixel times
    /// frames per second).
    pub velocity_scale: f64,
    /// The files' y axis points down (image convention): mirror it so y points up.
    pub y_down: bool,
    /// A value standing for "no measurement" besides NaN.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fill_value: Option<f64>,
    pub outside: Outside,
    pub after: After,
    /// Use the temporal mean of the record: a steady flow.
    pub mean: bool,
    /// The rectangle `[x0, y0, x1, y1]` (m) the cells tile; default the record's extent,
    /// filled in when the scenario is resolved.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workspace: Option<[f64; 4]>,
    /// `synthetic-tank`: its parameters (every one has a default; `world/flowdata/src/tank.rs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tank: Option<crate::tank::TankParams>,
}

/// Why a `[flow.data]` table gives no flow. Every message names the field or the file, and
/// the fix.
#[derive(Debug, thiserror::Error)]
pub enum LoadFlowError {
    /// `frames` is missing.
    #[error("flow.data.frames: give {what}")]
    NoFrames { what: &'static str },
    /// `frames` is a glob, but the time between frames is not given.
    #[error(
        "flow.data.frames `{0}` is a glob: give flow.data.frame_dt (seconds between frames), or list the frames with times in a manifest"
    )]
    GlobWithoutStep(String),
    /// A PIV text record cannot be read.
    #[error("flow.data: {0}")]
    Piv(#[from] crate::piv::PivError),
    /// The synthetic tank's parameters make no record.
    #[error("flow.data.tank.{0}")]
    Tank(#[from] crate::tank::TankError),
    /// The record's frames make no gridded flow.
    #[error("flow.data: {0}")]
    Grid(#[from] world::gridded::GridError),
    /// A NetCDF file cannot be read.
    #[cfg(feature = "netcdf")]
    #[error("flow.data: {0}")]
    Netcdf(#[from] crate::netcdf::NetcdfError),
    /// A PIV text option is set for a NetCDF record, which states its own.
    #[error("flow.data.{0} is for PIV text; a NetCDF file states its own units, axes and times (from its attributes): remove it")]
    PivOnly(&'static str),
    /// NetCDF asked of a build without the feature.
    #[error("{NO_NETCDF}")]
    NoNetcdf,
}

/// The formats a record may come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DataFormat {
    #[default]
    Piv,
    SyntheticTank,
    /// A CF-convention NetCDF file (`frames` is its path), read by `netcdf` in a build with
    /// the cargo feature `netcdf`.
    Netcdf,
}

/// What a build without the cargo feature `netcdf` says when a scenario asks for NetCDF.
pub const NO_NETCDF: &str = "flow.data.format = \"netcdf\": this build has no NetCDF support; install the system NetCDF library (Debian: apt-get install libnetcdf-dev) and build with `--features netcdf` (cargo build --release --features netcdf)";

impl Default for FlowData {
    fn default() -> FlowData {
        FlowData {
            format: DataFormat::Piv,
            frames: None,
            frame_dt: None,
            t0: 0.0,
            length_scale: 1.0,
            velocity_scale: 1.0,
            y_down: false,
            fill_value: None,
            outside: Outside::Zero,
            after: After::Hold,
            mean: false,
            workspace: None,
            tank: None,
        }
    }
}

impl FlowData {
    /// Take a relative `frames` path from `dir` (the scenario file's directory).
    pub fn anchor(&mut self, dir: &std::path::Path) {
        if let Some(f) = &self.frames
            && std::path::Path::new(f).is_relative()
        {
            self.frames = Some(dir.join(f).display().to_string());
        }
    }

    /// Load the record (once per process for the same table: runs of a sweep share it), with
    /// what the reader found. Errors name the field or the file and the fix.
    pub fn load(&self) -> Result<(std::sync::Arc<GriddedFlow>, crate::piv::ReadReport), LoadFlowError> {
        use std::collections::HashMap;
        use std::sync::{Arc, Mutex, OnceLock};
        type Loaded = (Arc<GriddedFlow>, crate::piv::ReadReport);
        static CACHE: OnceLock<Mutex<HashMap<String, Loaded>>> = OnceLock::new();
        // The workspace does not change the record.
        let key = format!("{:?}", FlowData { workspace: None, ..self.clone() });
        let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
        if let Some(hit) = cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(hit);
        }
        let (flow, report) = match self.format {
            DataFormat::Piv => {
                let frames = self.frames.as_deref().ok_or(LoadFlowError::NoFrames { what: "the manifest or a glob of the PIV files" })?;
                let is_glob = frames.contains('*') || frames.contains('?');
                let list = if is_glob {
                    let dt = self.frame_dt.ok_or_else(|| LoadFlowError::GlobWithoutStep(frames.to_string()))?;
                    crate::piv::Frames::Glob { pattern: frames.into(), t0: self.t0, dt }
                } else {
                    crate::piv::Frames::Manifest(frames.into())
                };
                let options = crate::piv::PivOptions {
                    length_scale: self.length_scale,
                    velocity_scale: self.velocity_scale,
                    y_down: self.y_down,
                    fill_value: self.fill_value,
                    outside: self.outside,
                    after: self.after,
                };
                crate::piv::read(&list, &options)?
            }
            DataFormat::SyntheticTank => {
                let params = self.tank.clone().unwrap_or_default();
                let record = params.generate()?;
                let filled = record.flags.iter().flatten().filter(|f| **f).count();
                let report =
                    crate::piv::ReadReport { frames: record.frames.len(), nx: record.x.len(), ny: record.y.len(), filled, masked: 0 };
                (record.flow(self.outside, self.after)?, report)
            }
            #[cfg(feature = "netcdf")]
            DataFormat::Netcdf => load_netcdf(self)?,
            #[cfg(not(feature = "netcdf"))]
            DataFormat::Netcdf => return Err(LoadFlowError::NoNetcdf),
        };
        let flow = Arc::new(if self.mean { flow.mean() } else { flow });
        if report.filled > 0 {
            tracing::warn!(
                filled = report.filled,
                frames = report.frames,
                "missing vectors of the flow record (flagged, NaN or fill values) were filled from their neighbours"
            );
        }
        if let Ok(mut c) = cache.lock() {
            c.insert(key, (Arc::clone(&flow), report.clone()));
        }
        Ok((flow, report))
    }
}

/// `FlowData::load`'s NetCDF branch: the file is `flow.data.frames`; `fill_value`, `outside`
/// and `after` apply; the PIV text options do not (a NetCDF file states its units, axes and
/// times), so setting one is an error rather than silently ignored.
#[cfg(feature = "netcdf")]
fn load_netcdf(data: &FlowData) -> Result<(GriddedFlow, crate::piv::ReadReport), LoadFlowError> {
    let path = data.frames.as_deref().ok_or(LoadFlowError::NoFrames { what: "the path of the NetCDF file" })?;
    let piv_only = [
        ("frame_dt", data.frame_dt.is_some()),
        ("t0", data.t0 != 0.0),
        ("length_scale", data.length_scale != 1.0),
        ("velocity_scale", data.velocity_scale != 1.0),
        ("y_down", data.y_down),
    ];
    if let Some((field, _)) = piv_only.iter().find(|(_, set)| *set) {
        return Err(LoadFlowError::PivOnly(field));
    }
    let options = crate::netcdf::NetcdfOptions { fill_value: data.fill_value, outside: data.outside, after: data.after };
    let (flow, report) = crate::netcdf::read(std::path::Path::new(path), &options)?;
    if !report.flipped.is_empty() {
        tracing::info!(file = path, flipped = ?report.flipped, "decreasing coordinates flipped, with the data");
    }
    if let Some((variable, index, value)) = &report.level {
        tracing::info!(file = path, variable, index, value, "the velocity taken at the level nearest the surface");
    }
    if let Some((lon0, lat0)) = report.centre {
        tracing::info!(file = path, lon0, lat0, "longitude and latitude projected to metres about the grid's centre");
    }
    Ok((flow, crate::piv::ReadReport { frames: report.frames, nx: report.nx, ny: report.ny, filled: report.filled, masked: 0 }))
}
