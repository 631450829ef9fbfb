//! The robot process: one `Controller` inside the protocol's `RobotSide`, driven over the
//! iceoryx2 transport by `cellbus::ipc::robot::run`. This file only reads the robot's spec,
//! builds those two and, when profiling, leaves what the robot measured for the harness.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use cellbus::ipc::robot::{self, Cells, Profile, RobotError, Waits};
use cellbus::ipc::{CellBus, ProcessWatch, RobotLink, RunNamespace};
use cellbus::procstat::ProcStats;
use cellbus::{CellId, RobotId, RobotSide};
use cellmap::CellMap;

use crate::controller::Controller;
use crate::spec::AgentSpec;

pub use cellbus::ipc::robot::End;

/// Why a robot process failed.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Spec(#[from] crate::spec::SpecError),
    #[error("robot {robot}: cannot build its controller")]
    Controller { robot: u32, source: crate::config::ControllerError },
    #[error("robot {robot}: the world link failed")]
    Link { robot: u32, source: cellbus::ipc::LinkError },
    #[error("robot {robot}")]
    Run { robot: u32, source: RobotError },
    #[error("robot {robot}: cannot create its recording `{}`", path.display())]
    Record { robot: u32, path: std::path::PathBuf, source: std::io::Error },
}

/// What every robot of a run knows before it starts, read and checked once: the spec, the
/// cell map built from it and, when profiling, the empty histograms of its hops. A robot
/// process made with `--fork` inherits it from the process that read it (the histograms'
/// pages too, shared until written: each robot writes a few of them); a plain one reads it
/// itself.
#[derive(Debug)]
pub struct Prepared {
    spec: AgentSpec,
    map: Arc<CellMap>,
    desired: Arc<[u32]>,
    profile: Option<Profile>,
}

impl Prepared {
    /// Read the spec at `spec_path` and build its cell map.
    pub fn read(spec_path: &Path) -> Result<Prepared, AgentError> {
        let spec = AgentSpec::read(spec_path)?;
        let map = Arc::new(spec.cell_map(spec_path)?);
        let desired: Arc<[u32]> = spec.desired.clone().into();
        let profile = spec.profile.then(Profile::default);
        Ok(Prepared { spec, map, desired, profile })
    }

    /// The number of robots N of the run.
    pub fn robots(&self) -> u32 {
        self.spec.robots
    }

    /// Run robot `robot` until the world stops it, the world vanishes, or `stop` is set.
    /// `world_pid` is checked whenever the world is silent for the spec's patience.
    pub fn run(self, robot: RobotId, world_pid: Option<u32>, stop: &AtomicBool) -> Result<End, AgentError> {
        let Prepared { spec, map, desired, mut profile } = self;
        let r = robot.0;
        let target = spec.targets.get(robot.index()).map(|&c| CellId(c));
        let controller = Controller::new(robot, &spec.controller, spec.control_dt, Arc::clone(&map), desired, target)
            .map_err(|source| AgentError::Controller { robot: r, source })?;
        let schedule = spec.barrier().map_err(|e| AgentError::Controller { robot: r, source: e.into() })?;
        let cells = map.len() as u32;
        let mut side = RobotSide::new(robot, controller, Arc::clone(&map), schedule, Arc::new(spec.message_faults.clone()));
        let ns = RunNamespace { id: spec.namespace.clone(), shm: spec.shm.clone(), robots: spec.robots, cells };
        let mut link = RobotLink::open(&ns, robot).map_err(|source| AgentError::Link { robot: r, source })?;
        // Its link open, the world has made the run directory and its `record` folder.
        let mut tap = match &spec.record {
            Some(dir) => {
                side = side.tracing();
                let path = dir.join(format!("robot-{r}-{}.rec", std::process::id()));
                Some(robot::Tap::create(&path).map_err(|source| AgentError::Record { robot: r, path, source })?)
            }
            None => None,
        };
        let bus = CellBus::new(spec.robots);
        let waits = Waits { patience: Duration::from_millis(spec.patience_ms.max(1)), set_wait: Duration::from_millis(spec.set_wait_ms) };
        // Zombie-aware: a world that died is gone even before the harness reaps it. A pidfd
        // makes the check one system call (robots make it every 100 ms of waiting).
        let world = world_pid.map(ProcessWatch::new);
        let alive = || world.as_ref().is_none_or(ProcessWatch::running);
        let end = robot::run(&mut side, &mut link, Cells { map: &map, bus: &bus }, waits, stop, &alive, profile.as_mut(), tap.as_mut())
            .map_err(|source| AgentError::Run { robot: r, source })?;
        if end == End::Stopped
            && let Some(p) = profile
        {
            leave(&spec, robot, &p);
        }
        Ok(end)
    }
}

/// Run robot `robot` of the run described by the spec at `spec_path` until the world stops
/// it, the world vanishes, or `stop` is set. `world_pid` is checked whenever the world is
/// silent for the spec's patience.
pub fn run(spec_path: &Path, robot: RobotId, world_pid: Option<u32>, stop: &AtomicBool) -> Result<End, AgentError> {
    Prepared::read(spec_path)?.run(robot, world_pid, stop)
}

/// The run is over: when profiling, leave this robot's hops in `<root>/latency/<robot>.json` for the harness
/// (a robot that cannot write them says so and ends all the same).
fn leave(spec: &AgentSpec, robot: RobotId, profile: &Profile) {
    let now = ProcStats::own();
    let mut stored = profile.hops.store();
    stored.process = Some(profile.first_sample.as_ref().map_or(now, |first| now.since(first)));
    let dir = spec.shm.join(&spec.namespace).join("latency");
    let path = dir.join(format!("{}.json", robot.0));
    let written = std::fs::create_dir_all(&dir)
        .and_then(|()| serde_json::to_string(&stored).map_err(std::io::Error::other))
        .and_then(|json| std::fs::write(&path, json));
    if let Err(e) = written {
        tracing::warn!(robot = robot.0, path = %path.display(), error = %e, "cannot leave the robot's latency histograms");
    }
}
