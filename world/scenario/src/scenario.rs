//! Scenarios: the one TOML file that describes a run, the built-in ones, command-line
//! overrides, and validation. A scenario is resolved completely (file or built-in, then
//! `--seed`, `--robots`, `--set`) and checked before anything runs.
//!
//! Every field and its unit and default is documented on the structs below and in the README's
//! scenario reference; unknown keys are errors.

use std::path::Path;
use std::sync::Arc;

use crate::FlowConfig;
use agent::ControllerConfig;
use cellmap::{CellMap, Pattern};
use protocol::Schedule;
use serde::{Deserialize, Serialize};
use world::{Initial, NoiseConfig, PhysicsConfig};

/// A run's complete description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A short name, used for the output directory. Default `custom`.
    pub name: String,
    /// The seed every random stream is derived from. Default 1.
    pub seed: u64,
    /// Number of robots N. Default 500.
    pub robots: u32,
    /// Simulated time to run, in time units. Default 450.
    pub t_end: f64,
    /// Interval between rows of `population.csv`, in time units; a whole number of control
    /// periods. Default 1.
    pub record_every_s: f64,
    /// Interval between swarm snapshots in `snapshots.csv` (every robot's position and
    /// controller mode), in time units; a whole number of control periods, or 0 for none.
    /// Default 10. Sweeps set it to 0 unless their file sets it.
    pub snapshot_every_s: f64,
    /// The desired distribution N-bar: a pattern name (`ring`, `block`, `l-shape`,
    /// `uniform`), scaled to N, or an explicit list of counts, one per cell, summing to N.
    /// Default `ring`.
    pub desired: Desired,
    /// Where the robots start: `uniform` over the workspace (default) or `{ cells = [..] }`.
    pub initial: Initial,
    pub flow: FlowConfig,
    pub noise: NoiseConfig,
    pub physics: PhysicsConfig,
    pub controller: ControllerConfig,
    /// Faults to inject, in `[[fault]]` tables (see `scenario::fault`). Default none.
    #[serde(rename = "fault", skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<crate::fault::Fault>,
    /// Which program runs which robots, in `[[agent]]` tables (see `scenario::agents`).
    /// Default none: every robot runs the built-in agent with `[controller]`.
    #[serde(rename = "agent", skip_serializing_if = "Vec::is_empty")]
    pub agents: Vec<crate::agents::AgentTable>,
}

/// The desired distribution as written in a scenario: a pattern name or a list of counts.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Desired {
    Pattern(Pattern),
    Counts(Vec<u32>),
}

impl<'de> Deserialize<'de> for Desired {
    /// By hand rather than `untagged`, so a wrong name or a bad entry gets its own message
    /// instead of "did not match any variant".
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Desired, D::Error> {
        struct Visit;

        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Desired;

            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a pattern name (ring, block, l-shape, uniform) or a list of counts, one per cell")
            }

            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Desired, E> {
                Pattern::ALL
                    .into_iter()
                    .find(|p| p.name() == v)
                    .map(Desired::Pattern)
                    .ok_or_else(|| E::custom(format!("unknown pattern `{v}`: use ring, block, l-shape or uniform, or a list of counts")))
            }

            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Desired, A::Error> {
                let mut counts = Vec::with_capacity(seq.size_hint().unwrap_or(16));
                while let Some(v) = seq.next_element::<i64>()? {
                    let count = u32::try_from(v).map_err(|_| {
                        serde::de::Error::custom(format!("entry {} is {v}: counts are whole numbers from 0 to {}", counts.len(), u32::MAX))
                    })?;
                    counts.push(count);
                }
                Ok(Desired::Counts(counts))
            }
        }

        deserializer.deserialize_any(Visit)
    }
}

impl Default for Scenario {
    fn default() -> Scenario {
        Scenario {
            name: "custom".into(),
            seed: 1,
            robots: 500,
            t_end: 450.0,
            record_every_s: 1.0,
            snapshot_every_s: 10.0,
            desired: Desired::Pattern(Pattern::Ring),
            initial: Initial::default(),
            flow: FlowConfig::default(),
            noise: NoiseConfig::default(),
            physics: PhysicsConfig::default(),
            controller: ControllerConfig::default(),
            faults: Vec::new(),
            agents: Vec::new(),
        }
    }
}

/// The built-in scenarios, embedded from `world/scenarios/`.
pub const BUILTIN: [(&str, &str); 6] = [
    ("ring", include_str!("../../scenarios/ring.toml")),
    ("block", include_str!("../../scenarios/block.toml")),
    ("l-shape", include_str!("../../scenarios/l-shape.toml")),
    ("passive", include_str!("../../scenarios/passive.toml")),
    ("baseline", include_str!("../../scenarios/baseline.toml")),
    ("tank", include_str!("../../scenarios/tank.toml")),
];

/// The largest swarm a scenario may ask for.
pub const MAX_ROBOTS: u32 = 100_000;

/// The largest gyre grid a scenario may ask for, in cells.
pub const MAX_CELLS: u64 = 1_000_000;

/// The scenario run when none is named.
pub const DEFAULT: &str = "ring";

/// Why a scenario could not be resolved. Every message names the source, the key and the fix.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The scenario file could not be read.
    #[error("cannot read scenario file `{path}`")]
    Read { path: String, source: std::io::Error },
    /// The name is neither a built-in nor an existing file.
    #[error("`{0}` is neither a built-in scenario ({builtins}) nor a scenario file", builtins = builtin_names())]
    Unknown(String),
    /// The file is not valid TOML.
    #[error("scenario `{source_name}` is not valid TOML: {message}")]
    Syntax { source_name: String, message: String },
    /// A `--set` argument is not `key=value`.
    #[error("--set `{0}`: expected key=value, for example --set controller.T_c=5")]
    SetSyntax(String),
    /// A `--fault` argument is not `KIND:at=T[:key=value...]`.
    #[error("{0}")]
    FaultSyntax(String),
    /// A `--set` key walks through a value that is not a table.
    #[error("--set `{key}`: `{parent}` is not a table, so it has no field `{field}`")]
    SetPath { key: String, parent: String, field: String },
    /// A field has the wrong type, an unknown name or a value out of its set.
    #[error("scenario `{source_name}`: field `{path}`: {message}")]
    Field { source_name: String, path: String, message: String },
    /// A value is well-typed but not allowed.
    #[error("scenario `{source_name}`: `{path}` = {value}: {allowed}")]
    Invalid { source_name: String, path: String, value: String, allowed: String },
}

fn builtin_names() -> String {
    BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// What `Scenario::setup` builds.
#[derive(Debug)]
pub struct Setup {
    pub map: Arc<CellMap>,
    pub desired: Arc<[u32]>,
    pub world: world::World,
}

/// Why a validated scenario still cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The scenario's gyre grid does not make a cell map.
    #[error("cannot build the cell map")]
    Map(#[from] cellmap::MapError),
    /// The scenario's desired distribution does not fit the map or the swarm.
    #[error("cannot form the desired distribution")]
    Desired(#[from] cellmap::DesiredError),
    /// The initial distribution names cells the map does not have.
    #[error("cannot build the world")]
    World(#[from] world::BuildWorldError),
    /// A gridded flow's record cannot be read.
    #[error("cannot load the flow record: {0}")]
    Data(#[from] flowdata::load::LoadFlowError),
    /// A gridded flow without its `[flow.data]` table.
    #[error("cannot load the flow record: flow.kind = \"gridded\" needs a [flow.data] table")]
    NoData,
}

/// A scenario and where it came from.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub scenario: Scenario,
    /// The built-in name or the file path, for messages.
    pub source: String,
}

/// What the command line adds to a scenario.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub seed: Option<u64>,
    pub robots: Option<u32>,
    /// `key=value` pairs, keys dotted for nested tables.
    pub set: Vec<String>,
    /// `--fault KIND:at=T[:key=value...]`, each appended to the scenario's `[[fault]]`s.
    pub faults: Vec<String>,
}

/// Resolve `name` (a built-in, a TOML file, or the default when `None`) with `overrides`,
/// and validate the result.
pub fn resolve(name: Option<&str>, overrides: &Overrides) -> Result<Resolved, ScenarioError> {
    let name = name.unwrap_or(DEFAULT);
    let (source, text) = match BUILTIN.iter().find(|(n, _)| *n == name) {
        Some((n, text)) => ((*n).to_string(), (*text).to_string()),
        None => {
            let path = Path::new(name);
            if !path.exists() {
                return Err(ScenarioError::Unknown(name.to_string()));
            }
            let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read { path: path.display().to_string(), source })?;
            (path.display().to_string(), text)
        }
    };
    let mut scenario = parse(&source, &text, overrides)?;
    let dir = BUILTIN.iter().all(|(n, _)| *n != name).then(|| Path::new(name).parent().map(Path::to_path_buf)).flatten();
    complete(&source, &mut scenario, dir.as_deref())?;
    validate(&source, &scenario)?;
    Ok(Resolved { scenario, source })
}

/// Fill in what a scenario leaves to its data: a gridded record's relative paths and an
/// `[[agent]]` program's relative path are taken from `dir` (the scenario file's directory;
/// made absolute, so the run directory's copy reads the same files and starts the same
/// programs), and a record's workspace defaults to the record's extent.
pub fn complete(source: &str, s: &mut Scenario, dir: Option<&Path>) -> Result<(), ScenarioError> {
    let base = match dir.filter(|d| !d.as_os_str().is_empty()) {
        Some(d) => d.canonicalize().unwrap_or_else(|_| d.to_path_buf()),
        None => std::env::current_dir().unwrap_or_default(),
    };
    for table in &mut s.agents {
        table.anchor(&base);
    }
    if s.flow.kind != crate::flow::FlowKind::Gridded {
        return Ok(());
    }
    let Some(data) = s.flow.data.as_mut() else { return Ok(()) };
    data.anchor(&base);
    if data.workspace.is_none() {
        let (flow, _) = data.load().map_err(|message| ScenarioError::Invalid {
            source_name: source.to_string(),
            path: "flow.data".into(),
            value: data.frames.clone().unwrap_or_else(|| format!("{:?}", data.format)),
            allowed: message.to_string(),
        })?;
        let b = world::Flow::bounds(&flow);
        data.workspace = Some([b.x0, b.y0, b.x1, b.y1]);
    }
    Ok(())
}

/// Parse scenario text and apply the overrides, without validation.
pub fn parse(source: &str, text: &str, overrides: &Overrides) -> Result<Scenario, ScenarioError> {
    let mut table: toml::Table =
        text.parse().map_err(|e: toml::de::Error| ScenarioError::Syntax { source_name: source.to_string(), message: e.to_string() })?;
    if let Some(seed) = overrides.seed {
        // TOML integers are i64, so that is the range a seed can have in a scenario file.
        let seed = i64::try_from(seed).map_err(|_| ScenarioError::Invalid {
            source_name: source.to_string(),
            path: "seed".into(),
            value: seed.to_string(),
            allowed: format!("seeds range over 0..={}", i64::MAX),
        })?;
        table.insert("seed".into(), toml::Value::Integer(seed));
    }
    if let Some(robots) = overrides.robots {
        table.insert("robots".into(), toml::Value::Integer(i64::from(robots)));
    }
    for kv in &overrides.set {
        apply_set(&mut table, kv)?;
    }
    for text in &overrides.faults {
        let fault = crate::fault::parse_cli(text).map_err(ScenarioError::FaultSyntax)?;
        match table.entry("fault").or_insert_with(|| toml::Value::Array(Vec::new())) {
            toml::Value::Array(list) => list.push(toml::Value::Table(fault)),
            _ => {
                return Err(ScenarioError::FaultSyntax(format!(
                    "--fault `{text}`: the scenario's `fault` is not a list of [[fault]] tables"
                )));
            }
        }
    }
    let value = toml::Value::Table(table);
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        // toml appends "in `path`" on a line of its own; the path is already in our message.
        let inner = e.inner().to_string();
        let message = inner.split("\nin `").next().unwrap_or(&inner).trim().to_string();
        ScenarioError::Field { source_name: source.to_string(), path, message }
    })
}

/// Apply one `key=value`: the value is read as a TOML value (`5`, `0.5`, `true`, `[1, 2]`),
/// and taken as a plain string when it is not one (`--set desired=block`).
fn apply_set(table: &mut toml::Table, kv: &str) -> Result<(), ScenarioError> {
    let (key, raw) = kv.split_once('=').ok_or_else(|| ScenarioError::SetSyntax(kv.to_string()))?;
    let key = key.trim();
    if key.is_empty() {
        return Err(ScenarioError::SetSyntax(kv.to_string()));
    }
    let value = format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    let mut here = table;
    for (i, part) in parts.iter().enumerate() {
        if i + 1 == parts.len() {
            here.insert((*part).to_string(), value);
            break;
        }
        let entry = here.entry((*part).to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(ScenarioError::SetPath {
                    key: key.to_string(),
                    parent: parts[..=i].join("."),
                    field: parts[i + 1].to_string(),
                });
            }
        };
    }
    Ok(())
}

impl Scenario {
    /// The cell map: one cell per gyre.
    pub fn cell_map(&self) -> Result<CellMap, cellmap::MapError> {
        match &self.flow.cells {
            Some(keep) => CellMap::grid_subset(self.flow.cols, self.flow.rows, self.flow.bounds(), keep),
            None => CellMap::grid(self.flow.cols, self.flow.rows, self.flow.bounds()),
        }
    }

    /// N-bar per cell on `map`.
    pub fn desired_counts(&self, map: &CellMap) -> Result<Arc<[u32]>, cellmap::DesiredError> {
        match &self.desired {
            Desired::Pattern(p) => Ok(cellmap::desired_counts(*p, map, self.robots)?.into()),
            Desired::Counts(c) => {
                cellmap::check_counts(c, map, self.robots)?;
                Ok(c.clone().into())
            }
        }
    }

    /// The scenario's flow model, as the world integrates it (and `harness ftle` reads it).
    pub fn build_flow(&self) -> Result<Box<dyn world::Flow>, SetupError> {
        match (&self.flow.kind, &self.flow.data) {
            (crate::flow::FlowKind::Gridded, Some(data)) => Ok(Box::new(data.load()?.0)),
            (crate::flow::FlowKind::Gridded, None) => Err(SetupError::NoData),
            (crate::flow::FlowKind::MultiGyre, _) => Ok(Box::new(world::MultiGyre::new(self.flow.gyres()))),
        }
    }

    /// Everything a run starts from: the cell map, N-bar per cell and the world in its
    /// initial state. Both modes, and the harness planning the baseline, build it here.
    pub fn setup(&self) -> Result<Setup, SetupError> {
        let map = Arc::new(self.cell_map()?);
        let desired = self.desired_counts(&map)?;
        let flow = self.build_flow()?;
        let world =
            world::World::new(flow, Arc::clone(&map), self.noise.clone(), self.physics.clone(), self.robots, self.seed, &self.initial)?;
        Ok(Setup { map, desired, world })
    }

    /// Robot by robot, the `[[agent]]` table that runs it (None: the built-in agent with
    /// `[controller]`), given where each robot starts (`World::cells` of the initial world;
    /// only `cells` tables read it).
    pub fn agent_of(&self, start: &[Option<cellmap::CellId>]) -> Result<Vec<Option<usize>>, crate::agents::Overlap> {
        crate::agents::assign(&self.agents, self.robots, start)
    }

    /// Robot `robot`'s controller table: `[controller]` with its `[[agent]]` table's policy
    /// and settings, given `agent_of`'s result.
    pub fn controller_of(&self, of: &[Option<usize>], robot: usize) -> ControllerConfig {
        match of.get(robot).copied().flatten() {
            Some(t) => self.agents[t].controller(&self.controller),
            None => self.controller.clone(),
        }
    }

    /// Every policy some robot may run: `[controller]`'s and each table's.
    pub fn policies(&self) -> impl Iterator<Item = agent::Policy> + '_ {
        let base = &self.controller.policy;
        std::iter::once(base.clone()).chain(self.agents.iter().map(move |t| t.policy.clone().unwrap_or_else(|| base.clone())))
    }

    /// The run's auction schedule: `[controller]`'s T_a and T_c if any robot's policy holds
    /// auctions, else None. Every robot meets the world's barrier on its auction ticks, also a
    /// robot whose own policy holds none (it then bids nothing).
    pub fn auction_schedule(&self) -> Result<Option<Schedule>, protocol::ScheduleError> {
        let control_dt = self.physics.control_dt();
        for policy in self.policies() {
            let c = ControllerConfig { policy, ..self.controller.clone() };
            if let Some(s) = c.auction_schedule(control_dt)? {
                return Ok(Some(s));
            }
        }
        Ok(None)
    }

    /// Number of control ticks in the run.
    pub fn ticks(&self) -> u64 {
        (self.t_end / self.physics.control_dt()).round() as u64
    }

    /// Control ticks between rows of `population.csv`.
    pub fn record_every_ticks(&self) -> u64 {
        ((self.record_every_s / self.physics.control_dt()).round() as u64).max(1)
    }

    /// `snapshot_every_s` in control ticks; 0 for no snapshots.
    pub fn snapshot_every_ticks(&self) -> u64 {
        (self.snapshot_every_s / self.physics.control_dt()).round() as u64
    }

    /// The resolved scenario as TOML, as written to `scenario.toml`.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot render the scenario: {e}\n"))
    }
}

/// Check everything a run relies on; the error names the key and what is allowed.
/// A gridded flow's `[flow.data]`: its numbers, its record (loaded, so bad data is refused
/// before anything runs) and its workspace within the record.
fn validate_data(source: &str, s: &Scenario) -> Result<(), ScenarioError> {
    use crate::flow::FlowKind;
    let bad = |path: &str, value: &dyn std::fmt::Display, allowed: &str| ScenarioError::Invalid {
        source_name: source.to_string(),
        path: path.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    };
    let data = match (&s.flow.kind, &s.flow.data) {
        (FlowKind::MultiGyre, None) => return Ok(()),
        (FlowKind::MultiGyre, Some(_)) => {
            return Err(bad("flow.data", &"a table", "is read only with flow.kind = \"gridded\"; remove it or set the kind"));
        }
        (FlowKind::Gridded, None) => {
            return Err(bad(
                "flow.kind",
                &"\"gridded\"",
                "needs a [flow.data] table saying where the record is (README, \"Gridded flows\")",
            ));
        }
        (FlowKind::Gridded, Some(d)) => d,
    };
    for (path, v) in [("flow.data.length_scale", data.length_scale), ("flow.data.velocity_scale", data.velocity_scale)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(path, &v, "must be a finite number > 0"));
        }
    }
    if let Some(dt) = data.frame_dt
        && !(dt.is_finite() && dt > 0.0)
    {
        return Err(bad("flow.data.frame_dt", &dt, "must be a finite number of seconds > 0"));
    }
    if !data.t0.is_finite() {
        return Err(bad("flow.data.t0", &data.t0, "must be a finite number"));
    }
    let (flow, _) = data
        .load()
        .map_err(|message| bad("flow.data", &data.frames.clone().unwrap_or_else(|| "(synthetic)".into()), &message.to_string()))?;
    let extent = world::Flow::bounds(&flow);
    let Some([x0, y0, x1, y1]) = data.workspace else {
        return Err(bad(
            "flow.data.workspace",
            &"(none)",
            "give [x0, y0, x1, y1]; `harness` fills in the record's extent when it resolves a scenario",
        ));
    };
    let tol = 1e-9 * (extent.width() + extent.height());
    let inside = x0.is_finite()
        && y0.is_finite()
        && x1.is_finite()
        && y1.is_finite()
        && x0 < x1
        && y0 < y1
        && x0 >= extent.x0 - tol
        && y0 >= extent.y0 - tol
        && x1 <= extent.x1 + tol
        && y1 <= extent.y1 + tol;
    if !inside {
        return Err(bad(
            "flow.data.workspace",
            &format!("[{x0}, {y0}, {x1}, {y1}]"),
            &format!(
                "must be a rectangle [x0, y0, x1, y1] with x0 < x1, y0 < y1 inside the record's extent [{}, {}, {}, {}]",
                extent.x0, extent.y0, extent.x1, extent.y1
            ),
        ));
    }
    Ok(())
}

pub fn validate(source: &str, s: &Scenario) -> Result<(), ScenarioError> {
    let bad = |path: &str, value: &dyn std::fmt::Display, allowed: &str| ScenarioError::Invalid {
        source_name: source.to_string(),
        path: path.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    };
    let positive = |path: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(bad(path, &v, "must be a finite number > 0")) };
    let non_negative =
        |path: &str, v: f64| if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(bad(path, &v, "must be a finite number >= 0")) };
    let finite = |path: &str, v: f64| if v.is_finite() { Ok(()) } else { Err(bad(path, &v, "must be a finite number")) };

    let name_ok = !s.name.is_empty()
        && s.name.len() <= 100
        && !s.name.starts_with('.')
        && s.name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if !name_ok {
        return Err(bad(
            "name",
            &format!("{:?}", s.name),
            "use 1 to 100 letters, digits, '.', '_' or '-', not starting with '.' (it names the output directory)",
        ));
    }
    if s.robots == 0 {
        return Err(bad("robots", &0, "a swarm needs at least 1 robot"));
    }
    if s.robots > MAX_ROBOTS {
        return Err(bad(
            "robots",
            &s.robots,
            &format!(
                "at most {MAX_ROBOTS} robots in one scenario (each robot ranks every bid of its cell, so larger swarms make auctions slow)"
            ),
        ));
    }
    positive("t_end", s.t_end)?;
    positive("physics.dt_s", s.physics.dt_s)?;
    if s.physics.substeps == 0 {
        return Err(bad("physics.substeps", &0, "must be at least 1"));
    }
    let control_dt = s.physics.control_dt();
    let whole_periods = |path: &str, v: f64| {
        let periods = v / control_dt;
        if periods.round() >= 1.0 && (periods - periods.round()).abs() <= 1e-6 * periods.max(1.0) {
            Ok(())
        } else {
            Err(bad(
                path,
                &v,
                &format!("must be a whole number (at least 1) of control periods (physics.dt_s * physics.substeps = {control_dt})"),
            ))
        }
    };
    whole_periods("t_end", s.t_end)?;
    positive("record_every_s", s.record_every_s)?;
    whole_periods("record_every_s", s.record_every_s)?;
    if s.snapshot_every_s != 0.0 {
        positive("snapshot_every_s", s.snapshot_every_s)?;
        whole_periods("snapshot_every_s", s.snapshot_every_s)?;
    }

    positive("flow.s", s.flow.s)?;
    validate_data(source, s)?;
    if s.flow.cols == 0 || s.flow.rows == 0 {
        return Err(bad(
            "flow.cols/flow.rows",
            &format!("{} x {}", s.flow.cols, s.flow.rows),
            "the gyre grid needs at least 1 column and 1 row",
        ));
    }
    let cells = u64::from(s.flow.cols) * u64::from(s.flow.rows);
    if cells > MAX_CELLS {
        return Err(bad(
            "flow.cols/flow.rows",
            &format!("{} x {}", s.flow.cols, s.flow.rows),
            &format!("at most {MAX_CELLS} cells in all"),
        ));
    }
    for (path, v) in
        [("flow.A", s.flow.a), ("flow.mu", s.flow.mu), ("flow.eps", s.flow.eps), ("flow.omega", s.flow.omega), ("flow.psi", s.flow.psi)]
    {
        finite(path, v)?;
    }
    non_negative("noise.I", s.noise.intensity)?;
    non_negative("noise.measurement_std", s.noise.measurement_std)?;

    let c = &s.controller;
    non_negative("controller.c", c.c)?;
    non_negative("controller.d_min", c.d_min)?;
    non_negative("controller.flow_floor", c.flow_floor)?;
    positive("controller.T_a", c.t_a)?;
    positive("controller.baseline.speed", c.baseline.speed)?;
    positive("controller.baseline.u_max", c.baseline.u_max)?;
    non_negative("controller.baseline.kp", c.baseline.kp)?;
    non_negative("controller.baseline.ki", c.baseline.ki)?;
    non_negative("controller.baseline.kd", c.baseline.kd)?;
    if let Err(e) = Schedule::new(c.t_a, c.t_c, control_dt) {
        return Err(match e {
            protocol::ScheduleError::AuctionPeriod { .. } => {
                bad("controller.T_a", &c.t_a, &format!("must be a whole number of at least two control periods ({control_dt})"))
            }
            protocol::ScheduleError::ActuationWindow { .. } => {
                bad("controller.T_c", &c.t_c, &format!("must lie in [0, controller.T_a = {}]", c.t_a))
            }
        });
    }

    let map = s.cell_map().map_err(|e| match &e {
        cellmap::MapError::BadSubset { keep, .. } => bad("flow.cells", &format!("{keep:?}"), &e.to_string()),
        _ => bad("flow", &format!("s = {}, {} x {} gyres", s.flow.s, s.flow.cols, s.flow.rows), &e.to_string()),
    })?;
    if let Err(e) = s.desired_counts(&map) {
        let value = match &s.desired {
            Desired::Pattern(p) => p.name().to_string(),
            Desired::Counts(counts) => format!("{counts:?}"),
        };
        return Err(bad("desired", &value, &format!("{e}; give one count per cell summing to robots, or a pattern name")));
    }
    if let Initial::Cells { cells } = &s.initial {
        if cells.is_empty() {
            return Err(bad("initial.cells", &"[]", "list at least one cell"));
        }
        if let Some(&c) = cells.iter().find(|&&c| c as usize >= map.len()) {
            return Err(bad("initial.cells", &c, &format!("cells are numbered 0..{}", map.len())));
        }
    }
    for (i, f) in s.faults.iter().enumerate() {
        if let Err((field, value, allowed)) = f.check(s.robots, map.len(), s.t_end) {
            return Err(bad(&format!("fault[{i}].{field}"), &value, &allowed));
        }
    }
    for (i, t) in s.agents.iter().enumerate() {
        if let Err((field, value, allowed)) = t.check(s.robots, map.len()) {
            return Err(bad(&format!("agent[{i}].{field}"), &value, &allowed));
        }
    }
    if !s.agents.is_empty() {
        // Where each robot starts matters only to a `cells` table: then the initial world is
        // built here, as the run builds it.
        let start = if s.agents.iter().any(|t| t.cells.is_some()) {
            let setup = s.setup().map_err(|e| bad("agent", &"(the initial positions)", &format!("cannot place the robots: {e}")))?;
            setup.world.cells().to_vec()
        } else {
            Vec::new()
        };
        s.agent_of(&start).map_err(|o| {
            bad(
                &format!("agent[{}]", o.second),
                &format!("robot {}", o.robot),
                &format!("is also named by agent[{}]; a robot runs one program: make the tables' robots disjoint", o.first),
            )
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(set: &[&str]) -> Result<Resolved, ScenarioError> {
        resolve(None, &Overrides { set: set.iter().map(|s| (*s).to_string()).collect(), ..Overrides::default() })
    }

    #[test]
    fn every_builtin_resolves_and_validates() {
        for (name, _) in BUILTIN {
            let r = resolve(Some(name), &Overrides::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(r.scenario.name, name);
        }
    }

    #[test]
    fn the_default_is_case_one_ring() {
        let s = resolve(None, &Overrides::default()).expect("default").scenario;
        assert_eq!((s.robots, s.t_end, s.controller.t_a, s.controller.t_c), (500, 450.0, 10.0, 8.0));
        assert_eq!(s.desired, Desired::Pattern(Pattern::Ring));
        assert_eq!((s.flow.a, s.flow.s, s.flow.mu, s.flow.eps, s.noise.intensity), (0.5, 20.0, 0.005, 0.0, 35.0));
    }

    #[test]
    fn overrides_reach_nested_fields_and_parse_values() {
        let r = resolve(
            None,
            &Overrides {
                seed: Some(9),
                robots: Some(40),
                set: vec!["controller.T_c=5".into(), "desired=block".into(), "t_end=60".into()],
                ..Overrides::default()
            },
        )
        .expect("valid overrides");
        let s = r.scenario;
        assert_eq!((s.seed, s.robots, s.controller.t_c, s.t_end), (9, 40, 5.0, 60.0));
        assert_eq!(s.desired, Desired::Pattern(Pattern::Block));
    }

    #[test]
    fn the_resolved_scenario_round_trips_through_toml() {
        let s = with(&["desired=[1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,485]"]).expect("valid").scenario;
        let back = parse("scenario.toml", &s.to_toml(), &Overrides::default()).expect("round trip");
        assert_eq!(back, s);
    }

    #[test]
    fn unknown_keys_name_the_path() {
        let e = with(&["controller.Tc=5"]).expect_err("unknown key").to_string();
        assert!(e.contains("controller") && e.contains("Tc"), "{e}");
        let e = with(&["flow.A=\"big\""]).expect_err("wrong type").to_string();
        assert!(e.contains("flow.A"), "{e}");
    }

    #[test]
    fn bad_values_name_the_key_and_what_is_allowed() {
        let cases: [(&str, &[&str]); 10] = [
            ("controller.T_c=11", &["controller.T_c", "T_a"]),
            ("physics.dt_s=0", &["physics.dt_s", "> 0"]),
            ("desired=[1, 2, 3]", &["desired", "16 cells"]),
            ("desired=hexagon", &["desired", "unknown pattern `hexagon`", "ring, block"]),
            ("desired=[1, -2, 3]", &["desired", "entry 1 is -2"]),
            ("desired=4", &["desired", "pattern name"]),
            ("controller.T_a=10.05", &["controller.T_a", "whole number"]),
            ("name=\"../up\"", &["`name`", "output directory"]),
            ("t_end=0.15", &["`t_end`", "whole number"]),
            ("seed.x=1", &["seed", "not a table"]),
        ];
        for (set, needles) in cases {
            let e = with(&[set]).expect_err(set).to_string();
            assert!(needles.iter().all(|n| e.contains(n)), "--set {set}: {e}");
        }
        let e = resolve(None, &Overrides { robots: Some(4_000_000_000), ..Overrides::default() }).expect_err("too many").to_string();
        assert!(e.contains("robots") && e.contains("at most 100000"), "{e}");
        let e = resolve(None, &Overrides { seed: Some(u64::MAX), ..Overrides::default() }).expect_err("seed range").to_string();
        assert!(e.contains("seed") && e.contains("9223372036854775807"), "{e}");
        assert!(matches!(with(&["novalue"]), Err(ScenarioError::SetSyntax(_))));
    }

    fn with_tables(tables: &str) -> Result<Resolved, ScenarioError> {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("mixed.toml");
        std::fs::write(&path, format!("robots = 40\nt_end = 20\n{tables}")).expect("write");
        resolve(path.to_str(), &Overrides::default())
    }

    #[test]
    fn agent_tables_resolve_anchor_their_programs_and_round_trip_through_toml() {
        let r = with_tables(
            "[[agent]]\nprogram = \"bin/my-agent\"\nargs = [\"--fast\"]\nfraction = 0.25\npolicy = \"mine\"\n[agent.settings]\nradius = 3.0\n\n[[agent]]\nprogram = \"python3\"\nids = [0, \"4..7\"]\n",
        )
        .expect("valid tables");
        let s = &r.scenario;
        assert_eq!(s.agents.len(), 2);
        let program = s.agents[0].program.as_deref().expect("a program");
        assert!(Path::new(program).is_absolute() && program.ends_with("bin/my-agent"), "{program}");
        assert_eq!(s.agents[1].program.as_deref(), Some("python3"), "a bare name is looked up on PATH, not anchored");
        let back = parse("scenario.toml", &s.to_toml(), &Overrides::default()).expect("round trip");
        assert_eq!(&back, s);
        let of = s.agent_of(&[]).expect("disjoint");
        assert_eq!(&of[..8], [Some(1), None, None, Some(0), Some(1), Some(1), Some(1), Some(0)]);
        let c = s.controller_of(&of, 3);
        assert_eq!(c.policy, agent::Policy::Named("mine".into()));
        assert_eq!(c.settings.get("radius"), Some(&serde_json::json!(3.0)));
        assert_eq!(s.controller_of(&of, 0), s.controller, "robot 0 is the second table's, with [controller]");
        assert_eq!(s.controller_of(&of, 1), s.controller, "robot 1 is no table's");
    }

    #[test]
    fn overlapping_agent_tables_are_refused_naming_both() {
        let e = with_tables("[[agent]]\nids = [\"0..10\"]\n[[agent]]\nfraction = 0.5\n").expect_err("robot 1 twice").to_string();
        assert!(e.contains("agent[1]") && e.contains("agent[0]") && e.contains("robot 1") && e.contains("disjoint"), "{e}");
        // Cells against ids: only the initial positions tell, and they are computed.
        let start = with_tables("").expect("plain").scenario.setup().expect("setup").world.cells()[7].expect("inside").0;
        let e = with_tables(&format!("[[agent]]\nids = [7]\n[[agent]]\ncells = [{start}]\n")).expect_err("robot 7 twice").to_string();
        assert!(e.contains("agent[1]") && e.contains("agent[0]") && e.contains("robot 7"), "{e}");
        let e = with_tables("[[agent]]\nids = [50]\n").expect_err("no robot 50").to_string();
        assert!(e.contains("agent[0].ids") && e.contains("0..40"), "{e}");
        let e = with_tables("[[agent]]\nprogram = \"x\"\n").expect_err("no robots").to_string();
        assert!(e.contains("exactly one of"), "{e}");
    }

    #[test]
    fn a_run_holds_auctions_when_any_robot_runs_a_policy_that_does() {
        let passive = with(&["controller.policy=passive"]).expect("valid").scenario;
        assert_eq!(passive.auction_schedule().expect("fits"), None);
        let mixed =
            with_tables("[controller]\npolicy = \"passive\"\n[[agent]]\nfraction = 0.5\npolicy = \"auction\"\n").expect("valid").scenario;
        assert!(mixed.auction_schedule().expect("fits").is_some());
    }

    #[test]
    fn an_unknown_scenario_lists_the_builtins() {
        let e = resolve(Some("no-such-scenario"), &Overrides::default()).expect_err("unknown").to_string();
        assert!(e.contains("ring, block, l-shape, passive"), "{e}");
    }
}
