//! The world's half of a run's recording (`harness run --record`): the commands it took each
//! tick and its state every record period, in the format of `protocol::trace`, written to
//! `<record>/world.rec` as the run goes (flushed at each state, so a world that dies loses at
//! most one record period of it). A write that fails stops the recording, not the run.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use cellbus::Order;
use cellbus::trace::{MAGIC, WorldEntry, WorldState, encode_commands, encode_world};
use world::metrics::Population;
use world::world::{RobotStatus, World};

/// A fault's note: `fault K (kind) at t = T, carried out|skipped, robots [...]`.
pub fn fault_note(index: usize, kind: &str, at: f64, injected: bool, robots: &[u32]) -> String {
    let what = if injected { "carried out" } else { "skipped" };
    format!("fault {index} ({kind}) at t = {at}, {what}, robots {robots:?}")
}

/// A lost robot's note: `robot R lost at tick T[: reason]`.
pub fn lost_note(robot: u32, tick: u64, reason: Option<&str>) -> String {
    let why = reason.map_or(String::new(), |r| format!(": {r}"));
    format!("robot {robot} lost at tick {tick}{why}")
}

/// How many of the recorder's faults, lost robots and the world's quarantines are noted.
#[derive(Debug, Default)]
pub struct Noted {
    faults: usize,
    lost: usize,
    quarantines: usize,
}

/// The world process's recording file.
#[derive(Debug)]
pub struct WorldTap {
    path: PathBuf,
    out: Option<BufWriter<File>>,
    buf: Vec<u8>,
    /// Ticks between two states, and the run's last tick (which has one too).
    every: u64,
    last: u64,
    /// Whether the commands are recorded (a run's recording) or only the states and notes
    /// (what the live view reads).
    commands: bool,
}

impl WorldTap {
    /// `<dir>/world.rec`, new, for a run of `last` ticks with a state every `every`; with
    /// `commands`, every tick's commands too.
    pub fn create(dir: &Path, every: u64, last: u64, commands: bool) -> std::io::Result<WorldTap> {
        let path = dir.join("world.rec");
        let mut out = BufWriter::with_capacity(1 << 20, File::create_new(&path)?);
        out.write_all(&MAGIC)?;
        Ok(WorldTap { path, out: Some(out), buf: Vec::new(), every: every.max(1), last, commands })
    }

    /// The commands taken at `tick` (None: none in time).
    pub fn commands(&mut self, tick: u64, commands: &[Option<Order>]) {
        if !self.commands {
            return;
        }
        encode_commands(tick, commands, &mut self.buf);
        self.write(false);
    }

    /// The world now, after the commands `commands` (the modes shown), if this is a record
    /// tick (tick 0, every `every`, the last); `rmse` as the recorder computed it.
    pub fn state(&mut self, world: &World, commands: &[Option<Order>], rmse: f64, force: bool) {
        let tick = world.tick();
        if !(force || tick.is_multiple_of(self.every) || tick == self.last) {
            return;
        }
        let pop = Population::of(world);
        let robots = world
            .state()
            .vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| (v.pos, commands.get(i).copied().flatten().map(|o| o.mode), matches!(v.status, RobotStatus::Quarantined { .. })))
            .collect();
        let state = WorldState { tick, t: world.time(), rmse, population: pop.per_cell, outside: pop.outside, robots };
        encode_world(&WorldEntry::State(state), &mut self.buf);
        self.write(true);
    }

    fn write(&mut self, flush: bool) {
        let Some(out) = self.out.as_mut() else {
            self.buf.clear();
            return;
        };
        let written = out.write_all(&self.buf).and_then(|()| if flush { out.flush() } else { Ok(()) });
        self.buf.clear();
        if let Err(e) = written {
            tracing::warn!(path = %self.path.display(), error = %e, "cannot write the world's recording; it records no more");
            self.out = None;
        }
    }

    /// Note `text` at `tick` (`level` 3: a warning, 4: an error), written at once.
    pub fn note(&mut self, tick: u64, level: u8, text: String) {
        encode_world(&WorldEntry::Note { tick, level, text }, &mut self.buf);
        self.write(true);
    }

    /// Note what the recorder and the world have that is not noted yet.
    pub fn note_new(&mut self, noted: &mut Noted, rec: &scenario::record::Recorder<'_>, world: &World) {
        let (faults, lost) = rec.events();
        for (i, f) in faults.iter().enumerate().skip(noted.faults) {
            self.note(f.tick, 3, fault_note(i, f.kind.name(), f.at, f.injected, &f.robots));
        }
        noted.faults = faults.len();
        for l in lost.iter().skip(noted.lost) {
            self.note(l.tick, 4, lost_note(l.robot, l.tick, l.reason.as_deref()));
        }
        noted.lost = lost.len();
        let quarantines = &world.state().quarantines;
        for q in quarantines.iter().skip(noted.quarantines) {
            self.note(q.tick, 4, format!("robot {} quarantined at tick {}: {:?}", q.robot.0, q.tick, q.reason));
        }
        noted.quarantines = quarantines.len();
    }

    /// Write out what is buffered (the end of the run).
    pub fn finish(&mut self) {
        if let Some(out) = self.out.as_mut()
            && let Err(e) = out.flush()
        {
            tracing::warn!(path = %self.path.display(), error = %e, "cannot write the world's recording");
        }
    }
}
