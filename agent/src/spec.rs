//! What a robot process knows before the run: its controller's settings, the cell map and the
//! desired counts (the a-priori knowledge of the paper's robots), the swarm's size and where the
//! run's iceoryx2 namespace is. The harness writes it once per run (`agent.json` in the run's
//! private root); there is no flow model in it.

use std::path::Path;

use cellmap::{CellMap, Rect};
use serde::{Deserialize, Serialize};

use crate::config::ControllerConfig;

/// A robot process's whole configuration, shared by every robot of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    /// Number of robots N (sizes the services).
    pub robots: u32,
    /// The control period, in time units.
    pub control_dt: f64,
    pub controller: ControllerConfig,
    /// Whether the run holds auctions (some robot's policy does): then every robot meets the
    /// world's barrier on the auction ticks of `controller.T_a` and `T_c`, whatever its own
    /// policy (one that holds none bids nothing there).
    pub auctions: bool,
    /// The cell grid: columns, rows and the workspace's bounds.
    pub cols: u32,
    pub rows: u32,
    pub bounds: Rect,
    /// The grid cells that are the workspace (the rest is outside); None: all of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cells: Option<Vec<u32>>,
    /// N-bar per cell.
    pub desired: Vec<u32>,
    /// The baseline's plan: robot i's target cell (empty for the other policies). The baseline
    /// is centralised by nature; this is its precomputed allocation, nothing more.
    #[serde(default)]
    pub targets: Vec<u32>,
    /// The scenario's message faults (drop, delay, duplicate, reorder bids; spoil, delay
    /// commands; partitions), which this robot's transport plays on its own messages.
    #[serde(default)]
    pub message_faults: cellbus::fault::MessageFaults,
    /// Record this robot's latency hops (`cellbus::latency`) and leave them at the end. Off by
    /// default: the histograms cost about half a MiB per robot.
    #[serde(default)]
    pub profile: bool,
    /// Record what each robot takes and sends (`harness run --record`): each robot process
    /// writes its trace to `<record>/robot-<id>-<pid>.rec` (the run directory's `record`
    /// folder, which the world makes before any robot's link opens). None: no recording.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<std::path::PathBuf>,
    /// The run's namespace id and the tmpfs directory its root is in.
    pub namespace: String,
    pub shm: std::path::PathBuf,
    /// How long a member waits for its cell's bid set at the tick after an auction, in ms.
    pub set_wait_ms: u64,
    /// How long a robot waits for the world before it checks that the world still lives, in ms.
    pub patience_ms: u64,
}

/// Why a spec could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("cannot read the agent spec `{path}`")]
    Read { path: String, source: std::io::Error },
    #[error("the agent spec `{path}` is malformed: {message}")]
    Parse { path: String, message: String },
    #[error("the agent spec `{path}` has a bad cell map")]
    Map { path: String, source: cellmap::MapError },
}

impl AgentSpec {
    pub fn read(path: &Path) -> Result<AgentSpec, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read { path: path.display().to_string(), source })?;
        serde_json::from_str(&text).map_err(|e| SpecError::Parse { path: path.display().to_string(), message: e.to_string() })
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let json = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, json)
    }

    /// The ticks on which this robot meets the world's barrier (`auctions`).
    pub fn barrier(&self) -> Result<Option<crate::config::Schedule>, crate::config::ScheduleError> {
        if self.auctions {
            crate::config::Schedule::new(self.controller.t_a, self.controller.t_c, self.control_dt).map(Some)
        } else {
            Ok(None)
        }
    }

    pub fn cell_map(&self, path: &Path) -> Result<CellMap, SpecError> {
        let map = match &self.cells {
            Some(keep) => CellMap::grid_subset(self.cols, self.rows, self.bounds, keep),
            None => CellMap::grid(self.cols, self.rows, self.bounds),
        };
        map.map_err(|source| SpecError::Map { path: path.display().to_string(), source })
    }
}
