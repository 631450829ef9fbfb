//! `harness replay --agent PROGRAM`: one recorded robot's inputs fed to a program over
//! iceoryx2, as in a run. The harness plays the world and the robot's cells: it makes a
//! namespace of its own with the tick clock, the robot's link and every cell's services, and
//! holds every cell's auctioneer role (`WorldLink::create_for` with a gateway, as a host of a
//! run across machines does); it starts the program as the robot (the launch contract:
//! `--spec FILE --robot K --world-pid PID`) and then, tick by tick, publishes the recorded
//! sets the robot is to get, answers it with its recorded sample (and `Go` where it went past
//! the barrier in the run), and takes its command and the bids it published.
//!
//! Compared with the recording: the command's mode and u, and whether it was spoiled (a
//! `drop-commands` fault); the bids of the tick published, copy by copy. Not compared: a
//! delayed command's delay (timing), and re-sent older bids (a delayed bid going out late,
//! the previous bid sent again by a reorder fault): they go out on the bus of the robot's cell
//! now, and the auctioneer of any other cell never sees them. A robot restarted in the run is
//! replayed up to its restart.

use std::process::{Child, Command};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use agent::spec::AgentSpec;
use anyhow::{Context, bail};
use cellbus::ipc::{RunNamespace, WorldLink};
use cellbus::protocol::{ToRobot, ToWorld, TransportError, WorldTransport};
use cellbus::relay::BidRelay;
use cellbus::{Bid, PROTOCOL_VERSION};
use rustix::process::Signal;

use super::{Difference, Out, Recorded, Replayed, Tick, describe, outs_recorded};

/// How long the program has to say hello, and to answer a tick.
const CONNECT: Duration = Duration::from_secs(20);
const ANSWER: Duration = Duration::from_secs(5);

/// The program's process and the namespace: both gone when this goes, however the replay
/// ends (the process by its PID).
struct Guard {
    ns: RunNamespace,
    child: Option<Child>,
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            let until = Instant::now() + Duration::from_secs(2);
            while Instant::now() < until && matches!(child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(10));
            }
            if matches!(child.try_wait(), Ok(None)) {
                crate::spawn::signal(child.id(), Signal::KILL);
                let _ = child.wait();
            }
        }
        if let Err(e) = self.ns.remove() {
            tracing::warn!(namespace = %self.ns.id, error = %e, "cannot remove the replay's namespace");
        }
    }
}

fn failed(e: impl std::error::Error + Send + Sync + 'static) -> anyhow::Error {
    anyhow::Error::new(e)
}

/// The robot's link, one robot long.
struct Link<'a> {
    link: WorldLink,
    stop: &'a AtomicBool,
}

impl Link<'_> {
    fn answer(&mut self, message: ToRobot) -> anyhow::Result<()> {
        let mut answered = [false];
        WorldTransport::answer_all(&mut self.link, &mut answered, |_, _| Some(message)).map_err(failed)?;
        Ok(())
    }

    /// The robot's next message within `within` (None: nothing came; Some(None): something
    /// that is no message of the protocol).
    fn next(&mut self, within: Duration) -> anyhow::Result<Option<Option<ToWorld>>> {
        let mut waiting = [true];
        let mut taken: [Option<Option<ToWorld>>; 1] = [None];
        match WorldTransport::collect(
            &mut self.link,
            &mut waiting,
            1,
            Instant::now() + within,
            self.stop,
            &mut || {},
            &mut taken,
            |_, m| Some(m.copied()),
        ) {
            Ok(_) => Ok(taken[0].take()),
            Err(TransportError::Stopped) => bail!("interrupted"),
            Err(e) => Err(failed(e)),
        }
    }
}

/// Replay robot `robot` of `run` in `program` (its words), as a process of its own over
/// iceoryx2. Stops at the first difference; `stop` (a signal) ends it early.
pub fn replay_program(run: &Recorded, robot: u32, program: &[String], stop: &AtomicBool) -> anyhow::Result<Replayed> {
    let s = &run.scenario;
    if robot >= s.robots {
        bail!("--robot {robot}: the run has robots 0..{} only", s.robots);
    }
    let Some((bin, args)) = program.split_first() else { bail!("--agent: give the program to run") };
    let setup = s.setup()?;
    let id = format!("gsr{}x{robot}", std::process::id());
    let ns = RunNamespace { id, shm: std::path::PathBuf::from("/dev/shm"), robots: s.robots, cells: setup.map.len() as u32 };
    if !ns.files().is_empty() {
        bail!("namespace `{}` is in use: another replay of this harness runs", ns.id);
    }
    let root = ns.create_root()?;
    let mut guard = Guard { ns: ns.clone(), child: None };
    crate::clean::write_owner(&root).with_context(|| format!("cannot write the owner of `{}`", root.display()))?;
    let of = s
        .agent_of(setup.world.cells())
        .map_err(|o| anyhow::anyhow!("agent[{}] and agent[{}] both name robot {}", o.first, o.second, o.robot))?;
    let base = crate::launch::agent_spec(s, &setup, &ns, ANSWER)?;
    let spec_path = root.join("agent.json");
    // A set the robot is to get is published before its sample: it need not wait long for
    // one that is not coming.
    AgentSpec { controller: s.controller_of(&of, robot as usize), set_wait_ms: 50, ..base }
        .write(&spec_path)
        .with_context(|| format!("cannot write `{}`", spec_path.display()))?;
    let link = WorldLink::create_for(&ns, robot..robot + 1, true, || {}).map_err(failed)?;
    let mut link = Link { link, stop };
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .arg("--spec")
        .arg(&spec_path)
        .arg("--robot")
        .arg(robot.to_string())
        .arg("--world-pid")
        .arg(std::process::id().to_string());
    let child = crate::spawn::spawn(&mut cmd).with_context(|| format!("cannot start `{bin}`"))?;
    let child = guard.child.insert(child);

    // Its hello, in slices: a program that ends at once says so at once.
    let connect_by = Instant::now() + CONNECT;
    loop {
        if let Some(status) = child.try_wait()? {
            bail!("`{bin}` ended before its hello ({status}): see its stderr above");
        }
        match link.next(Duration::from_millis(100))? {
            Some(Some(ToWorld::Hello { version, .. })) if version == PROTOCOL_VERSION => break,
            Some(Some(ToWorld::Hello { version, .. })) => {
                bail!("`{bin}` speaks protocol version {version}, and this harness {PROTOCOL_VERSION}")
            }
            Some(other) => bail!("`{bin}` sent {other:?} before its hello"),
            None if Instant::now() >= connect_by => bail!("`{bin}` did not say hello within {} s", CONNECT.as_secs()),
            None => {}
        }
    }

    let restart = run.restarts().get(&robot).and_then(|r| r.iter().min().copied());
    let mut found = Replayed { robots: 0, ..Default::default() };
    let mut bids = Vec::new();
    let mut ended = None;
    run.ticks(
        |r| r == robot,
        |tick, ticks| {
            let Some(t) = ticks.remove(&robot) else { return Ok(false) };
            ticks.clear();
            if t.sample.is_none() {
                return Ok(false);
            }
            if restart.is_some_and(|at| tick >= at) {
                ended = Some(format!("robot {robot} was restarted at tick {}: replayed up to it", restart.unwrap_or(tick)));
                return Ok(true);
            }
            found.robots = 1;
            found.robot_ticks += 1;
            let got = tick_of(&mut link, robot, tick, &t, &mut bids)?;
            let want = comparable(outs_recorded(&t));
            if got != want {
                found.differences.push(Difference { robot, tick, recorded: describe(&want), replayed: describe(&got) });
                return Ok(true);
            }
            Ok(false)
        },
    )?;
    link.answer(ToRobot::Stop)?;
    if let Some(note) = ended {
        tracing::warn!("{note}");
    }
    Ok(found)
}

/// What of a robot's tick a program's replay can compare: its bids copy by copy, less late
/// ones, and its command's mode, u and whether it was spoiled.
fn comparable(outs: Vec<Out>) -> Vec<Out> {
    let mut bids = Vec::new();
    let mut command = Vec::new();
    for o in outs {
        match o {
            // Re-sends of older bids: published on the bus of the robot's cell now, so an
            // auctioneer of another cell never sees them.
            Out::Bid { fate, .. } if fate == "late" || fate == "again" => {}
            Out::Bid { bid_tick, cell, round, distance, fate } => {
                let copies = match fate.as_str() {
                    "duplicated" => 2,
                    "sent" | "reordered" => 1,
                    _ => 0,
                };
                bids.extend((0..copies).map(|_| Out::Bid { bid_tick, cell, round, distance, fate: "published".into() }));
            }
            Out::Command { mode, u, fate } => {
                command.push(Out::Command { mode, u, fate: if fate == "dropped" { "dropped".into() } else { "sent".into() } })
            }
        }
    }
    bids.sort_by(|a, b| format!("{a:?}").cmp(&format!("{b:?}")));
    bids.extend(command);
    bids
}

/// Play one recorded tick to the program: the sets it is to get, its sample, `Go` where it
/// went on in the run; what it sent, as `comparable` gives it.
fn tick_of(link: &mut Link<'_>, robot: u32, tick: u64, t: &Tick, bids: &mut Vec<Bid>) -> anyhow::Result<Vec<Out>> {
    let Some(first) = t.first(robot, tick) else { return Ok(Vec::new()) };
    let sets = t.delivered();
    if !sets.is_empty() {
        link.link.publish_sets(&sets).map_err(failed)?;
    }
    link.answer(first)?;
    let went_on = t.went_on();
    let mut outs = Vec::new();
    loop {
        match link.next(ANSWER)? {
            Some(Some(ToWorld::Ready { .. })) if went_on => link.answer(ToRobot::Go { tick })?,
            // Missed the barrier in the run: nothing more at this tick.
            Some(Some(ToWorld::Ready { .. })) => break,
            Some(Some(ToWorld::Command(c))) => {
                let fate = if tick.checked_sub(1) == Some(c.tick) { "dropped" } else { "sent" };
                outs.push(Out::Command { mode: c.mode.name().to_string(), u: c.u, fate: fate.into() });
                break;
            }
            Some(other) => {
                outs.push(Out::Command { mode: format!("{other:?}"), u: [f64::NAN; 2], fate: "not a command".into() });
                break;
            }
            None => {
                outs.push(Out::Command { mode: format!("none within {} s", ANSWER.as_secs()), u: [f64::NAN; 2], fate: "missing".into() });
                break;
            }
        }
    }
    bids.clear();
    link.link.drain_bids(bids).map_err(failed)?;
    let late: Vec<&super::BidIn> = t.bids.iter().filter(|b| b.fate == "late" || b.fate == "again").collect();
    let mut published: Vec<Out> = bids
        .iter()
        .filter(|b| !late.iter().any(|l| l.bid_tick == b.tick && l.round == b.round && l.distance.to_bits() == b.distance.to_bits()))
        .map(|b| Out::Bid { bid_tick: b.tick, cell: b.cell.0, round: b.round, distance: b.distance, fate: "published".into() })
        .collect();
    published.sort_by(|a, b| format!("{a:?}").cmp(&format!("{b:?}")));
    published.extend(outs);
    Ok(published)
}
